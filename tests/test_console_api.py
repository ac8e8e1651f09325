"""The console's API in process (Starlette's test client against the real
app, the host loop in its own process behind it), its security rules, and
what it serves on which interface."""

from __future__ import annotations

import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from starlette.testclient import TestClient

from control.ipc_commands import Reset
from hal.configs import CONFIGS_DIR
from stimulator.console.server import create_app
from stimulator.console.state import ConsoleConfig, ConsoleState
from tests.console_fixture import console, fast_patient_dir, fast_program

PORT = 8765
TOKEN = "test-token-0123456789"
ORIGIN = f"http://127.0.0.1:{PORT}"


Live = tuple[TestClient, ConsoleState]


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, ConsoleState]]:
    tmp = tmp_path_factory.mktemp("console")
    patients = fast_patient_dir(tmp)
    hardware = CONFIGS_DIR / "hardware" / "mizrahi-6ch.yaml"
    config = ConsoleConfig(
        link=f"sim:serial?plant=1&profile={hardware}",
        hardware=hardware,
        patient=patients / "demo-patient.yaml",
        program=fast_program(tmp),
        db=tmp / "s.sqlite",
        patients_dir=patients,
        emg="1",
    )
    state = ConsoleState(config)
    state.start()
    assert state.loop is not None and state.loop.ready.wait(30)
    client = TestClient(create_app(state, TOKEN, lambda: PORT), base_url=ORIGIN)
    client.headers.update({"Authorization": f"Bearer {TOKEN}", "Origin": ORIGIN})
    try:
        yield client, state
    finally:
        state.command(Reset())
        state.close()


def wait_for(state: ConsoleState, pred: Any, timeout: float = 10.0) -> dict[str, Any]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        tele = state.telemetry[-1] if state.telemetry else None
        if tele is not None and pred(tele):
            return tele
        time.sleep(0.05)
    raise AssertionError(
        f"timed out; last telemetry {state.telemetry[-1] if state.telemetry else None}; "
        f"last events {list(state.events)[-8:]}"
    )


DROPPED = "input dropped: "


def press_until(
    client: TestClient, state: ConsoleState, handle: str, control: str, pred: Any
) -> dict[str, Any]:
    """A press (200), then the telemetry ``pred`` waits for. A press the
    loop saw only after MAX_INPUT_AGE_S is dropped by design (made while
    the host could not act on it: a starved test worker between the request
    and the loop's pipe), and the loop says so: pressed again then, as the
    patient would, at most three times. Any other outcome is the test's."""
    for _ in range(3):
        before = sum(1 for e in state.events if e.get("detail", "").startswith(DROPPED))
        assert (
            client.post("/api/press", json={"handle": handle, "control": control}).status_code
            == 200
        )
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            tele = state.telemetry[-1] if state.telemetry else None
            if tele is not None and pred(tele):
                return tele
            dropped = [e for e in state.events if e.get("detail", "").startswith(DROPPED)]
            if len(dropped) > before and f"{handle} {control} press" in dropped[-1]["detail"]:
                break
            time.sleep(0.05)
        else:
            return wait_for(state, pred, 0.0)  # its message: telemetry and events
    raise AssertionError(f"{handle} {control}: dropped three times; {list(state.events)[-8:]}")


def arm(client: TestClient, state: ConsoleState) -> None:
    assert client.post("/api/arm", json={}).status_code == 200
    wait_for(state, lambda t: t["device_state"] == "ARMED")


def test_the_console_starts_disarmed_and_stands_only_once_armed(live: Live) -> None:
    """The loop arms the device as it programs it; the console disarms it at
    once: standing needs the clinician's explicit Arm."""
    client, state = live
    wait_for(state, lambda t: t["device_state"] == "DISARMED")
    client.post("/api/press", json={"handle": "right", "control": "run"})
    end = time.monotonic() + 5
    while not any("right run release" in e.get("detail", "") for e in state.events):
        assert time.monotonic() < end, list(state.events)
        time.sleep(0.05)
    events = list(state.events)
    assert any("not armed (arm it first)" in e.get("detail", "") for e in events), events
    assert state.telemetry[-1]["state"] == "STANDBY"
    assert any("press Arm" in e.get("detail", "") for e in state.events)


def test_state_and_a_stand_step_through_the_api(live: Live) -> None:
    client, state = live
    s = client.get("/api/state").json()
    assert s["ready"]["patient"] == "demo-001"
    arm(client, state)
    press_until(client, state, "right", "run", lambda t: t["state"] == "STANCE")
    press_until(
        client, state, "left", "swing", lambda t: t["steps"] == 1 and t["state"] == "STANCE"
    )
    wait_for(state, lambda t: t["reported_ma"]["1"] > 100)  # back from its swing
    # The force follows its current with the muscle's activation lag, and the
    # telemetry that first shows the current may carry a force sampled before
    # it rose (a loaded run: 63.8 N): both quadriceps hold over 100 N soon after.
    wait_for(
        state,
        lambda t: (
            t["reported_ma"]["1"] > 100
            and t["force_n"] is not None
            and t["force_n"]["1"] > 100
            and t["force_n"]["2"] > 100
        ),
        3.0,
    )
    # the M-wave stream from the standing quadriceps reaches the console
    assert any(m["valid"] for m in list(state.mwaves))


