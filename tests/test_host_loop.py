"""The host loop on the embedded virtual stimulator: scripted walker input
through conditioning, state machine, supervisor and link."""

from __future__ import annotations

import pytest

from control.loop import HostLoop
from control.walker_fsm import WalkerState
from hal.config_loader import load_model
from hal.profile import HardwareProfile
from hal.protocol import Control, DeviceState, Handle
from hal.walker import RawInput, ScriptedSource
from stimulator.client import StimulatorClient
from stimulator.demo import DEFAULT_HARDWARE, DEFAULT_PATIENT
from stimulator.patient import PatientProfile, channel_plans
from tests.walker_fixtures import PROGRAM

FAST = PROGRAM.model_copy(
    update={
        "stand_up": PROGRAM.stand_up.model_copy(update={"ramp_s": 0.4}),
        "sit_down": PROGRAM.sit_down.model_copy(update={"ramp_s": 0.4}),
        "step": PROGRAM.step.model_copy(update={"swing_s": 0.3, "quad_return_ramp_s": 0.1}),
    }
)
R, L = Handle.RIGHT, Handle.LEFT


def press(t: float, handle: Handle, control: Control, hold: float = 0.1) -> list[RawInput]:
    return [RawInput(t, handle, control, True), RawInput(t + hold, handle, control, False)]


@pytest.fixture
def loop():  # type: ignore[no-untyped-def]
    hardware = load_model(HardwareProfile, DEFAULT_HARDWARE)
    patient = load_model(PatientProfile, DEFAULT_PATIENT)
    with StimulatorClient.open("sim:can", hardware) as stim:
        host = HostLoop(stim, channel_plans(patient), FAST)
        host.program_device()
        yield host


def test_stand_step_sit_on_the_virtual_stimulator(loop) -> None:  # type: ignore[no-untyped-def]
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
    assert all(r.commanded_ma[2] >= 60 for r in swing), "right quadriceps kept on"
    assert stats.command_errors == 0 and stats.ticks > 150
    assert stats.summary()["lateness_p99_ms"] < 20


def test_walker_estop_chord(loop) -> None:  # type: ignore[no-untyped-def]
    raws = press(0.1, R, Control.RUN) + press(1.0, L, Control.SWING) + press(1.1, R, Control.SWING)
    loop.script = ScriptedSource(sorted(raws, key=lambda r: r.t_s))
    loop.run(until=lambda h: h.now_s() > 1.5)
    assert loop.supervisor.latched
    assert loop.stim.wait_for(lambda s: s.device_state is DeviceState.ESTOP, 1.0)
    assert any(e["kind"] == "estop" for e in loop.events)
    loop.reset_emergency_stop()
    assert loop.state is WalkerState.STANDBY
