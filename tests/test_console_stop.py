"""The console's STOP does not depend on the host loop (issue 25, item 9).

The console owns the virtual stimulator's process and presses its stop input
(hal/stop_input.py: the simulated wired stop input) beside telling the loop;
the page's STOP counts as done only when the device has confirmed it: its
answer on the stop input, or its ESTOP in the loop's telemetry. The 50 ms
figure is measured by ``bench/console_stop.py``; here the proof is that the
device has stopped *while the loop is still stopped* (SIGSTOP), and that a
device that does not confirm is never reported as stopped."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import stat
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from starlette.testclient import TestClient

from control.ipc_commands import Command, Estop
from hal import stop_input
from hal.configs import CONFIGS_DIR
from hal.stop_input import DeviceReport, StopInputServer
from stimulator.console.server import create_app
from stimulator.console.state import STOP_CONFIRM_S, ConsoleConfig, ConsoleState
from tests.console_fixture import fast_patient_dir, fast_program
from tests.waiting import eventually

PORT = 8766
TOKEN = "stop-test-token-0123456789"
ORIGIN = f"http://127.0.0.1:{PORT}"
HARDWARE = CONFIGS_DIR / "hardware" / "mizrahi-6ch.yaml"


def _client(state: ConsoleState) -> TestClient:
    client = TestClient(create_app(state, TOKEN, lambda: PORT), base_url=ORIGIN)
    client.headers.update({"Authorization": f"Bearer {TOKEN}", "Origin": ORIGIN})
    return client


def _config(tmp: Path, own_device: bool, link: str = "") -> ConsoleConfig:
    patients = fast_patient_dir(tmp)
    return ConsoleConfig(
        link=link,
        hardware=HARDWARE,
        patient=patients / "demo-patient.yaml",
        program=fast_program(tmp),
        db=tmp / "s.sqlite",
        patients_dir=patients,
        emg=None,
        own_device=own_device,
    )


# ------------------------------------------------------- the stop input
class FakeDevice:
    """A device thread's state behind a stop input: pressed, it stops at
    its next tick (or never, for a device that does not follow)."""

    def __init__(self, follows: bool = True) -> None:
        self.state, self.output_ma, self.follows = "ARMED", 160.0, follows
        self.pressed = threading.Event()

    def press(self) -> None:
        self.pressed.set()
        if self.follows:
            threading.Timer(0.002, self._stop).start()

    def _stop(self) -> None:
        self.state, self.output_ma = "ESTOP", 0.0

    def report(self) -> DeviceReport:
        return DeviceReport(self.state, "DEVICE_BUTTON", self.output_ma, 1)


@pytest.fixture
def short_tmp() -> Iterator[Path]:
    """A directory short enough for a Unix socket path (108 bytes)."""
    import tempfile

    d = Path(tempfile.mkdtemp(prefix="fes-t-"))
    try:
        yield d
    finally:
        for p in d.iterdir():
            p.unlink()
        d.rmdir()


def test_the_stop_input_answers_with_the_devices_state_once_it_stopped(short_tmp: Path) -> None:
    device = FakeDevice()
    server = StopInputServer(short_tmp / "stop.sock", device.press, device.report)
    try:
        assert stat.S_IMODE(os.stat(server.path).st_mode) == 0o600
        before = stop_input.status(server.path, 1.0)
        assert before.report is not None and before.report.state == "ARMED"
        assert not before.confirmed and not device.pressed.is_set(), "STATUS presses nothing"
        # A client that connects and says nothing does not hold up a STOP.
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as silent:
            silent.connect(str(server.path))
            answer = stop_input.press(server.path, 1.0)
        assert answer.confirmed, answer
        assert answer.report is not None and answer.report.max_output_ma == 0.0
        assert server.presses == 1
    finally:
        server.close()
    assert not server.path.exists()


def test_a_device_that_does_not_stop_or_answer_is_never_confirmed(short_tmp: Path) -> None:
    stubborn = FakeDevice(follows=False)
    server = StopInputServer(short_tmp / "stop.sock", stubborn.press, stubborn.report, 0.05)
    try:
        answer = stop_input.press(server.path, 1.0)
        assert stubborn.pressed.is_set()
        assert answer.report is not None and answer.report.state == "ARMED"
        assert not answer.confirmed
    finally:
        server.close()
    gone = stop_input.press(short_tmp / "stop.sock", 0.5)
    assert gone.report is None and not gone.confirmed and "stop input" in gone.why
    # A listener that never answers (a stopped device process): a bounded wait.
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as mute:
        mute.bind(str(short_tmp / "mute.sock"))
        mute.listen(1)
        t0 = time.monotonic()
        silent = stop_input.press(short_tmp / "mute.sock", 0.2)
        # Real time: only that the wait is bounded, with the allowance the
        # other stop bounds here have (a 0.8 s margin is scheduling on a
        # loaded machine away from a flake).
        assert time.monotonic() - t0 < 0.2 + 2.0
    assert silent.report is None and "no answer" in silent.why


# ------------------------------------------- confirmation through the loop
class FakeLoop:
    """The loop process as the console sees it: ``send`` and ``ended``."""

    def __init__(self, on_send: Any = None) -> None:
        self.ended = threading.Event()
        self.sent: list[Command] = []
        self.on_send = on_send
        self.pid = 0

    def send(self, cmd: Command) -> bool:
        self.sent.append(cmd)
        if self.on_send is not None:
            self.on_send(cmd)
        return True


def _telemetry(device_state: str, alive: bool = True) -> dict[str, Any]:
    return {
        "type": "telemetry",
        "t_host_ns": time.monotonic_ns(),
        "device_state": device_state,
        "device_alive": alive,
        "state": "STANDBY",
    }


def test_without_a_stop_input_sent_means_the_loop_showed_the_device_in_estop(
    tmp_path: Path,
) -> None:
    """A stimulator the console does not own (no stop input): STOP goes
    through the loop and counts only once the device's status, in the loop's
    telemetry newer than the press, says ESTOP; otherwise the page is told
    it is NOT confirmed (504) and what to do."""
    state = ConsoleState(_config(tmp_path, own_device=False, link="serial:/dev/null"))
    try:
        state.view.take("telemetry", _telemetry("ESTOP"))  # older than the press: not proof
        answering = FakeLoop(
            lambda _cmd: threading.Timer(
                0.05, lambda: state.view.take("telemetry", _telemetry("ESTOP"))
            ).start()
        )
        state.loop = answering  # type: ignore[assignment]
        client = _client(state)
        r = client.post("/api/estop", json={})
        assert r.status_code == 200, r.json()
        assert r.json()["confirmed"] and r.json()["by"] == "host loop"
        assert answering.sent == [Estop()]

        deaf = FakeLoop(lambda _cmd: state.view.take("telemetry", _telemetry("ARMED")))
        state.loop = deaf  # type: ignore[assignment]
        t0 = time.monotonic()
        r = client.post("/api/estop", json={})
        took = time.monotonic() - t0
        assert r.status_code == 504 and "NOT CONFIRMED" in r.json()["error"], r.json()
        assert "own stop button" in r.json()["error"]
        assert STOP_CONFIRM_S <= took < STOP_CONFIRM_S + 2.0
        lost = FakeLoop(lambda _cmd: state.view.take("telemetry", _telemetry("ESTOP", False)))
        state.loop = lost  # type: ignore[assignment]
        assert client.post("/api/estop", json={}).status_code == 504, "a lost device proves nothing"
        faults = [e for e in state.events if "NOT CONFIRMED" in e["detail"]]
        assert len(faults) == 2 and all(e["kind"] == "fault" for e in faults)
        assert client.get("/api/state").json()["last_stop"]["confirmed"] is False
        deaf.ended.set()
        lost.ended.set()
        state.loop = None
        r = client.post("/api/estop", json={})
        assert r.status_code == 503 and "host loop is not running" in r.json()["error"]
    finally:
        state.recorder.close()


# ------------------------------------ the console's own virtual stimulator
@contextlib.contextmanager
def _own_console(tmp: Path) -> Iterator[tuple[TestClient, ConsoleState]]:
    state = ConsoleState(_config(tmp, own_device=True))
    state.start()
    assert state.loop is not None and state.device is not None
    try:
        yield _client(state), state
    finally:
        # A test that failed half-way must not leave a process stopped.
        for pid in (state.loop.pid, *_children(state.device.proc.pid)):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)
        state.end_session("test over")


@pytest.fixture(scope="class")
def stalled_console(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[tuple[TestClient, ConsoleState]]:
    """One console for the tests that stall one of its processes and let it
    go again (SIGSTOP, SIGCONT): each starts from a seated, disarmed, not
    latched device (``_seated_and_disarmed``), so they share its start
    (a loop, a keeper and a device process) instead of one each (issue 27).
    Class-scoped: it ends with its class, before the next test's console starts."""
    with _own_console(tmp_path_factory.mktemp("stalled")) as both:
        yield both


