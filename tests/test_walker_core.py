"""One behaviour for host and device (issue 18): the walker state machine is one
definition, ``hal.walker_core.WalkerCore``, that the host's
``control.walker_fsm.WalkerStateMachine`` and the device's local-mode
executor both run. Here: that both use it (and nothing of their own), the
core's standing-with-rests and sitting-exercise kinds, and the property that
the same input script and clock give the same outputs through the host state
machine and through the device executor behind its kernel."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

import control.walker_fsm as host_fsm
from control.training import load_training_program
from control.walker_fsm import WalkerStateMachine
from hal.configs import CONFIGS_DIR
from hal.protocol import Control, Handle, Mode, Phase
from hal.walker import InputConditioner, InputEvent, InputEventKind, RawInput
from hal.walker_core import (
    Activity,
    EstopChord,
    ProgramKind,
    WalkerCore,
    WalkerState,
    conditioner_settings,
)
from sim.program_executor import LocalExecutor
from tests.local_fixtures import CEILINGS, CHANNELS, START_US, image_of, local_driver

ROOT = Path(__file__).resolve().parent.parent
L, R = Handle.LEFT, Handle.RIGHT


def press(core: WalkerCore, t: float, handle: Handle, control: Control) -> None:
    core.on_event(InputEvent(t, handle, control, InputEventKind.PRESS))


def program(name: str):  # type: ignore[no-untyped-def]
    return load_training_program(CONFIGS_DIR / "programs" / f"{name}.yaml")


# --------------------------------------------------------- one definition
def test_host_and_device_run_the_same_core() -> None:
    """The host class adds nothing but the compilation of its programme; the
    device executor holds a WalkerCore built from the stored image."""
    assert issubclass(WalkerStateMachine, WalkerCore)
    own = {
        name
        for name, value in vars(WalkerStateMachine).items()
        if inspect.isfunction(value) and name != "__init__"
    }
    assert own == set(), f"the host state machine defines behaviour of its own: {own}"
    tree = ast.parse(Path(host_fsm.__file__).read_text())
    defined = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert defined == {"__init__"}
    d = local_driver("standard-walk")
    assert d.fw.executor is not None
    assert type(d.fw.executor.core) is WalkerCore
    source = Path(inspect.getfile(LocalExecutor)).read_text()
    assert "from hal.walker_core import" in source
    # The host compiles the programme to the image's resolution: the numbers
    # it runs are the numbers the device decodes from the stored image.
    walk = program("standard-walk")
    host = WalkerStateMachine(walk, CHANNELS, CEILINGS)
    assert host.spec == d.fw.executor.core.spec


# ------------------------------------------------------------- the kinds
def test_standing_bouts_sit_down_by_themselves_and_rests_are_enforced() -> None:
    core = WalkerStateMachine(program("stand-with-rests"), CHANNELS, CEILINGS)
    spec = core.spec
    assert spec.kind is ProgramKind.STAND and spec.bouts == 5
    press(core, 0.0, R, Control.RUN)
    assert core.tick(spec.stand_up_ramp_s).state is WalkerState.STANCE
    press(core, 3.0, L, Control.SWING)
    refused = core.tick(3.0).events
    assert refused[-1].detail == "left swing: this stand programme does not step"
    t_sit = spec.stand_up_ramp_s + spec.stand_s
    d = core.tick(t_sit)
    assert d.state is WalkerState.SIT_DOWN and "standing time over" in d.events[-1].detail
    t_seated = t_sit + spec.sit_down_ramp_s
    d = core.tick(t_seated)
    assert d.state is WalkerState.STANDBY and core.bouts_done == 1
    assert all(v == 0 for v in d.currents_ma.values())
    assert core.activity(t_seated + 1) is Activity.RESTING
    press(core, t_seated + 10, R, Control.RUN)
    d = core.tick(t_seated + 10)
    assert d.state is WalkerState.STANDBY
    assert d.events[-1].detail == f"right run: resting: {spec.rest_s - 10:.0f} s left"
    d = core.tick(t_seated + spec.rest_s)
    assert d.events[-1].detail == "rest over: press run to stand"
    press(core, t_seated + spec.rest_s + 1, R, Control.RUN)
    assert core.tick(t_seated + spec.rest_s + 1).state is WalkerState.STAND_UP


def test_the_last_bout_completes_the_programme() -> None:
    core = WalkerStateMachine(program("stand-with-rests"), CHANNELS, CEILINGS)
    spec = core.spec
    t = 0.0
    for _ in range(spec.bouts):
        press(core, t, R, Control.RUN)
        t += spec.stand_up_ramp_s + spec.stand_s + spec.sit_down_ramp_s
        for step in range(int(spec.stand_up_ramp_s + spec.stand_s + spec.sit_down_ramp_s) + 1):
            core.tick(t - spec.stand_up_ramp_s - spec.stand_s - spec.sit_down_ramp_s + step)
        core.tick(t)
        t += spec.rest_s + 0.1
        core.tick(t)
    assert core.bouts_done == spec.bouts and core.activity(t) is Activity.COMPLETE
    press(core, t, R, Control.RUN)
    assert core.tick(t).events[-1].detail == f"right run: all {spec.bouts} standing bouts done"


def test_sitting_exercise_cycles_alternate_legs_and_stay_seated() -> None:
    core = WalkerStateMachine(program("sit-quadriceps"), CHANNELS, CEILINGS)
    spec = core.spec
    assert spec.kind is ProgramKind.SIT and spec.alternate
    press(core, 0.0, R, Control.RUN)
    phases, peaks = set(), {1: 0.0, 2: 0.0}
    first_cycle: list[tuple[float, float, float]] = []
    second_cycle: list[tuple[float, float, float]] = []
    t = 0.0
    while t <= 2 * spec.cycle_s:
        d = core.tick(t)
        phases.add(d.phase)
        cycle = first_cycle if t < spec.cycle_s else second_cycle
        cycle.append((t, d.currents_ma[1], d.currents_ma[2]))
        for ch in (1, 2):
            peaks[ch] = max(peaks[ch], d.currents_ma[ch])
        t = round(t + 0.1, 6)
    assert phases == {Phase.STANDBY}, "a seated exercise never leaves STANDBY"
    assert peaks == {1: 120.0, 2: 120.0}
    assert all(right == 0 for _, _, right in first_cycle), "one leg per repetition"
    ramp = [left for tt, left, _ in first_cycle if tt <= spec.ramp_up_s]
    assert ramp == sorted(ramp) and ramp[-1] == 120.0, "ramped up, not switched on"
    assert all(left == 0 for _, left, _ in second_cycle[:-1]), "the second: the right leg"
    # Stopped early with the run button: ramped down, then the count is kept.
    t_stop = 2 * spec.cycle_s + spec.ramp_up_s + 1.0
    core.tick(t_stop)
    level = core.tick(t_stop).currents_ma[1]
    press(core, t_stop, R, Control.RUN)
    core.tick(t_stop)
    halfway = core.tick(t_stop + spec.ramp_down_s / 2).currents_ma[1]
    assert 0 < halfway < level
    core.tick(t_stop + spec.ramp_down_s)
    assert not core.exercising and core.repetitions_done == 3


def test_sitting_exercise_ends_after_its_repetitions_or_its_total_time() -> None:
    core = WalkerStateMachine(program("sit-quadriceps"), CHANNELS, CEILINGS)
    spec = core.spec
    press(core, 0.0, R, Control.RUN)
    t = 0.0
    while core.exercising and t < spec.total_s + 10:
        core.tick(t)
        t = round(t + 0.5, 6)
    assert core.repetitions_done == spec.repetitions
    assert t <= spec.repetitions * spec.cycle_s + 1.0 <= spec.total_s
    press(core, t, R, Control.RUN)
    assert core.tick(t).events[-1].detail.endswith(f"all {spec.repetitions} repetitions done")


def test_a_start_block_refuses_the_stand_up_with_its_reason() -> None:
    core = WalkerStateMachine(program("standard-walk"), CHANNELS, CEILINGS)
    core.block_start("battery: 1.0 mAh left, a stand-up and its sit-down need 21.0 mAh")
    press(core, 0.0, R, Control.RUN)
    d = core.tick(0.1)
    assert d.state is WalkerState.STANDBY
    assert d.events[-1].detail == f"right run: {core.start_block}"


# -------------------------------------------------------- equivalence
EVENTS = st.lists(
    st.tuples(
        st.integers(0, 300),  # the press, in 20 ms ticks
        st.sampled_from([1, 2, 5, 10, 20, 40, 60, 100]),  # held for this many ticks
        st.sampled_from(list(Handle)),
        st.sampled_from(
            [
                Control.RUN,
                Control.RUN,
                Control.SWING,
                Control.SWING,
                Control.LATERAL,
                Control.MEDIAL,
                Control.FORWARD,
                Control.BACKWARD,
            ]
        ),
    ),
    max_size=25,
)
TICK_US = 20_000


def run_host(name: str, script: list[tuple[int, int, Handle, Control]], ticks: int):  # type: ignore[no-untyped-def]
    """The host state machine behind the loop's own input path: link inputs
    conditioned without a second debounce, the e-stop chord (after which the
    device reports itself not armed), then the FSM."""
    fsm = WalkerStateMachine(program(name), CHANNELS, CEILINGS)
    conditioner = InputConditioner(conditioner_settings(fsm.spec))
    chord = EstopChord()
    out = []
    for k in range(1, ticks + 1):
        t = (START_US + k * TICK_US) / 1e6
        for start, hold, handle, control in script:
            if start == k:
                conditioner.feed(RawInput(t, handle, control, True))
            if start + hold == k:
                conditioner.feed(RawInput(t, handle, control, False))
        for ev in conditioner.tick(t):
            if chord.is_chord(ev):
                if fsm.walker_stop(t, "both swing buttons"):
                    fsm.emergency_stop(t, "both swing buttons")
                    fsm.set_armed(False)
                continue
            fsm.on_event(ev)
        demand = fsm.tick(t)
        out.append((demand.state, demand.currents_ma))
    return out


def run_device(name: str, script: list[tuple[int, int, Handle, Control]], ticks: int):  # type: ignore[no-untyped-def]
    """The device in local mode, the handle units pressing the same script on
    the same clock; its outputs as the kernel accepted them (the demand). No
    host heartbeats: the session it was set up with ends on the way, which
    in local mode changes nothing."""
    d = local_driver(name)
    fw = d.fw
    out = []
    for k in range(1, ticks + 1):
        now = START_US + k * TICK_US
        for start, hold, handle, control in script:
            if start == k:
                fw.walker_event(handle, control, True, now)
            if start + hold == k:
                fw.walker_event(handle, control, False, now)
        fw.tick(now)
        ex = fw.executor
        assert ex is not None
        out.append((ex.core.state, {c: ch.target_ma for c, ch in fw.channels.items()}))
    return out, fw


def equivalent(name: str, script: list[tuple[int, int, Handle, Control]], ticks: int = 400) -> None:
    host = run_host(name, script, ticks)
    device, fw = run_device(name, script, ticks)
    assert fw.local_refusals == 0, "the kernel refused nothing the programme asked"
    assert fw.session is None, "the host's session ended on the way"
    for k, (h, dv) in enumerate(zip(host, device, strict=True)):
        assert h[0] == dv[0], (k, h, dv)
        assert h[1] == dv[1], (k, h, dv)


@settings(max_examples=40, deadline=None)
@given(EVENTS)
def test_the_same_script_gives_the_same_outputs_on_host_and_device_walk(
    script: list[tuple[int, int, Handle, Control]],
) -> None:
    equivalent("standard-walk", script)


@settings(max_examples=15, deadline=None)
@given(EVENTS)
def test_the_same_script_gives_the_same_outputs_on_host_and_device_other_kinds(
    script: list[tuple[int, int, Handle, Control]],
) -> None:
    equivalent("stand-with-rests", script)
    equivalent("sit-quadriceps", script)


def test_equivalence_of_held_joysticks_and_stuck_buttons() -> None:
    """Repeats at the programme's rate, a stuck button, the e-stop chord."""
    script = [
        (10, 5, Handle.RIGHT, Control.RUN),
        (150, 2, Handle.LEFT, Control.LATERAL),
        (160, 100, Handle.LEFT, Control.FORWARD),
        (170, 2, Handle.RIGHT, Control.MEDIAL),
        (175, 80, Handle.RIGHT, Control.BACKWARD),
        (280, 3, Handle.LEFT, Control.SWING),
        (330, 3, Handle.RIGHT, Control.SWING),
        (345, 3, Handle.LEFT, Control.SWING),  # within 0.3 s: the walker's e-stop
    ]
    equivalent("standard-walk", script)
    stuck = [(10, 480, Handle.LEFT, Control.FORWARD), (20, 2, Handle.LEFT, Control.LATERAL)]
    equivalent("standard-walk", stuck, ticks=500)


def test_equivalence_on_the_ten_step_walk() -> None:
    """The shipped short walk: stand, two adjustments, ten steps, sit."""
    script: list[tuple[int, int, Handle, Control]] = []
    from hal.walker import load_script

    walk = load_script(str(CONFIGS_DIR / "walker" / "short-walk.yaml"))
    for ev in walk.events:
        script.append(
            (
                round(ev.t_s * 1e6 / TICK_US),
                max(1, round(ev.hold_s * 1e6 / TICK_US)),
                Handle[ev.handle.upper()],
                Control[ev.control.upper()],
            )
        )
    equivalent("standard-walk", [s for s in script if s[0] < 380])
    assert image_of("standard-walk").core.kind is ProgramKind.WALK
    assert local_driver("standard-walk").fw.mode is Mode.LOCAL
