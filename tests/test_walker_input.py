from __future__ import annotations

import itertools
import time
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

from control.device_watch import DeviceView
from control.input_age import MAX_INPUT_AGE_S, REANCHOR_S, DeviceClockFloor
from control.loop import HostLoop
from control.walker_fsm import WalkerState
from hal.config_loader import ConfigError
from hal.protocol import Control, DeviceState, Handle, Phase
from hal.walker import (
    ConditionerSettings,
    InputConditioner,
    InputEventKind,
    RawInput,
    ScriptedSource,
    from_key,
    from_link,
    load_script,
)
from tests.waiting import eventually
from tests.walker_fixtures import programmed_loop

L, R = Handle.LEFT, Handle.RIGHT


def run(cond: InputConditioner, raws: list[RawInput], until_s: float, dt: float = 0.01):  # type: ignore[no-untyped-def]
    events = []
    t = 0.0
    pending = sorted(raws, key=lambda r: r.t_s)
    while t <= until_s + 1e-9:
        while pending and pending[0].t_s <= t:
            cond.feed(pending.pop(0))
        events.extend(cond.tick(t))
        t = round(t + dt, 6)
    return events


def test_debounce_ignores_bounces_and_confirms_presses() -> None:
    cond = InputConditioner(ConditionerSettings(debounce_s=0.03))
    bounce = [RawInput(0.10, L, Control.SWING, True), RawInput(0.115, L, Control.SWING, False)]
    press = [RawInput(0.50, L, Control.SWING, True), RawInput(0.70, L, Control.SWING, False)]
    events = run(cond, bounce + press, 1.0)
    assert [(e.kind, round(e.t_s, 2)) for e in events] == [
        (InputEventKind.PRESS, 0.53),
        (InputEventKind.RELEASE, 0.73),
    ]


def test_hold_to_repeat_at_a_bounded_rate() -> None:
    cond = InputConditioner(ConditionerSettings(repeat_delay_s=0.5, repeat_every_s=0.25))
    events = run(
        cond,
        [RawInput(0.0, R, Control.FORWARD, True), RawInput(2.0, R, Control.FORWARD, False)],
        3.0,
    )
    repeats = [e.t_s for e in events if e.kind is InputEventKind.REPEAT]
    assert len(repeats) == 6  # 0.53, 0.78, ... 1.78
    gaps = [b - a for a, b in itertools.pairwise(repeats)]
    assert min(gaps) >= 0.25 - 1e-9
    swing = InputConditioner()
    events = run(
        swing, [RawInput(0.0, R, Control.SWING, True), RawInput(2.0, R, Control.SWING, False)], 3.0
    )
    assert not [e for e in events if e.kind is InputEventKind.REPEAT], (
        "only forward/backward repeat"
    )


def test_late_ticks_do_not_burst_repeats() -> None:
    cond = InputConditioner(ConditionerSettings(repeat_delay_s=0.5, repeat_every_s=0.25))
    cond.feed(RawInput(0.0, R, Control.FORWARD, True))
    cond.tick(0.05)
    events = cond.tick(3.0)  # the loop stalled for ~3 s
    assert sum(e.kind is InputEventKind.REPEAT for e in events) == 1


def test_stuck_input_is_reported_once_then_ignored() -> None:
    cond = InputConditioner(ConditionerSettings(stuck_after_s=2.0))
    events = run(
        cond,
        [RawInput(0.0, L, Control.BACKWARD, True), RawInput(5.0, L, Control.BACKWARD, False)],
        6.0,
    )
    kinds = [e.kind for e in events]
    assert kinds.count(InputEventKind.STUCK) == 1 and kinds[-1] is InputEventKind.UNSTUCK
    stuck_at = next(e.t_s for e in events if e.kind is InputEventKind.STUCK)
    assert not [e for e in events if e.kind is InputEventKind.REPEAT and e.t_s > stuck_at]
    assert InputEventKind.RELEASE not in kinds


def test_link_and_keyboard_sources_reject_unknown_values() -> None:
    assert from_link(1, 5, True, 2_000_000) == RawInput(2.0, R, Control.SWING, True)
    assert from_link(2, 5, True, 0) is None
    assert from_link(0, 7, True, 0) is None
    assert from_key("w", True, 1.0) == RawInput(1.0, L, Control.FORWARD, True)
    assert from_key("z", True, 1.0) is None
    cond = InputConditioner()
    cond.feed(RawInput(0.0, L, Control.NONE, True))
    assert cond.rejected == 1


def test_scripted_source_from_yaml(tmp_path: Path) -> None:
    path = tmp_path / "walk.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "schema_version": 1,
                "kind": "walker_script",
                "name": "t",
                "events": [
                    {"t_s": 1.0, "handle": "right", "control": "run"},
                    {"t_s": 4.0, "handle": "left", "control": "swing", "hold_s": 0.2},
                ],
            }
        )
    )
    source = ScriptedSource.from_script(load_script(str(path)))
    assert [r.t_s for r in source.due(1.05)] == [1.0]
    assert [r.pressed for r in source.due(10.0)] == [False, True, False]
    assert source.finished