@pytest.fixture
def console(tmp_path: Path) -> Iterator[tuple[TestClient, ConsoleState]]:
    """A console of its own: for the test that kills one of its processes."""
    with _own_console(tmp_path) as both:
        yield both


def _seated_and_disarmed(client: TestClient, state: ConsoleState) -> None:
    """A fresh console's state, from whatever an earlier test on the shared
    console left (a latched STOP, a standing patient): reset, sit down,
    disarm, until the loop shows the device DISARMED, not latched, seated."""

    def fresh() -> bool:
        t = _latest(state)
        return (
            t.get("device_state") == "DISARMED"
            and not t.get("latched")
            and (t.get("state") == "STANDBY")
        )

    if not eventually(fresh, 10):
        t = _latest(state)
        if t.get("latched") or t.get("device_state") == "ESTOP":
            assert client.post("/api/reset", json={}).status_code == 200
            assert eventually(lambda: not _latest(state).get("latched"), 10), _latest(state)
        if _latest(state).get("state") != "STANDBY":
            client.post("/api/press", json={"handle": "right", "control": "run"})
            assert eventually(lambda: _latest(state).get("state") == "STANDBY", 15), _latest(state)
        if _latest(state).get("device_state") != "DISARMED":
            assert client.post("/api/disarm", json={}).status_code == 200
        assert eventually(fresh, 10), [
            _latest(state).get(k) for k in ("device_state", "latched", "state")
        ]
    assert client.get("/api/state").json()["last_stop"] is None, "no STOP line left over"


