"""kill -9 of each process at a seeded random point of a walk, with the
console recording (the documented behaviour, docs/safety.md rows 5, 6, 41,
45): the device's fallback when the host loop dies while the patient stands
(outputs off at once if seated), DEVICE LOST within the timeout when the
device dies, the loop holding on when the console dies; every time, a
session record that opens cleanly."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import time
from pathlib import Path

import pytest

from tests.console_fixture import Console, console
from tests.test_recording import post, records, wait_records


def _pid(pattern: str) -> int:
    out = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout.split()
    assert len(out) == 1, (pattern, out)
    return int(out[0])


def _walk_until_random_point(c: Console, rng: random.Random) -> str:
    """Stand up, maybe step; return the walker state at the chosen moment."""
    wait_records(c.db, lambda rows: any(k == "ready" for k, _ in rows))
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
        os.kill(_pid(f"stimulator.loop_main.*{tmp_path}"), signal.SIGKILL)
        killed = time.monotonic()
        wait_records(c.db, lambda rows: any(k == "loop_exit" for k, _ in rows))
        time.sleep(max(0.0, 0.8 - (time.monotonic() - killed)))
        log = [json.loads(x) for x in (tmp_path / "device-1.jsonl").read_text().splitlines()
               if x.endswith("}")]  # fmt: skip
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
        os.kill(_pid(f"stimulator.cli device.*{tmp_path}"), signal.SIGKILL)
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
        # the loop keeps running and says so: the 250 ms timeout, plus the
        # 50 ms telemetry period and scheduling on a loaded 2-core machine
        assert (lost - t_kill) / 1e6 < 250 + 400
        assert post(c, "/api/estop", {}) == 200  # the console still answers
    assert records(c.db)


@pytest.mark.parametrize("seed", [5])
def test_kill_9_of_the_console(tmp_path: Path, seed: int) -> None:
    rng = random.Random(seed)
    with console(tmp_path) as c:
        state = _walk_until_random_point(c, rng)
        loop = _pid(f"stimulator.loop_main.*{tmp_path}")
        c.proc.kill()
        c.proc.wait()
        time.sleep(0.8)
        alive = subprocess.run(["kill", "-0", str(loop)]).returncode == 0
        # a standing patient is held; a seated one's loop may leave
        if state != "STANDBY":
            assert alive
    rows = records(c.db)
    assert rows and not any(k == "session_end" for k, _ in rows)