def test_bad_script_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "schema_version": 1,
                "kind": "walker_script",
                "name": "t",
                "events": [{"t_s": 1.0, "handle": "middle", "control": "run"}],
            }
        )
    )
    with pytest.raises(ConfigError, match=r"events\[0\].handle = 'middle'"):
        load_script(str(path))


# ------------------------------------------- input age (issue 29, item 2)
# The loop driven tick by tick (not its thread): each test decides when a
# tick sees what.
@pytest.fixture
def loop() -> Iterator[HostLoop]:
    yield from programmed_loop()


def _ticks_until(loop: HostLoop, state: WalkerState, timeout_s: float = 10.0) -> None:
    def reached() -> bool:
        loop.tick()
        return loop.state is state

    assert eventually(reached, timeout_s, 0.01), (loop.state, list(loop.events)[-5:])


def _swing_when_ready(loop: HostLoop, handle: Handle, swinging: WalkerState) -> None:
    """A swing press, pressed again (released first) while the walker refuses
    it, as a patient would: double stance and the last step's quadriceps
    coming back on last a programme's time on the loop's clock, which a
    fixed sleep missed on a loaded machine (the press refused, held, then
    "held too long", stop 36). Each refusal is the press acting."""
    for _ in range(50):
        seen = len(loop.events)

        def answered(seen: int = seen) -> bool:
            loop.tick()
            new = list(loop.events)[seen:]
            return loop.state is swinging or any(e["kind"] == "refused" for e in new)

        loop.press(RawInput(loop.now_s(), handle, Control.SWING, True))
        assert eventually(answered, 10.0, 0.01), (loop.state, list(loop.events)[-5:])
        if loop.state is swinging:
            return
        loop.press(RawInput(loop.now_s(), handle, Control.SWING, False))
        loop.tick()
        time.sleep(0.05)
    raise AssertionError(("never stepped", list(loop.events)[-5:]))


def _stand(loop: HostLoop) -> None:
    loop.press(RawInput(loop.now_s(), R, Control.RUN, True))
    _ticks_until(loop, WalkerState.STAND_UP)
    loop.press(RawInput(loop.now_s(), R, Control.RUN, False))
    _ticks_until(loop, WalkerState.STANCE)


def _details(loop: HostLoop) -> list[str]:
    return [e["detail"] for e in loop.events]


def test_a_press_older_than_the_stated_age_never_acts_and_is_counted(loop: HostLoop) -> None:
    """A run press made 2 s before the tick that first sees it (the host
    was stopped meanwhile): dropped, counted, logged; the patient stays
    seated. The same press, fresh, stands him up."""
    loop.press(RawInput(loop.now_s() - 2.0, R, Control.RUN, True))
    loop.tick()
    loop.tick()
    assert loop.state is WalkerState.STANDBY
    assert loop.inputs_dropped == 1
    (dropped,) = [d for d in _details(loop) if d.startswith("input dropped")]
    assert dropped.startswith("input dropped: right run press 2.0 s old"), dropped
    # Just inside the age, it acts.
    loop.press(RawInput(loop.now_s() - (MAX_INPUT_AGE_S - 0.1), R, Control.RUN, False))
    loop.press(RawInput(loop.now_s() - (MAX_INPUT_AGE_S - 0.1), R, Control.RUN, True))
    _ticks_until(loop, WalkerState.STAND_UP)
    assert loop.inputs_dropped == 1


def test_swing_presses_queued_during_a_stall_never_form_the_chord(loop: HostLoop) -> None:
    """The bench's stall (issue 29): a left swing pressed 1.5 s into a 3 s
    stall and a right swing pressed as the host resumes reach one tick. The
    old press is dropped; the two never make the two-button chord (which
    sat him down, or, before, stopped every output mid-fallback); the fresh
    one steps as usual."""
    _stand(loop)
    now = loop.now_s()
    loop.press(RawInput(now - 1.5, L, Control.SWING, True))
    loop.press(RawInput(now - 1.4, L, Control.SWING, False))
    loop.press(RawInput(now, R, Control.SWING, True))
    loop.tick()
    assert loop.state is WalkerState.SWING_RIGHT
    assert loop.inputs_dropped == 1
    assert not any("both swing buttons" in d for d in _details(loop))
    assert loop.supervisor.latched is None


