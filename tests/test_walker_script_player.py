"""The walker's handle units playing a script (``sim.walker_units.ScriptPlayer``,
which the device runner asks each tick): every press and release at its
time, in the script's order within a tick, whatever the script's order,
overlaps and hold times. Checked against the plain reading of the script
(each tick: every event whose time has come, its press, then its release
once held), which the player replaced with a cursor over time-ordered edges
because scanning a 400-press script every 1 ms tick cost the device 32 us a
tick."""

from __future__ import annotations

from dataclasses import dataclass

from hypothesis import given, settings
from hypothesis import strategies as st

from hal.walker import WalkerScript
from sim.walker_units import ScriptPlayer

Edge = tuple[int, str, str, bool]  # (the tick's time from the start, handle, control, pressed)


@dataclass
class Pending:
    start_us: int | None  # None once pressed
    stop_us: int
    handle: str
    control: str


def reference(script: WalkerScript, ticks_us: list[int]) -> list[Edge]:
    """The script read plainly, tick by tick."""
    pending = [
        Pending(int(e.t_s * 1e6), int((e.t_s + e.hold_s) * 1e6), e.handle, e.control)
        for e in script.events
    ]
    out: list[Edge] = []
    for rel in ticks_us:
        left = []
        for ev in pending:
            if ev.start_us is not None and rel >= ev.start_us:
                out.append((rel, ev.handle, ev.control, True))
                ev.start_us = None
            if ev.start_us is None and rel >= ev.stop_us:
                out.append((rel, ev.handle, ev.control, False))
                continue
            left.append(ev)
        pending = left
    return out


def played(player: ScriptPlayer, t0_us: int, ticks_us: list[int]) -> list[Edge]:
    return [
        (rel, e.handle.name.lower(), e.control.name.lower(), e.pressed)
        for rel in ticks_us
        for e in player.due(t0_us + rel, armed=True)
    ]


def script_of(events: list[dict[str, object]]) -> WalkerScript:
    return WalkerScript.model_validate(
        {"schema_version": 1, "kind": "walker_script", "name": "p", "events": events}
    )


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
def test_the_handle_units_press_as_the_script_reads(
    events: list[dict[str, object]], tick_us: int
) -> None:
    script = script_of(events)
    player = ScriptPlayer(script)
    t0 = 7_000_000
    assert player.due(t0, armed=True) == [], "the first armed tick starts the clock"
    ticks = list(range(0, 500_000, tick_us))
    assert played(player, t0, ticks) == reference(script, ticks)
    assert player.finished


def test_nothing_is_pressed_before_the_first_arm() -> None:
    player = ScriptPlayer(script_of([{"t_s": 0.0, "handle": "left", "control": "run"}]))
    for t in range(0, 50_000, 1000):
        assert player.due(t, armed=False) == []
    assert player.due(60_000, armed=True) == []
    assert played(player, 60_000, [140_000]) == [
        (140_000, "left", "run", True),
        (140_000, "left", "run", False),
    ]