def _latest(state: ConsoleState) -> dict[str, Any]:
    latest = state.view.latest_telemetry()
    return latest or {}


def _device_estops(state: ConsoleState) -> list[dict[str, Any]]:
    assert state.device is not None
    lines = state.device.log.read_text().splitlines()
    entries = [json.loads(line) for line in lines if '"event": "estop"' in line]
    return entries


def _process_state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    return [int(c) for c in out.stdout.split()]


def _device_pid(state: ConsoleState) -> int:
    """The device process under the keeper (the keeper's only child)."""
    assert state.device is not None
    (pid,) = _children(state.device.proc.pid)
    return pid


class TestOnOneStalledConsole:
    """The tests that stall one of the console's processes and let it go,
    on one console (``stalled_console``)."""

    def test_stop_reaches_the_device_while_the_loop_is_stopped(
        self,
        stalled_console: tuple[TestClient, ConsoleState],
    ) -> None:
        """The loop SIGSTOPped while the patient stands: the device is in ESTOP
        with every output 0 and the page is told so, all before the loop runs
        again; the loop, let go, latches too (it was told as well)."""
        client, state = stalled_console
        assert state.loop is not None
        _seated_and_disarmed(client, state)
        assert client.post("/api/arm", json={}).status_code == 200
        assert eventually(lambda: _latest(state).get("device_state") == "ARMED", 10)
        client.post("/api/press", json={"handle": "right", "control": "run"})
        assert eventually(lambda: _latest(state).get("state") == "STANCE", 10), _latest(state)
        before = len(_device_estops(state))
        os.kill(state.loop.pid, signal.SIGSTOP)
        try:
            assert eventually(lambda: _process_state(state.loop.pid) == "T", 2)  # type: ignore[union-attr]
            r = client.post("/api/estop", json={})
            estops = _device_estops(state)
            still_stopped = _process_state(state.loop.pid)
        finally:
            os.kill(state.loop.pid, signal.SIGCONT)
        assert still_stopped == "T", "the loop ran while the STOP was on its way"
        body = r.json()
        assert r.status_code == 200 and body["confirmed"] and body["by"] == "stop input", body
        assert body["sent"] == "estop"
        assert len(estops) == before + 1 and estops[-1]["source"] == "DEVICE_BUTTON", estops
        assert body["ms"] < STOP_CONFIRM_S * 1000
        # The loop, running again, sees the device stopped and latches.
        assert eventually(
            lambda: (
                _latest(state).get("device_state") == "ESTOP" and bool(_latest(state)["latched"])
            ),
            10,
        ), _latest(state)
        assert eventually(lambda: all(v == 0 for v in _latest(state)["reported_ma"].values()), 5), (
            _latest(state)
        )
        confirmed = [e for e in state.events if e["detail"].startswith("STOP confirmed")]
        assert confirmed and confirmed[-1]["stop"]["by"] == "stop input"
        assert client.get("/api/state").json()["last_stop"]["confirmed"] is True
        assert client.post("/api/reset", json={}).status_code == 200
        assert client.get("/api/state").json()["last_stop"] is None, "the reset ends the STOP line"

    def test_a_device_that_cannot_confirm_is_never_reported_stopped(
        self,
        stalled_console: tuple[TestClient, ConsoleState],
    ) -> None:
        """The device's process stopped: neither the stop input nor the loop's
        telemetry can confirm, so the page says NOT CONFIRMED (504) within the
        bound; the loop was told too, and the device honours that STOP as soon
        as it runs again (belt and braces)."""
        client, state = stalled_console
        _seated_and_disarmed(client, state)
        assert eventually(lambda: _latest(state).get("device_state") == "DISARMED", 10), _latest(
            state
        )
        device = _device_pid(state)
        before = len(_device_estops(state))
        os.kill(device, signal.SIGSTOP)
        try:
            t0 = time.monotonic()
            r = client.post("/api/estop", json={})
            took = time.monotonic() - t0
        finally:
            os.kill(device, signal.SIGCONT)
        assert r.status_code == 504 and "NOT CONFIRMED" in r.json()["error"], r.json()
        assert not r.json()["confirmed"]
        assert took < STOP_CONFIRM_S + 2.0
        assert eventually(lambda: len(_device_estops(state)) > before, 10), "the loop's STOP landed"
        assert _device_estops(state)[-1]["source"] == "CONSOLE"


def test_stop_works_with_the_loop_gone(console: tuple[TestClient, ConsoleState]) -> None:
    """The loop killed: STOP still reaches the device and is confirmed; a
    Reset (through the loop, which is gone) is refused, the STOP line stays."""
    client, state = console
    assert state.loop is not None
    assert eventually(lambda: _latest(state).get("device_state") == "DISARMED", 10)
    before = len(_device_estops(state))
    state.loop.kill()
    assert eventually(lambda: state.loop is not None and state.loop.ended.is_set(), 5)
    r = client.post("/api/estop", json={})
    assert r.status_code == 200 and r.json()["by"] == "stop input", r.json()
    assert len(_device_estops(state)) == before + 1
    assert client.post("/api/reset", json={}).status_code == 503
    assert client.get("/api/state").json()["last_stop"]["confirmed"] is True
