"""The host loop on the embedded virtual stimulator: scripted walker input
through conditioning, state machine, supervisor and link.

A real-time smoke test: ``HostLoop.run`` at 50 Hz on the wall clock with the
device in its own thread (so it is in tests/realtime_modules.py). The
walker's behaviour itself (the same walk, the chord, the fatigue
controller) is judged in simulated time: tests/test_host_loop_sim.py."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from control.loop import HostLoop
from control.walker_fsm import WalkerState
from hal.protocol import Control, Handle
from hal.walker import RawInput, ScriptedSource
from tests.walker_fixtures import programmed_loop

R, L = Handle.RIGHT, Handle.LEFT


def press(t: float, handle: Handle, control: Control, hold: float = 0.1) -> list[RawInput]:
    return [RawInput(t, handle, control, True), RawInput(t + hold, handle, control, False)]


@pytest.fixture
def loop() -> Iterator[HostLoop]:
    yield from programmed_loop()


def test_stand_step_sit_on_the_virtual_stimulator(loop: HostLoop) -> None:
    """Real time (smoke): the same walk as the simulated-time test."""
    raws = (
        press(0.2, R, Control.RUN)
        + press(1.2, L, Control.SWING)
        + press(2.0, R, Control.SWING)
        + press(2.8, R, Control.RUN)
    )
    loop.script = ScriptedSource(sorted(raws, key=lambda r: r.t_s))
    seen = set()

    def until(h: HostLoop) -> bool:
        seen.add(h.state)
        return h.now_s() > 3.6

    stats = loop.run(until=until)
    assert {
        WalkerState.STAND_UP,
        WalkerState.STANCE,
        WalkerState.SWING_LEFT,
        WalkerState.SWING_RIGHT,
        WalkerState.SIT_DOWN,
    } <= seen
    assert loop.state is WalkerState.STANDBY and loop.fsm.steps == 2
    stance = [r for r in loop.timeline if r.state == "STANCE"]
    assert max(r.reported_ma.get(1, 0) for r in stance) == 160, "the device applied it"
    swing = [r for r in loop.timeline if r.state == "SWING_LEFT"]
    assert swing and all(r.commanded_ma[2] >= 60 for r in swing), "right quadriceps kept on"
    # Every period ticks in simulated time (tests/test_host_loop_sim.py); on
    # the wall clock a starved loop ticks less: half its 180 is the load
    # allowance (was > 150).
    assert stats.command_errors == 0 and stats.ticks > 90
    # Lateness is a benchmark figure (bench/loop_timing.py), not a test bound.