def test_invalid_ceiling_is_refused_and_a_valid_one_reaches_the_device(live: Live) -> None:
    client, state = live
    name = "demo-patient.yaml"
    got = client.get(f"/api/profiles/{name}")
    profile, version = got.json(), {"If-Match": got.headers["ETag"]}
    bad = yaml.safe_load(yaml.safe_dump(profile))
    bad["channels"][0]["ceiling_ma"] = 500
    r = client.put(f"/api/profiles/{name}", json=bad)
    assert r.status_code == 422 and "ceiling_ma" in r.json()["error"]
    assert client.get(f"/api/profiles/{name}").json() == profile, "nothing changed"
    good = yaml.safe_load(yaml.safe_dump(profile))
    good["channels"][0]["ceiling_ma"] = 200
    # The previous test left the patient standing: nothing changes under him.
    r = client.put(f"/api/profiles/{name}", json=good)
    assert r.status_code == 409 and "sit down first" in r.json()["error"]
    assert client.get(f"/api/profiles/{name}").json() == profile, "nothing changed"
    press_until(client, state, "right", "run", lambda t: t["state"] == "STANDBY")
    r = client.put(f"/api/profiles/{name}", json=good, headers=version)
    assert r.status_code == 200, r.json()
    end = time.monotonic() + 5
    while time.monotonic() < end:
        if any("ceiling channel 1 = 200" in e.get("detail", "") for e in state.events):
            break
        time.sleep(0.05)
    else:
        raise AssertionError("the loop never applied the ceiling")
    assert any(
        r["name"] == "SetCeiling" and r["outcome"] == "ack" and r["signals"]["ceiling_ma"] == 200
        for r in _records(state, "command")
    )


def test_a_profile_not_in_use_is_refused_as_the_one_in_use_is(live: Live) -> None:
    """Both quadriceps ceilings 0 (holds 0, so the schema alone passes it):
    the device would refuse the configuration built from it (STANCE_MIN),
    so the server refuses it, 422 naming the fields, for a profile not in
    use exactly as for the one in use; nothing is saved."""
    client, state = live
    for name in ("second-patient.yaml", "demo-patient.yaml"):
        path = state.config.patients_dir / name
        before = path.read_text()
        profile = client.get(f"/api/profiles/{name}").json()
        for ch in profile["channels"]:
            if ch["role"] in ("quad_l", "quad_r"):
                ch["ceiling_ma"] = 0
                ch["hold_current_ma"] = 0
        r = client.put(f"/api/profiles/{name}", json=profile)
        assert r.status_code == 422, (name, r.json())
        error = r.json()["error"]
        assert "channels[0].ceiling_ma = 0" in error and "channels[1].ceiling_ma = 0" in error
        assert "stance minimum" in error and "STANCE_MIN" in error, error
        assert path.read_text() == before, f"{name}: nothing saved"
        assert any(f"profile {name} refused" in e.get("detail", "") for e in state.events), (
            "the refusal is in the session's events"
        )


def standing(client: TestClient, state: ConsoleState) -> None:
    """Each test stands the patient up itself if the one before sat him down."""
    if state.telemetry and state.telemetry[-1]["state"] == "STANDBY":
        if state.telemetry[-1]["device_state"] != "ARMED":
            arm(client, state)
        press_until(client, state, "right", "run", lambda t: t["state"] == "STANCE")
    wait_for(state, lambda t: t["state"] == "STANCE")


def test_profile_switch_while_standing_is_refused(live: Live) -> None:
    client, state = live
    standing(client, state)
    r = client.post("/api/profiles/second-patient.yaml/use", json={})
    assert r.status_code == 409 and "sit down first" in r.json()["error"]


def test_disarm_while_standing_is_refused_then_the_estop_zeroes_everything(live: Live) -> None:
    client, state = live
    standing(client, state)
    client.post("/api/disarm", json={})
    end = time.monotonic() + 3
    while not any("sit down first" in e.get("detail", "") for e in state.events):
        assert time.monotonic() < end
        time.sleep(0.05)
    assert client.post("/api/estop", json={}).status_code == 200
    tele = wait_for(state, lambda t: t["device_state"] == "ESTOP" and t["latched"])
    tele = wait_for(state, lambda t: all(v == 0 for v in t["reported_ma"].values()))
    assert all(v == 0 for v in tele["commanded_ma"].values())


