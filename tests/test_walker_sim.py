"""The walker cases of tests/test_walker_e2e.py that need no real pty, in
simulated time: the host loop and the virtual stimulator on one clock
(tests/sim_world.py), on the same fast hardware and programme as the two
processes there (tests/walker_session.py), pressed as its IPC presses, with
the device's own log as the witness. Deterministic: a loaded machine cannot
change a result.

Moved with every assertion; the walk through two processes over a pty and
the host killed with SIGKILL stay there as real-time smoke."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from control.loop import HostLoop
from control.program import WalkingProgram
from control.walker_fsm import WalkerState
from hal.config_loader import load_model
from hal.profile import HardwareProfile
from hal.protocol import Control, Handle
from hal.walker import RawInput
from stimulator.clients.client import StimulatorClient
from stimulator.prescription.patient import channel_plans, load_patient
from stimulator.runtime.demo import DEFAULT_PATIENT
from tests.sim_world import SimWorld
from tests.walker_session import check_full_walk, fast_configs

pytestmark = pytest.mark.sim_time
R, L = Handle.RIGHT, Handle.LEFT
# As long as the e2e session's waits (tests/walker_session.py): a bound, not a claim.
WAIT_S = 10.0


class Walk:
    """The world, the loop on its clock and the walker's handles."""

    def __init__(self, tmp: Path) -> None:
        hw, prog = fast_configs(tmp)
        self.world = SimWorld(load_model(HardwareProfile, hw))
        self.stim = self.world.open_client()
        self.loop = HostLoop(
            self.stim,
            channel_plans(load_patient(DEFAULT_PATIENT)),
            load_model(WalkingProgram, prog),
            clock_ns=self.world.clock,
            sender_thread=False,
        )
        self.loop.program_device()
        self.world.clock.attach_loop(self.loop)

    def close(self) -> None:
        self.world.clock.detach_loop()
        self.stim.close()

    @property
    def clock_s(self) -> float:
        return self.world.clock.seconds()

    def press(self, handle: Handle, control: Control, hold_s: float = 0.1) -> None:
        """As the IPC's press: down now, up ``hold_s`` later (the clock runs
        for the hold)."""
        t = self.loop.now_s()
        self.loop.press(RawInput(t, handle, control, True))
        self.run_for(hold_s)
        self.loop.press(RawInput(t + hold_s, handle, control, False))

    def run_for(self, t_s: float) -> None:
        self.world.clock.run_for(t_s)

    def until(self, done: Callable[[], bool], timeout_s: float = WAIT_S) -> None:
        assert self.world.clock.run_until(done, timeout_s), "timed out on the simulated clock"

    def reach(self, state: WalkerState) -> None:
        self.until(lambda: self.loop.state is state)

    def event(self, pred: Callable[[dict[str, Any]], bool]) -> dict[str, Any]:
        """The loop's first event that matches, waited for."""
        self.until(lambda: any(pred(e) for e in self.loop.events))
        return next(e for e in self.loop.events if pred(e))

    def logged(self, event: str) -> bool:
        """Whether the device has logged ``event`` (checked at every step of
        the clock, so it reads the firmware's log, not a copy of it)."""
        return any(e.event == event for e in self.world.device.firmware.log)

    def device_log(self) -> list[dict[str, Any]]:
        """The firmware's log as the device process writes it (JSON lines)."""
        return [
            {"t_us": e.t_us, "event": e.event, **e.detail} for e in self.world.device.firmware.log
        ]


@pytest.fixture
def walk(tmp_path: Path) -> Iterator[Walk]:
    w = Walk(tmp_path)
    try:
        yield w
    finally:
        w.close()


def test_full_walk_in_simulated_time_needs_no_correction(walk: Walk) -> None:
    """tests/test_walker_e2e.py's full walk, every assertion, on one clock:
    four steps and back to STANDBY, nothing refused by the device, both
    peroneal channels stimulated, and no supervisor correction. The last is
    the one a loaded machine can break over two processes (a stalled loop's
    next demand is a jump the supervisor rightly limits): here no tick is
    ever late, so it holds exactly."""
    walk.press(R, Control.RUN)
    walk.reach(WalkerState.STANCE)
    for side in (L, R, L, R):
        walk.press(side, Control.SWING)
        walk.reach(WalkerState.SWING_LEFT if side is L else WalkerState.SWING_RIGHT)
        walk.reach(WalkerState.STANCE)
        walk.run_for(0.4)  # the landing quadriceps ramps back before the next step
    walk.press(R, Control.RUN)
    walk.reach(WalkerState.STANDBY)
    supervisor = [e for e in walk.loop.events if e["kind"] == "supervisor"]
    check_full_walk(walk.loop.fsm.steps, walk.loop.state.value, walk.device_log(), supervisor)


