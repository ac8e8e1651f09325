"""The session record: append-only, durable across kill -9 of the host loop
and of the console, and read back by fes sessions and fes report."""

from __future__ import annotations

import csv
import itertools
import json
import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path

import pytest

from hal.emg_source import EdfReplay
from hal.protocol import COMMANDS, Phase
from stimulator.commands.cli import main as fes
from stimulator.console.device_process import DEVICE_STOP_S, LOOP_GRACE_S
from stimulator.record.recorder import Recorder
from tests.console_fixture import children_of, console
from tests.session_records import Rows, force_panel_drawn, post, records, stand, wait_records

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def loop_pid(tmp: Path) -> int:
    out = subprocess.run(
        ["pgrep", "-f", f"stimulator.runtime.loop_main.*{tmp}"], capture_output=True, text=True
    ).stdout.split()
    assert len(out) == 1, out
    return int(out[0])


def test_the_record_is_append_only(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "r.sqlite")
    rec.start_session("p", "sim", {})
    rec.record("event", {"detail": "x", "nan": float("nan")})
    assert rec.flush()
    rec.close()
    conn = sqlite3.connect(tmp_path / "r.sqlite")
    for sql in ("UPDATE records SET kind = 'y'", "DELETE FROM records", "DELETE FROM sessions"):
        with pytest.raises(sqlite3.DatabaseError, match="append-only"):
            conn.execute(sql)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    payload = json.loads(
        conn.execute("SELECT payload FROM records WHERE kind='event'").fetchone()[0]
    )
    assert payload == {"detail": "x", "nan": None}  # NaN is not JSON: stored as null


def _states(rows: Rows) -> list[str]:
    """The walker's states in the record's telemetry, each run of one state once."""
    seen: list[str] = []
    for k, p in rows:
        if k == "telemetry" and (not seen or seen[-1] != p["state"]):
            seen.append(p["state"])
    return seen


def _swings_done(rows: Rows) -> int:
    """How many swings the record shows over, back in double stance."""
    states = _states(rows)
    return sum(
        1
        for before, after in itertools.pairwise(states)
        if before.startswith("SWING_") and after == "STANCE"
    )


def _standing(db: Path, swings_done: int = 0) -> None:
    """Until the record shows the patient in double stance after ``swings_done``
    swings (instead of a fixed sleep long enough for a stand-up or a swing)."""
    wait_records(
        db, lambda rows: _swings_done(rows) >= swings_done and _states(rows)[-1:] == ["STANCE"]
    )


@pytest.mark.slow
def test_kill_9_of_the_host_loop_keeps_every_acknowledged_command(tmp_path: Path) -> None:
    device_log = tmp_path / "device.jsonl"
    hardware = CONFIGS / "hardware" / "mizrahi-6ch.yaml"
    link = f"sim:serial?plant=1&profile={hardware}&log={device_log}"
    with console(tmp_path, "--link", link) as c:
        stand(c)
        time.sleep(1.5)
        for side in ("left", "right"):
            post(c, "/api/press", {"handle": side, "control": "swing"})
            time.sleep(0.3)  # mid-swing: commands in flight
        os.kill(loop_pid(tmp_path), signal.SIGKILL)
        wait_records(c.db, lambda rows: any(k == "loop_exit" for k, _ in rows))
    acked = [p for k, p in records(c.db, "command") if p["outcome"] == "ack"]
    applied = [
        json.loads(line)["event"]
        for line in device_log.read_text().splitlines()
        # The session's Connect precedes the loop's recording; the rest counts.
        if line.endswith("}") and json.loads(line)["event"] in COMMANDS | {"estop"}
    ]
    acked_names = [p["name"] for p in acked]
    # The client's own set-up (SetSafetyTiming) precedes the loop's
    # recording; from the first recorded command on, the record and the
    # device's log agree command for command. The device applies, then acks;
    # the host records on receipt: at most the exchanges in flight at the
    # kill (one command, plus an e-stop) are applied but not recorded, and
    # nothing is recorded that was not applied.
    start = next(k for k in range(4) if applied[k : k + len(acked)] == acked_names)
    assert len(applied) - (start + len(acked)) in (0, 1, 2), (len(applied), start, len(acked))
    assert len(acked) > 20