def test_after_a_stop_a_standing_patient_is_to_be_checked_and_run_says_reset_first(
    live: Live,
) -> None:
    """Issue 29, item 8: a STOP while he stood asks the clinician to check
    him; the run button during the latch says what to do ("e-stop latched:
    reset first"), not "not armed"; after Reset the loop's own word again."""
    client, state = live
    client.post("/api/reset", json={})
    wait_for(state, lambda t: t["device_state"] == "DISARMED" and not t["latched"])
    arm(client, state)
    press_until(client, state, "right", "run", lambda t: t["state"] == "STANCE")
    assert client.post("/api/estop", json={}).status_code == 200
    assert any(
        "was standing (STANCE) at the STOP: check him now" in e.get("detail", "")
        and e["kind"] == "fault"
        for e in state.events
    )
    wait_for(state, lambda t: t["state"] == "STANDBY" and t["device_state"] == "ESTOP")
    r = client.post("/api/press", json={"handle": "right", "control": "run"})
    assert r.status_code == 409 and r.json()["error"].startswith("e-stop latched: reset first")
    assert any("run button: e-stop latched: reset first" in e["detail"] for e in state.events)
    client.post("/api/reset", json={})
    wait_for(state, lambda t: t["device_state"] == "DISARMED" and not t["latched"])
    assert client.post("/api/press", json={"handle": "right", "control": "run"}).status_code == 200


def test_bad_requests_are_refused_with_the_reason(live: Live) -> None:
    client, _state = live
    assert client.post("/api/press", json={"handle": "up", "control": "run"}).status_code == 422
    assert (
        client.post(
            "/api/press", json={"handle": "left", "control": "run", "hold_s": 99}
        ).status_code
        == 422
    )
    assert client.post("/api/launch", json={}).status_code == 404
    assert client.put("/api/profiles/../../etc.yaml", json={"a": 1}).status_code in (400, 404)
    assert client.put("/api/profiles/x.yaml", content=b"{not json").status_code == 422
    r = client.post("/api/calibrate", json={"routine": "guess", "channel": 1})
    assert r.status_code == 422


def _records(state: ConsoleState, kind: str) -> list[dict[str, Any]]:
    import json
    import sqlite3

    state.recorder.flush()
    conn = sqlite3.connect(f"file:{state.config.db}?mode=ro", uri=True)
    rows = conn.execute("SELECT payload FROM records WHERE kind = ?", (kind,)).fetchall()
    conn.close()
    return [json.loads(r[0]) for r in rows]


# ---------------------------------------------------------------- security
@pytest.mark.parametrize(
    ("headers", "status"),
    [
        ({}, 401),  # no token
        ({"Authorization": "Bearer wrong"}, 401),
        ({"Authorization": f"Bearer {TOKEN}", "Host": "evil.example:8765"}, 400),  # DNS rebinding
        ({"Authorization": f"Bearer {TOKEN}", "Host": f"127.0.0.1:{PORT + 1}"}, 400),
        ({"Authorization": f"Bearer {TOKEN}", "Origin": "http://evil.example"}, 403),
        # a second page, served from another local port
        ({"Authorization": f"Bearer {TOKEN}", "Origin": f"http://127.0.0.1:{PORT + 1}"}, 403),
        ({"Authorization": f"Bearer {TOKEN}", "Sec-Fetch-Site": "cross-site"}, 403),
    ],
)
def test_reads_are_refused_without_token_or_from_elsewhere(
    live: Live, headers: dict[str, str], status: int
) -> None:
    client, _state = live
    bare = TestClient(client.app, base_url=ORIGIN)
    for path in ("/", "/api/state", "/api/profiles", "/api/stream"):
        assert bare.get(path, headers=headers).status_code == status, path


def test_commands_need_token_and_this_origin(live: Live) -> None:
    client, state = live
    bare = TestClient(client.app, base_url=ORIGIN)
    before = len(_records(state, "console"))
    auth = {"Authorization": f"Bearer {TOKEN}"}
    assert bare.post("/api/estop", json={}).status_code == 401
    assert bare.post("/api/estop", json={}, headers=auth).status_code == 403  # no Origin
    other = {**auth, "Origin": "http://localhost:9999"}
    assert bare.post("/api/arm", json={}, headers=other).status_code == 403
    assert bare.post(f"/api/estop?token={TOKEN}", json={}).status_code == 403
    assert len(_records(state, "console")) == before, "nothing reached the loop"


def test_token_in_the_query_works_for_the_page_and_its_stream(live: Live) -> None:
    client, _state = live
    bare = TestClient(client.app, base_url=ORIGIN)
    assert bare.get(f"/?token={TOKEN}").status_code == 200
    assert "FES console" in bare.get(f"/?token={TOKEN}").text


@pytest.mark.slow  # a console process of its own
def test_served_on_loopback_only(tmp_path: Path) -> None:
    """Reachable on 127.0.0.1, refused on every other address of the machine."""
    with console(tmp_path, "--emg", "") as c:
        with socket.create_connection(("127.0.0.1", c.port), timeout=2.0):
            pass
        out = subprocess.run(["hostname", "-I"], capture_output=True, text=True).stdout.split()
        others = [a for a in out if not a.startswith("127.")]
        if not others:
            pytest.skip("this machine has no address but loopback")
        for address in others:
            family = socket.AF_INET6 if ":" in address else socket.AF_INET
            with socket.socket(family) as s, pytest.raises(OSError):
                s.settimeout(1.0)
                s.connect((address, c.port))
