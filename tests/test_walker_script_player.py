"""The device's handle units playing a walker script (``DeviceRunner.play_walker_script``):
every press and release at its time, in the script's order within a tick,
whatever the script's order, overlaps and hold times. Checked against the
plain reading of the script (each tick: every event whose time has come,
its press, then its release once held), which the runner replaced with a
cursor over time-ordered edges because scanning a 400-press script every
1 ms tick cost the device ~0.1 ms a tick."""

from __future__ import annotations

from dataclasses import dataclass

from hypothesis import given, settings
from hypothesis import strategies as st

from hal.protocol import Control, DeviceState, Handle
from hal.walker import WalkerScript
from tests.sim_world import SimWorld

Edge = tuple[int, str, str, bool]  # (tick's rel us, handle, control, pressed)


def reference(script: WalkerScript, ticks_us: list[int]) -> list[Edge]:
    """The script read plainly, tick by tick."""
    pending = [
        [int(e.t_s * 1e6), int((e.t_s + e.hold_s) * 1e6), e.handle, e.control]
        for e in script.events
    ]
    out: list[Edge] = []
    for rel in ticks_us:
        left = []
        for ev in pending:
            start, stop, handle, control = ev
            if start is not None and rel >= start:
                out.append((rel, handle, control, True))
                ev[0] = start = None
            if start is None and rel >= stop:
                out.append((rel, handle, control, False))
                continue
            left.append(ev)
        pending = left
    return out


@dataclass
class Recorder:
    """Stands in for the firmware's walker units: the runner's calls, in order."""

    state: DeviceState = DeviceState.ARMED
    t0_us: int = 0

    def __post_init__(self) -> None:
        self.calls: list[Edge] = []

    def walker_event(self, handle: Handle, control: Control, pressed: bool, now_us: int) -> list[object]:
        self.calls.append((now_us - self.t0_us, handle.name.lower(), control.name.lower(), pressed))
        return []


events = st.lists(
    st.fixed_dictionaries(
        {
            "t_s": st.integers(0, 400).map(lambda ms: ms / 1000),
            "handle": st.sampled_from(["left", "right"]),
            "control": st.sampled_from(["forward", "backward", "swing", "run"]),
            "hold_s": st.integers(1, 60).map(lambda ms: ms / 1000),
        }
    ),
    min_size=1,
    max_size=12,
)


@settings(max_examples=60, deadline=None)
@given(events=events, tick_us=st.sampled_from([250, 1000, 5000]))
def test_the_handle_units_press_as_the_script_reads(events: list[dict[str, object]], tick_us: int) -> None:
    script = WalkerScript.model_validate(
        {"schema_version": 1, "kind": "walker_script", "name": "p", "events": events}
    )
    runner = SimWorld().device
    runner.play_walker_script(script)
    recorder = Recorder()
    runner.firmware = recorder  # type: ignore[assignment]
    t0 = 7_000_000
    recorder.t0_us = t0
    runner._script_due(t0)  # noqa: SLF001 - the first armed tick starts the script
    ticks = list(range(0, 500_000, tick_us))
    for rel in ticks:
        runner._script_due(t0 + rel)  # noqa: SLF001
    assert recorder.calls == reference(script, ticks)


def test_nothing_is_pressed_before_the_first_arm() -> None:
    script = WalkerScript.model_validate(
        {
            "schema_version": 1,
            "kind": "walker_script",
            "name": "p",
            "events": [{"t_s": 0.0, "handle": "left", "control": "run"}],
        }
    )
    runner = SimWorld().device
    runner.play_walker_script(script)
    recorder = Recorder(state=DeviceState.DISARMED)
    runner.firmware = recorder  # type: ignore[assignment]
    for t in range(0, 50_000, 1000):
        assert runner._script_due(t) == []  # noqa: SLF001
    recorder.state = DeviceState.ARMED
    recorder.t0_us = 60_000
    runner._script_due(60_000)  # noqa: SLF001
    runner._script_due(200_000)  # noqa: SLF001
    assert recorder.calls == [(140_000, "left", "run", True), (140_000, "left", "run", False)]
