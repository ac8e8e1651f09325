"""End to end through a real pty: the virtual stimulator in one process, the
host loop in another (python -m stimulator.runtime.loop_main), driven over its IPC.
The device's own log (JSON lines, flushed per entry) is the witness.

The real-time smoke: a whole walk, and the host process killed. The cases
that need no pty (a refused swing, the ceiling, both chords, the device's
fallback when the host goes) run in simulated time in tests/test_walker_sim.py,
and so does the whole walk with every assertion of ``test_full_walk``
(there its "no correction" cannot be broken by a loaded machine)."""

from __future__ import annotations

import os
import signal
import time

import pytest

from tests.waiting import eventually
from tests.walker_session import Session, check_full_walk

# Multi-second: the device and the host loop walking in two processes over a pty.
pytestmark = pytest.mark.slow

# How far a loaded machine may stretch a timed device phase: ticks that came
# late (CI measured 53 ms on the hold beside the parallel phase).
LATE_TICKS_MS = 400


def test_full_walk(session: Session) -> None:
    session.send(cmd="press", handle="right", control="run")
    session.transition("STANCE")
    for side in ("left", "right", "left", "right"):
        session.send(cmd="press", handle=side, control="swing")
        session.transition(f"SWING_{side.upper()}")
        session.transition("STANCE")
        time.sleep(0.4)  # the landing quadriceps ramps back before the next step
    session.send(cmd="press", handle="right", control="run")
    session.transition("STANDBY")
    status = session.status()
    supervisor = [m for m in session.seen if m.get("kind") == "supervisor"]
    check_full_walk(status["steps"], status["state"], session.device_log(), supervisor)


def test_host_killed_while_standing(session: Session) -> None:
    session.send(cmd="press", handle="right", control="run")
    session.transition("STANCE")
    time.sleep(0.3)
    t_kill = time.monotonic()
    os.kill(session.host.pid, signal.SIGKILL)
    session.host.wait(timeout=5)
    seen_at: list[float] = []

    def fallen_back() -> bool:
        events = [r["event"] for r in session.device_log()]
        if not seen_at and "fallback_hold" in events:
            seen_at.append(time.monotonic() - t_kill)
        return "fallback_done" in events

    eventually(fallen_back, 5.0)
    assert seen_at and seen_at[0] <= 0.25 + 0.15, seen_at
    log = {r["event"]: r for r in session.device_log()}
    hold, ramp, done = log["fallback_hold"], log["fallback_ramp"], log["fallback_done"]
    # The hold and the ramp count the device's bounded ticks, so a starved
    # device (clock_faults in its counters) stretches them in its own t_us but
    # never shortens them. Their exact lengths are checked in simulated time
    # (tests/test_walker_sim.py); here, only that real time never cuts them.
    hold_ms = (ramp["t_us"] - hold["t_us"]) / 1000
    ramp_ms = (done["t_us"] - ramp["t_us"]) / 1000
    assert 595 <= hold_ms <= 600 + LATE_TICKS_MS, hold_ms
    assert 995 <= ramp_ms <= 1000 + LATE_TICKS_MS, ramp_ms
    assert log["host_link_lost"]["phase"] == "STANCE"
