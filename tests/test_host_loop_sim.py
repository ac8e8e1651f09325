"""The host loop on the virtual stimulator in simulated time: scripted
walker input through conditioning, state machine, supervisor, link and the
device (and its muscles), all on one clock driven by the test
(``tests/sim_world.py``). Deterministic: the same script gives the same
timeline, on any machine at any load.

Moved from tests/test_host_loop.py with every assertion; the real-time
``HostLoop.run`` at 50 Hz keeps its one smoke test there."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator

import pytest

from control.loop import HostLoop
from control.walker_fsm import WalkerState
from hal.config_loader import load_model
from hal.profile import HardwareProfile
from hal.protocol import Control, DeviceState, Handle
from hal.walker import RawInput, ScriptedSource
from sim.plant.giat import GiatMizrahiPlant
from sim.plant_bank import PlantBank
from stimulator.clients.client import StimulatorClient
from stimulator.prescription.patient import PatientProfile, channel_plans
from stimulator.runtime.demo import DEFAULT_HARDWARE, DEFAULT_PATIENT
from tests.sim_world import SimWorld
from tests.walker_fixtures import FAST

pytestmark = pytest.mark.sim_time
R, L = Handle.RIGHT, Handle.LEFT
HARDWARE = load_model(HardwareProfile, DEFAULT_HARDWARE)


def press(t: float, handle: Handle, control: Control, hold: float = 0.1) -> list[RawInput]:
    return [RawInput(t, handle, control, True), RawInput(t + hold, handle, control, False)]


def programmed(world: SimWorld) -> HostLoop:
    patient = load_model(PatientProfile, DEFAULT_PATIENT)
    stim = world.open_client()
    host = world.host_loop(stim, channel_plans(patient), FAST)
    host.program_device()
    return host


def run(world: SimWorld, loop: HostLoop, until: Callable[[HostLoop], bool]) -> None:
    """``loop.run(until=...)``, on the simulated clock."""
    world.clock.attach_loop(loop)
    try:
        assert world.clock.run_until(lambda: until(loop), 60.0)
    finally:
        world.clock.detach_loop()


@pytest.fixture
def world() -> Iterator[SimWorld]:
    yield SimWorld(HARDWARE)


@pytest.fixture
def loop(world: SimWorld) -> Iterator[HostLoop]:
    host = programmed(world)
    yield host
    assert isinstance(host.stim, StimulatorClient)
    host.stim.close()


def walk(world: SimWorld, loop: HostLoop) -> set[WalkerState]:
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

    run(world, loop, until)
    return seen


def test_stand_step_sit_on_the_virtual_stimulator(world: SimWorld, loop: HostLoop) -> None:
    seen = walk(world, loop)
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
    assert loop.stats.command_errors == 0 and loop.stats.ticks > 150
    # On this clock the loop misses no period of its 3.6 s (the first and
    # the last are partial): the exact count that tests/test_host_loop.py's
    # real-time walk bounds from below only (a starved loop ticks less).
    periods = 3.6e9 / loop.period_ns
    assert periods - 2 <= loop.stats.ticks <= periods, loop.stats.ticks


def test_the_same_walk_gives_the_same_timeline() -> None:
    """Deterministic: nothing in the run reads the wall clock."""
    runs = []
    for _ in range(2):
        world = SimWorld(HARDWARE)
        loop = programmed(world)
        walk(world, loop)
        runs.append((list(loop.timeline), [dict(e) for e in loop.events], world.clock()))
    assert runs[0] == runs[1]


def test_walker_chord_while_standing_sits_the_patient_down(world: SimWorld, loop: HostLoop) -> None:
    """Issue 25, item 4: the two-button chord a hurried step makes is a
    controlled sit-down while standing (category 1), never a cut."""
    raws = press(0.1, R, Control.RUN) + press(1.0, L, Control.SWING) + press(1.1, R, Control.SWING)
    loop.script = ScriptedSource(sorted(raws, key=lambda r: r.t_s))
    run(world, loop, lambda h: h.now_s() > 2.4)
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


def test_walker_chord_while_seated_is_a_stop(world: SimWorld, loop: HostLoop) -> None:
    raws = press(0.1, L, Control.SWING) + press(0.2, R, Control.SWING)
    loop.script = ScriptedSource(sorted(raws, key=lambda r: r.t_s))
    run(world, loop, lambda h: h.now_s() > 0.6)
    assert loop.supervisor.latched
    assert isinstance(loop.stim, StimulatorClient)
    assert loop.stim.wait_for(lambda s: s.device_state is DeviceState.ESTOP, 1.0)
    assert any(e["kind"] == "estop" for e in loop.events)
    loop.reset_emergency_stop()
    assert loop.state is WalkerState.STANDBY


def test_fatigue_controller_runs_in_the_loop_behind_the_supervisor() -> None:
    """Stance intensity of both quadriceps from the standing controller, fed
    by the bench's force transducers (the device's muscles); the stand-up
    ramp stays the state machine's and the supervisor still bounds every
    command (ceiling 220 mA, rise rate)."""
    from control.stance_control import ForceReading
    from stimulator.prescription.patient import load_patient
    from stimulator.runtime.stance_setup import on_both_quads, stance_control_for

    patient = load_patient(DEFAULT_PATIENT)
    bank = PlantBank({c: GiatMizrahiPlant() for c in range(1, HARDWARE.channel_count + 1)})
    world = SimWorld(HARDWARE, plants=bank)
    host = programmed(world)
    choice = stance_control_for(patient, on_both_quads(patient, ["force"]))
    assert choice.control is not None, choice.summary
    host.stance = choice.control
    host.stance_sensors = lambda: [ForceReading(ch, bank.force_n(ch)) for ch in (1, 2)]
    host.script = ScriptedSource(press(0.2, R, Control.RUN))
    run(world, host, lambda h: h.now_s() > 5.0)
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
    # allowed more: per tick. The slack is the 0.1 mA resolution and the
    # rows' 0.1 ms rounding of t.
    rate = FAST.limits.max_rise_ma_per_s
    assert rate == 1200
    for a, b in itertools.pairwise(stance):
        rise = b.commanded_ma[1] - a.commanded_ma[1]
        assert rise <= rate * (b.t_s - a.t_s) + 0.2, (a, b)
