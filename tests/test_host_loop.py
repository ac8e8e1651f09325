"""The host loop on the embedded virtual stimulator: scripted walker input
through conditioning, state machine, supervisor and link."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import pytest

from control.loop import HostLoop
from control.walker_fsm import WalkerState
from hal.config_loader import load_model
from hal.profile import HardwareProfile
from hal.protocol import Control, DeviceState, Handle
from hal.walker import RawInput, ScriptedSource
from stimulator.client import StimulatorClient
from stimulator.demo import DEFAULT_HARDWARE, DEFAULT_PATIENT
from stimulator.patient import channel_plans
from tests.walker_fixtures import FAST, programmed_loop

R, L = Handle.RIGHT, Handle.LEFT


def press(t: float, handle: Handle, control: Control, hold: float = 0.1) -> list[RawInput]:
    return [RawInput(t, handle, control, True), RawInput(t + hold, handle, control, False)]


@pytest.fixture
def loop() -> Iterator[HostLoop]:
    yield from programmed_loop()


def test_stand_step_sit_on_the_virtual_stimulator(loop: HostLoop) -> None:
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
    assert stats.command_errors == 0 and stats.ticks > 150
    # Lateness is a benchmark figure (bench/loop_timing.py), not a test bound.


def test_walker_chord_while_standing_sits_the_patient_down(loop: HostLoop) -> None:
    """Issue 25, item 4: the two-button chord a hurried step makes is a
    controlled sit-down while standing (category 1), never a cut."""
    raws = press(0.1, R, Control.RUN) + press(1.0, L, Control.SWING) + press(1.1, R, Control.SWING)
    loop.script = ScriptedSource(sorted(raws, key=lambda r: r.t_s))
    loop.run(until=lambda h: h.now_s() > 2.4)
    assert not loop.supervisor.latched
    assert not any(e["kind"] == "estop" for e in loop.events)
    assert any("walker stop, sitting down" in e["detail"] for e in loop.events)
    assert loop.state is WalkerState.STANDBY, "sat down on the programme's ramp"
    sitting = [r for r in loop.timeline if r.state == "SIT_DOWN"]
    assert len(sitting) >= 5, "a ramp, not a cut"
    quad = [r.commanded_ma[1] for r in sitting]
    assert quad[0] > 0 and all(b <= a + 1e-9 for a, b in itertools.pairwise(quad))
    assert isinstance(loop.stim, StimulatorClient)
    assert loop.stim.device_state is not DeviceState.ESTOP


def test_walker_chord_while_seated_is_a_stop(loop: HostLoop) -> None:
    raws = press(0.1, L, Control.SWING) + press(0.2, R, Control.SWING)
    loop.script = ScriptedSource(sorted(raws, key=lambda r: r.t_s))
    loop.run(until=lambda h: h.now_s() > 0.6)
    assert loop.supervisor.latched
    assert isinstance(loop.stim, StimulatorClient)
    assert loop.stim.wait_for(lambda s: s.device_state is DeviceState.ESTOP, 1.0)
    assert any(e["kind"] == "estop" for e in loop.events)
    loop.reset_emergency_stop()
    assert loop.state is WalkerState.STANDBY


def test_fatigue_controller_runs_in_the_loop_behind_the_supervisor() -> None:
    """Stance intensity of both quadriceps from the standing controller, fed
    by the bench's force transducers (the embedded device's muscles); the
    stand-up ramp stays the state machine's and the supervisor still bounds
    every command (ceiling 220 mA, rise rate)."""
    from control.stance_control import ForceReading
    from stimulator.patient import load_patient
    from stimulator.stance_setup import on_both_quads, stance_control_for

    hardware = load_model(HardwareProfile, DEFAULT_HARDWARE)
    patient = load_patient(DEFAULT_PATIENT)
    with StimulatorClient.open("sim:can?plant=1", hardware) as stim:
        bank = stim.bench_muscles()
        assert bank is not None
        host = HostLoop(stim, channel_plans(patient), FAST)
        host.program_device()
        choice = stance_control_for(patient, on_both_quads(patient, ["force"]))
        assert choice.control is not None, choice.summary
        host.stance = choice.control
        host.stance_sensors = lambda: [ForceReading(ch, bank.force_n(ch)) for ch in (1, 2)]
        host.script = ScriptedSource(press(0.2, R, Control.RUN))
        host.run(until=lambda h: h.now_s() > 5.0)
    stance = [r for r in host.timeline if r.state == "STANCE"]
    assert stance
    late = [r for r in stance if r.t_s > 4.0]
    # the controller took the program's 160 mA down to what 1.2 x 188.5 N
    # needs (about 105 mA on the fresh muscle)
    assert late, "still standing after 4 s"
    assert all(90 <= r.commanded_ma[1] <= 130 for r in late), [r.commanded_ma[1] for r in late]
    assert all(r.commanded_ma[c] <= 220 for r in host.timeline for c in (1, 2))
    assert abs(bank.force_n(1) - 226.2) < 30.0, bank.force_n(1)
    # The supervisor's rise-rate limit (1200 mA/s) held although the controller
    # allowed more: per tick, against the time the tick actually took (a
    # loaded machine stretches ticks, and the limit with them). The slack is
    # the 0.1 mA resolution and the rows' 0.1 ms rounding of t.
    rate = FAST.limits.max_rise_ma_per_s
    assert rate == 1200
    for a, b in itertools.pairwise(stance):
        rise = b.commanded_ma[1] - a.commanded_ma[1]
        assert rise <= rate * (b.t_s - a.t_s) + 0.2, (a, b)