@pytest.mark.slow
def test_kill_9_of_the_console_leaves_a_clean_record_and_the_patient_sat_down(
    tmp_path: Path,
) -> None:
    """The console killed while the patient stands: the record is clean up to
    its last commit (no clean end), the loop (parent-death SIGTERM) sits the
    patient down on the device, which the keeper holds until the loop has
    left, and then no process of the console is left."""
    with console(tmp_path) as c:
        stand(c)
        wait_records(
            c.db,
            lambda rows: any(k == "telemetry" and p["state"] == "STANCE" for k, p in rows),
        )
        assert len(children_of(tmp_path)) == 3  # loop, device keeper, device
        c.proc.kill()
        c.proc.wait()
        # The keeper may hold the device for a loop still sitting the patient
        # down (LOOP_GRACE_S), then gives it DEVICE_STOP_S to stop: the bound
        # waited for is the design's (about 1.5 s idle, more on a loaded
        # machine), and the keeper's own record says which way it went.
        end = time.monotonic() + LOOP_GRACE_S + DEVICE_STOP_S + 5
        while children_of(tmp_path) and time.monotonic() < end:
            time.sleep(0.1)
        left = children_of(tmp_path)
        (keeper_log,) = (tmp_path / "device-logs").glob("device-*.keeper.log")
        keeper = keeper_log.read_text()
        assert left == [], "nothing outlives the console: " + "; ".join(
            subprocess.run(["ps", "-o", "pid,stat,etime,args", "-p", str(pid)],
                           capture_output=True, text=True).stdout.replace("\n", " | ")
            for pid in left
        ) + "\nkeeper:\n" + keeper  # fmt: skip
    # The device stopped because the loop had left, not because the keeper gave up on it.
    assert "loops gone: terminating the device" in keeper, keeper
    assert "still running after" not in keeper and "did not stop" not in keeper, keeper
    rows = records(c.db)
    assert rows and not any(k == "session_end" for k, _ in rows)
    assert any(k == "telemetry" and p["state"] == "STANCE" for k, p in rows)
    (log,) = (tmp_path / "device-logs").glob("device-*.jsonl")
    device = [json.loads(line) for line in log.read_text().splitlines() if line.endswith("}")]
    phases = [r["phase"] for r in device if r["event"] == "SetPhase"]
    arms = [r["armed"] for r in device if r["event"] == "Arm"]
    # stood up, then the program's sit-down to standby, then disarmed
    assert phases[-3:] == [Phase.STANCE, Phase.SIT_DOWN, Phase.STANDBY], phases
    assert arms[-1] == 0
    assert not any(r["event"].startswith("fallback") for r in device), "no fallback needed"


@pytest.mark.slow
def test_sessions_and_report_read_a_session_back(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with console(tmp_path) as c:
        stand(c)
        _standing(c.db)  # these three were fixed sleeps of 1.5, 1.0 and 0.8 s
        post(c, "/api/press", {"handle": "left", "control": "swing"})
        _standing(c.db, swings_done=1)
        post(c, "/api/press", {"handle": "left", "control": "swing"})  # refused? no: right stance
        _standing(c.db, swings_done=2)
        post(c, "/api/press", {"handle": "right", "control": "run"})
        wait_records(
            c.db,
            lambda rows: (
                [p["state"] for k, p in rows if k == "telemetry"][-1:] == ["STANDBY"]
                and any(k == "emg" for k, _ in rows)
            ),
        )
    db = c.db
    assert fes(["sessions", "list", "--db", str(db)]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert listed[0].split()[:3] == ["id", "started", "(UTC)"], "a header line"
    assert "demo-001" in listed[1] and "cleanly" in listed[1]
    assert "(virtual stimulator)" in listed[1], "the link of a virtual session is filled"
    assert fes(["sessions", "show", "1", "--db", str(db)]) == 0
    shown = capsys.readouterr().out
    assert "steps 2" in shown and "records by kind" in shown
    out = tmp_path / "export"
    assert fes(["sessions", "export", "1", "--db", str(db), "--out", str(out)]) == 0
    for name in ("records.csv", "telemetry.csv", "mwave.csv", "emg.csv", "session.edf"):
        assert (out / name).stat().st_size > 100, name
    with (out / "telemetry.csv").open() as fh:
        table = list(csv.DictReader(fh))
    # the virtual device's muscles are logged in its own process: the export
    # takes each row's force from the bench records
    forces = [float(r["ch1_force_n"]) for r in table if r["ch1_force_n"]]
    assert len(forces) > len(table) // 2 and max(forces) > 100
    blocks = list(EdfReplay(out / "session.edf", 2500.0).blocks())
    assert blocks and blocks[0].channel == 1
    report = tmp_path / "report"
    assert fes(["report", "1", "--db", str(db), "--out", str(report)]) == 0
    summary = json.loads((report / "summary.json").read_text())
    assert summary["steps"] == 2 and summary["charge_mc"]["1"] > 0
    assert summary["peak_force_n"]["1"] > 100 and summary["peak_force_n"]["2"] > 100
    assert summary["link"].endswith("(virtual stimulator)")
    assert summary["ended"] == "seated and disarmed"
    assert force_panel_drawn(report / "report.png")
    page = (report / "report.html").read_text()
    assert "FES session 1" in page
    assert "<th></th>" not in page, "no blank header row"
    assert "<th scope='row'>link</th><td>serial:" in page
    assert fes(["sessions", "show", "99", "--db", str(db)]) == 1