def test_a_stale_release_still_says_the_control_is_up(loop: HostLoop) -> None:
    """A press taken before a stall and its release made during it: the
    release is not dropped (it starts nothing), so the control is up and
    its next press acts; had it been dropped, the control would stay held
    and that press would be lost."""
    _stand(loop)
    loop.press(RawInput(loop.now_s(), R, Control.SWING, True))
    _ticks_until(loop, WalkerState.SWING_RIGHT)
    loop.press(RawInput(loop.now_s() - 2.0, R, Control.SWING, False))
    loop.tick()
    assert loop.conditioner.held() == []
    assert loop.inputs_dropped == 0
    _ticks_until(loop, WalkerState.STANCE)
    _swing_when_ready(loop, R, WalkerState.SWING_RIGHT)


def test_a_link_report_made_during_a_stall_is_dated_by_the_devices_clock(
    loop: HostLoop,
) -> None:
    """A walker report from the device arrives when the host reads it; a
    host stopped whole reads its backlog at once, every report stamped
    fresh. Its age comes from the device's own stamp: 2 s before the device
    time its arrival says, it is 2 s old and dropped."""
    rx = time.monotonic_ns()
    device_us = 5_000_000
    fresh = SimpleNamespace(handle=1, control=int(Control.LATERAL), pressed=True,
                            device_time_us=device_us, host_rx_ns=rx)  # fmt: skip
    loop._on_link_walker(fresh)
    rx2 = time.monotonic_ns()
    made_us = device_us + (rx2 - rx) // 1000 - 2_000_000  # made 2 s before it arrived
    late = SimpleNamespace(handle=1, control=int(Control.RUN), pressed=True,
                           device_time_us=made_us, host_rx_ns=rx2)  # fmt: skip
    loop._on_link_walker(late)
    loop.tick()
    loop.tick()
    assert loop.inputs_dropped == 1, _details(loop)
    (dropped,) = [d for d in _details(loop) if d.startswith("input dropped")]
    assert dropped.startswith("input dropped: right run press 2.0 s old"), dropped
    assert "right lateral press" in _details(loop)
    assert loop.state is WalkerState.STANDBY


def test_presses_while_the_device_has_the_patient_are_refused(loop: HostLoop) -> None:
    """Until the take-over has resumed the device's phase, the state
    machine's state is not the patient's: a fresh press is refused with the
    reason (a swing from a stale STANCE while the device ramps him down)."""
    _stand(loop)
    stim = loop.stim
    lost = DeviceView(alive=False, state=DeviceState.ARMED, phase=Phase.STANCE)
    stim.device_view = lambda: lost  # type: ignore[method-assign]
    loop.press(RawInput(loop.now_s(), L, Control.SWING, True))
    loop.tick()
    assert loop.state is WalkerState.STANCE
    assert "left swing: the device is not answering" in _details(loop)
    loop.press(RawInput(loop.now_s(), L, Control.SWING, False))
    holding = DeviceView(alive=True, state=DeviceState.FALLBACK_HOLD, phase=Phase.STANCE,
                         session_open=False)  # fmt: skip
    stim.device_view = lambda: holding  # type: ignore[method-assign]
    loop.tick()
    loop.press(RawInput(loop.now_s(), L, Control.SWING, True))
    loop.tick()
    assert loop.state is WalkerState.STANCE
    refusals = [d for d in _details(loop) if d.startswith("left swing: ")]
    assert refusals[-1] in (
        "left swing: taking over from the device's fallback",
        "left swing: the device's fallback has the patient",
    ), refusals


def test_the_device_clock_floor() -> None:
    """Fresh reports are dated at their arrival; one delayed by a backlog
    by its delay; the clocks' drift is allowed for; a clock that jumps
    (a restart not seen) is re-learnt after a second of delayed reports."""
    floor = DeviceClockFloor()
    s, ms = 1_000_000_000, 1_000_000

    def near(got: int, want: int) -> bool:
        return abs(got - want) <= ms  # the floor rises 200 µs/s for the drift

    assert floor.happened_ns(1_000_000, 10 * s) == 10 * s  # offset 9 s
    assert near(floor.happened_ns(2_000_000, 11 * s + ms), 11 * s)  # 1 ms transit
    # A report made at device 3 s, read 2 s late: made at host 12 s.
    assert near(floor.happened_ns(3_000_000, 14 * s), 12 * s)
    # Drift: 10 minutes later the device's clock is 50 ppm behind (30 ms):
    # fresh, not 30 ms old.
    later_us = 2_000_000 + 600_000_000 - 30_000
    assert floor.happened_ns(later_us, 611 * s) == 611 * s
    # A jump: the device's clock is 60 s behind from now on. The first
    # second of reports looks delayed; then the floor follows.
    jumped = [floor.happened_ns((611 + k) * 1_000_000 - 60_000_000 - 30_000, (611 + k) * s)
              for k in (1, 2)]  # fmt: skip
    assert jumped[0] < 562 * s  # dated 51 s before it arrived
    assert REANCHOR_S <= 1.0 and near(jumped[1], 613 * s)
    floor.reset()
    assert floor.happened_ns(0, 700 * s) == 700 * s
