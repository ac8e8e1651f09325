"""kill -9 of each process at a seeded random point of a walk, with the
console recording (the documented behaviour, docs/safety.md rows 5, 6, 41,
45): the device's fallback when the host loop dies while the patient stands
(outputs off at once if seated), DEVICE LOST within the timeout when the
device dies, the loop sitting a standing patient down and nothing left
running when the console dies; every time, a session record that opens
cleanly."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

from hal.protocol import Phase
from stimulator.console.device_process import DEVICE_STOP_S, LOOP_GRACE_S
from tests.console_fixture import CHILD_PATTERNS, Console, children_of, console, describe
from tests.session_records import post, records, wait_records

# Multi-second: kill -9 of each process during a walk.
pytestmark = pytest.mark.slow


def _device_log(tmp: Path) -> list[dict[str, Any]]:
    (path,) = (tmp / "device-logs").glob("device-*.jsonl")
    return [json.loads(x) for x in path.read_text().splitlines() if x.endswith("}")]


def _pid(pattern: str) -> int:
    out = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout.split()
    assert len(out) == 1, (pattern, out)
    return int(out[0])


def _walk_until_random_point(c: Console, rng: random.Random) -> str:
    """Stand up, maybe step; return the walker state at the chosen moment."""
    wait_records(c.db, lambda rows: any(k == "ready" for k, _ in rows))
    post(c, "/api/arm", {})  # the console starts disarmed
    wait_records(
        c.db,
        lambda rows: any(k == "telemetry" and p["device_state"] == "ARMED" for k, p in rows),
    )
    post(c, "/api/press", {"handle": "right", "control": "run"})
    time.sleep(rng.uniform(0.2, 1.5))
    if rng.random() < 0.5:
        post(c, "/api/press", {"handle": "left", "control": "swing"})
        time.sleep(rng.uniform(0.05, 0.6))
    rows = records(c.db, "telemetry")
    return str(rows[-1][1]["state"]) if rows else "STANDBY"


@pytest.mark.parametrize("seed", [1, 2])
def test_kill_9_of_the_host_loop(tmp_path: Path, seed: int) -> None:
    rng = random.Random(seed)
    with console(tmp_path) as c:
        state = _walk_until_random_point(c, rng)
        os.kill(_pid(f"stimulator.runtime.loop_main.*{tmp_path}"), signal.SIGKILL)
        killed = time.monotonic()
        wait_records(c.db, lambda rows: any(k == "loop_exit" for k, _ in rows))
        time.sleep(max(0.0, 0.8 - (time.monotonic() - killed)))
        log = _device_log(tmp_path)
    events = [e["event"] for e in log]
    if state == "STANDBY":
        assert "fallback_hold" not in events
    else:
        assert "fallback_hold" in events, (state, events[-10:])
    assert records(c.db)  # opens cleanly (integrity_check inside)


@pytest.mark.parametrize("seed", [3, 4])
def test_kill_9_of_the_device(tmp_path: Path, seed: int) -> None:
    rng = random.Random(seed)
    with console(tmp_path) as c:
        _walk_until_random_point(c, rng)
        os.kill(_pid(f"stimulator.commands.cli device.*{tmp_path}"), signal.SIGKILL)
        t_kill = time.monotonic_ns()
        rows = wait_records(
            c.db,
            lambda rows: any(
                k == "telemetry" and not p["device_alive"] and p["t_host_ns"] > t_kill
                for k, p in rows
            ),
        )
        lost = next(
            p["t_host_ns"] for k, p in rows
            if k == "telemetry" and not p["device_alive"] and p["t_host_ns"] > t_kill
        )  # fmt: skip
        # the loop keeps running and says so. Within the 250 ms timeout and
        # a report is exact in simulated time (tests/test_host_link.py,
        # test_device_loss_is_detected_within_the_timeout_in_sim_time); here,
        # through the console's processes on a loaded 2-core machine, with a
        # load allowance (was 250 + 400).
        assert (lost - t_kill) / 1e6 < 250 + 2000
        # The console still answers: a dead device cannot confirm the stop.
        assert post(c, "/api/estop", {}) == 504
    assert records(c.db)


def _left_after(tmp: Path, patterns: tuple[str, ...], timeout_s: float) -> list[int]:
    end = time.monotonic() + timeout_s
    while children_of(tmp, patterns) and time.monotonic() < end:
        time.sleep(0.1)
    return children_of(tmp, patterns)


@pytest.mark.parametrize("seed", [5])
def test_kill_9_of_the_console(tmp_path: Path, seed: int) -> None:
    rng = random.Random(seed)
    with console(tmp_path) as c:
        state = _walk_until_random_point(c, rng)
        c.proc.kill()
        c.proc.wait()
        # The loop sits a standing patient down and leaves (its sit-down
        # bound is a few seconds; 20 s for a loaded machine); the device's
        # keeper then stops the device (it waits for the loop up to
        # LOOP_GRACE_S, then DEVICE_STOP_S for the device). Two steps, so a
        # failure says which one did not end.
        loop_left = _left_after(tmp_path, CHILD_PATTERNS[:1], 20)
        assert loop_left == [], ("the loop ends with the console", describe(loop_left))
        left = _left_after(tmp_path, CHILD_PATTERNS, LOOP_GRACE_S + DEVICE_STOP_S + 5)
        assert left == [], ("the device ends after the loop", describe(left), _loop_logs(tmp_path))
    rows = records(c.db)
    assert rows and not any(k == "session_end" for k, _ in rows)
    log = _device_log(tmp_path)
    phases = [r["phase"] for r in log if r["event"] == "SetPhase"]
    if state != "STANDBY":  # a standing patient was sat down, not dropped
        # The loop's own account of its end (its stderr, a file the console's
        # death does not take with it) says why, if it did not sit down.
        assert Phase.SIT_DOWN in phases and phases[-1] == Phase.STANDBY, (
            phases,
            _loop_logs(tmp_path),
        )
    assert [r["armed"] for r in log if r["event"] == "Arm"][-1] == 0, _loop_logs(tmp_path)
    # Nobody read the loop's pipe after the kill: its account is in its own log.
    accounts = [f.read_text() for f in tmp_path.rglob("loop-*.log")]
    assert any("the console is gone: the session ended (" in a for a in accounts), _loop_logs(
        tmp_path
    )


def _loop_logs(tmp: Path) -> dict[str, str]:
    """The last lines of each process log the session left (device-logs/*.log)."""
    return {f.name: f.read_text()[-1500:] for f in tmp.rglob("*.log")}