def test_swing_pressed_while_sitting_is_refused(walk: Walk) -> None:
    walk.press(L, Control.SWING)
    ev = walk.event(lambda e: e["kind"] == "refused")
    assert ev["detail"] == "left swing: not standing"
    walk.run_for(0.3)
    assert not [
        r
        for r in walk.device_log()
        if r["event"] == "SetChannel" and r["channel"] == 3 and r["current_ma"] > 0
    ]


def test_intensity_raised_past_the_ceiling_stops_at_it(walk: Walk) -> None:
    """On the programme's levels (the standing controller off: with it, the
    joystick moves its margin, tests/test_stance_e2e.py)."""
    walk.press(R, Control.RUN)
    walk.reach(WalkerState.STANCE)
    walk.press(L, Control.LATERAL)
    t = walk.loop.now_s()
    walk.loop.press(RawInput(t, L, Control.FORWARD, True))  # held for 5 s
    walk.event(lambda e: e["kind"] == "refused" and "ceiling of 220" in e["detail"])
    walk.run_for(0.3)
    assert walk.loop.commanded_ma[1] == 220
    applied = [
        r["current_ma"]
        for r in walk.device_log()
        if r["event"] == "SetChannel" and r["channel"] == 1
    ]
    assert max(applied) == 220


def test_host_gone_while_standing_the_device_falls_back(walk: Walk) -> None:
    """The host's end of the line closed and its loop stopped, as a host
    process killed: the device's own fallback, on its configured hold
    (600 ms) and ramp (1000 ms)."""
    walk.press(R, Control.RUN)
    walk.reach(WalkerState.STANCE)
    walk.run_for(0.3)
    t_kill = walk.clock_s
    walk.world.clock.detach_loop()
    walk.stim.link.transport.close()
    seen_at: list[float] = []

    def fallen_back() -> bool:
        if not seen_at and walk.logged("fallback_hold"):
            seen_at.append(walk.clock_s - t_kill)
        return walk.logged("fallback_done")

    walk.until(fallen_back, 5.0)
    assert seen_at and seen_at[0] <= 0.25 + 0.15, seen_at
    log = {r["event"]: r for r in walk.device_log()}
    hold, ramp, done = log["fallback_hold"], log["fallback_ramp"], log["fallback_done"]
    assert (ramp["t_us"] - hold["t_us"]) / 1000 == pytest.approx(600, abs=5)
    assert (done["t_us"] - ramp["t_us"]) / 1000 == pytest.approx(1000, abs=5)
    assert log["host_link_lost"]["phase"] == "STANCE"


def test_walker_chord_while_standing_is_a_controlled_sit_down(walk: Walk) -> None:
    """Issue 25, item 4: the chord while standing sits the patient down on
    the programme's ramp; no e-stop, no output cut."""
    walk.press(R, Control.RUN)
    walk.reach(WalkerState.STANCE)
    t = walk.loop.now_s()
    walk.loop.press(RawInput(t, L, Control.SWING, True))
    walk.loop.press(RawInput(t, R, Control.SWING, True))
    walk.run_for(0.1)
    walk.loop.press(RawInput(t + 0.1, L, Control.SWING, False))
    walk.loop.press(RawInput(t + 0.1, R, Control.SWING, False))
    walk.reach(WalkerState.SIT_DOWN)
    walk.reach(WalkerState.STANDBY)
    walk.run_for(0.2)
    assert not [r for r in walk.device_log() if r["event"] == "estop"], "no stop: a sit-down"
    assert not walk.loop.supervisor.latched


def test_walker_chord_while_seated_sets_every_output_to_zero(walk: Walk) -> None:
    t = walk.loop.now_s()
    walk.loop.press(RawInput(t, L, Control.SWING, True))
    walk.loop.press(RawInput(t, R, Control.SWING, True))
    walk.event(lambda e: e["kind"] == "estop")
    walk.run_for(0.2)
    log = walk.device_log()
    estop = [r for r in log if r["event"] == "estop"]
    assert estop and estop[0]["source"] == "WALKER"
    after = [
        r
        for r in log
        if r["t_us"] > estop[0]["t_us"] and r["event"] == "SetChannel" and r["current_ma"] > 0
    ]
    assert not after, "nothing applied after the stop"
    assert walk.loop.supervisor.latched
    assert isinstance(walk.loop.stim, StimulatorClient)
