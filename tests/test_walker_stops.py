"""Issue 25, item 4: two kinds of stop, chosen on purpose.

* The device's own e-stop button and the console's STOP cut every output at
  once (category 0 of IEC 60204-1): tests/test_conformance.py,
  tests/test_console_stop.py.
* The walker's two-button chord, which a hurried step or a chattering
  contact makes, never drops a standing patient: standing it is a controlled
  sit-down on the programme's sit-down ramp (category 1), seated it is a
  stop. The same core decides on the host and on the device (local mode).
* A stuck button (held 8 s and more) is reported and ignored: it never
  forms the chord (docs/safety.md, "What the walker e-stop is")."""

from __future__ import annotations

import hypothesis
from hypothesis import strategies as st

from control.walker_fsm import WalkerStateMachine
from hal.protocol import Control, DeviceState, Handle, Phase
from hal.walker import InputConditioner, InputEvent, InputEventKind, RawInput
from hal.walker_core import EstopChord, WalkerState, conditioner_settings
from tests.local_fixtures import local_driver
from tests.walker_fixtures import CHANNELS, PROGRAM, make_fsm

L, R = Handle.LEFT, Handle.RIGHT
TICK_S = 0.01


def _run(fsm: WalkerStateMachine, until_s: float, t: float) -> float:
    while t < until_s:
        t = round(t + TICK_S, 3)
        fsm.tick(t)
    return t


@hypothesis.settings(max_examples=60, deadline=None, derandomize=True)
@hypothesis.given(
    chord_at_s=st.floats(0.05, 4.0).map(lambda v: round(v, 2)),
    step_at_s=st.sampled_from([None, 2.3, 2.6, 3.0]),
)
def test_the_chord_while_standing_is_a_ramped_sit_down_never_a_cut(
    chord_at_s: float, step_at_s: float | None
) -> None:
    """Whenever the chord comes (stand-up, stance, a swing, a sit-down), the
    standing channels fall no faster than the sit-down ramp and the patient
    ends seated; no stop is asked of the caller."""
    fsm = make_fsm()
    fsm.on_event(InputEvent(0.0, R, Control.RUN, InputEventKind.PRESS))
    t = 0.0
    demand = fsm.tick(t)
    prev = dict(demand.currents_ma)
    quads = (CHANNELS["quad_l"], CHANNELS["quad_r"])
    chorded = False
    stopped = False
    ramp_s = PROGRAM.sit_down.ramp_s
    while t < chord_at_s + 8.0:
        t = round(t + TICK_S, 3)
        if step_at_s is not None and abs(t - step_at_s) < TICK_S / 2:
            fsm.on_event(InputEvent(t, L, Control.SWING, InputEventKind.PRESS))
        if not chorded and t >= chord_at_s:
            chorded = True
            stopped = fsm.walker_stop(t, "both swing buttons")
        demand = fsm.tick(t)
        if chorded:
            # The stepping leg's quadriceps follows the step's own swing and
            # return ramp (a step's rule, tested with the steps); the other
            # standing channels only ever follow the sit-down ramp.
            checked = quads[1:] if step_at_s is not None else quads
            for ch in checked:
                level = PROGRAM.stance.current_ma["quad_l"]
                fell = prev.get(ch, 0.0) - demand.currents_ma.get(ch, 0.0)
                # the returning leg's quadriceps rises; none falls faster than the ramp
                assert fell <= level * TICK_S / ramp_s + 0.2, (t, ch, prev, demand.currents_ma)
        prev = dict(demand.currents_ma)
    assert not stopped, "standing: never a cut"
    assert fsm.state is WalkerState.STANDBY


def test_the_chord_while_seated_is_a_stop() -> None:
    fsm = make_fsm()
    assert fsm.walker_stop(0.5, "both swing buttons") is True


def test_a_stuck_button_never_forms_the_chord() -> None:
    """Held 9 s (reported stuck at 8 s, then ignored), then the other swing
    button: a normal step, not the chord."""
    fsm = make_fsm()
    conditioner = InputConditioner(conditioner_settings(fsm.spec))
    chord = EstopChord()
    seen: list[InputEventKind] = []
    chorded = False
    t = 0.0
    while t < 12.0:
        t = round(t + TICK_S, 3)
        if abs(t - 0.1) < TICK_S / 2:
            conditioner.feed(RawInput(t, R, Control.RUN, True))
        if abs(t - 0.3) < TICK_S / 2:
            conditioner.feed(RawInput(t, R, Control.RUN, False))
        if abs(t - 2.5) < TICK_S / 2:
            conditioner.feed(RawInput(t, L, Control.SWING, True))  # sticks
        if abs(t - 11.5) < TICK_S / 2:
            conditioner.feed(RawInput(t, R, Control.SWING, True))
        for ev in conditioner.tick(t):
            if ev.control is Control.SWING:
                seen.append(ev.kind)
            if chord.is_chord(ev):
                chorded = True
                continue
            fsm.on_event(ev)
        fsm.tick(t)
    assert InputEventKind.STUCK in seen
    assert not chorded
    assert fsm.state is not WalkerState.STANDBY, "still standing, nothing stopped"


def test_in_local_mode_the_chord_sits_the_patient_down_on_the_device() -> None:
    d = local_driver("standard-walk")
    d.walker(Handle.RIGHT, Control.RUN)
    d.advance(2_100_000)
    assert d.fw.phase is Phase.STANCE
    d.fw.walker_event(L, Control.SWING, True, d.now_us)
    d.fw.walker_event(R, Control.SWING, True, d.now_us + 50_000)
    d.advance(100_000)
    d.fw.walker_event(L, Control.SWING, False, d.now_us)
    d.fw.walker_event(R, Control.SWING, False, d.now_us)
    phases = set()
    for _ in range(60):
        d.advance(100_000)
        phases.add(d.fw.phase)
    events = [e.event for e in d.fw.log]
    assert "estop" not in events
    assert Phase.SIT_DOWN in phases
    assert (d.fw.phase, d.fw.state) == (Phase.STANDBY, DeviceState.ARMED)


def test_in_local_mode_the_chord_seated_is_a_stop() -> None:
    d = local_driver("standard-walk")
    d.fw.walker_event(L, Control.SWING, True, d.now_us)
    d.fw.walker_event(R, Control.SWING, True, d.now_us + 50_000)
    d.advance(100_000)
    assert d.fw.state is DeviceState.ESTOP
