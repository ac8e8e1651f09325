"""Issue 25, item 2: swings are bounded over time, not one at a time. A
stored minimum double stance between two swings and a stored share of a
window a leg may spend in swing; the device refuses a swing that breaks
either and ends one that reaches the share, whatever the host sends. The
host's walker core applies the same numbers (hal.swing_ledger)."""

from __future__ import annotations

from dataclasses import replace

import hypothesis
from hypothesis import strategies as st

from hal.protocol import Control, Handle, NackCode, NackField, Phase
from hal.safety_config import problems
from hal.swing_ledger import SwingBounds, SwingLedger
from hal.walker import InputEvent, InputEventKind
from hal.walker_core import WalkerState
from tests.firmware_driver import Driver
from tests.safety_configs import standard_config
from tests.search_depth import scaled
from tests.walker_fixtures import make_fsm

TICK_US = 1000


def _standing() -> Driver:
    d = Driver()
    d.connect_and_arm()
    d.stand()
    return d


def _swing(d: Driver, phase: Phase, swing_us: int, stance_us: int) -> NackCode | None:
    code = d.phase(phase)
    if code is NackCode.ACK:
        d.advance(swing_us)
        d.phase(Phase.STANCE)
    d.advance(stance_us)
    return code


def test_a_swing_right_after_the_last_one_is_refused() -> None:
    d = _standing()
    assert _swing(d, Phase.SWING_LEFT, 500_000, 25_000) is NackCode.ACK
    assert d.phase(Phase.SWING_LEFT) is NackCode.PHASE_RULE
    assert d.last_field is NackField.DOUBLE_STANCE
    assert d.phase(Phase.SWING_RIGHT) is NackCode.PHASE_RULE, "either leg: double stance first"
    d.advance(200_000)
    assert d.phase(Phase.SWING_RIGHT) is NackCode.ACK


def test_one_leg_cannot_chain_long_swings() -> None:
    """The review's chain: 1.5 s swings of one leg with short double stance."""
    d = _standing()
    config = d.fw.config
    assert config is not None
    codes = [_swing(d, Phase.SWING_LEFT, 1_500_000, 210_000) for _ in range(6)]
    assert NackCode.PHASE_RULE in codes
    assert d.last_field is NackField.SWING_SHARE
    # the other leg is not held back by it
    assert d.phase(Phase.SWING_RIGHT) is NackCode.ACK


def test_the_device_ends_a_swing_that_reaches_the_share() -> None:
    config = standard_config(max_swing_ms=1500)
    d = Driver()
    d.connect_and_arm(config)
    d.stand()
    # 5.2 s of left swing within 6.2 s leaves 0.8 s of a 60 % share of 10 s.
    for _ in range(4):
        assert _swing(d, Phase.SWING_LEFT, 1_300_000, 250_000) is NackCode.ACK
    assert d.phase(Phase.SWING_LEFT) is NackCode.ACK
    d.advance(1_000_000)
    assert d.fw.phase is Phase.STANCE, "ended at the share, before its own 1.5 s"
    assert d.fw.swing_ended_by_device
    assert "swing_share" in [str(e.detail.get("why")) for e in d.fw.log]


def _swing_spans(phases: list[tuple[int, Phase]]) -> dict[str, list[tuple[int, int]]]:
    spans: dict[str, list[tuple[int, int]]] = {"l": [], "r": []}
    since: tuple[str, int] | None = None
    for t, phase in phases:
        side = phase.swing_side
        if since is not None and side != since[0]:
            spans[since[0]].append((since[1], t))
            since = None
        if side and since is None:
            since = (side, t)
    if since is not None:
        spans[since[0]].append((since[1], phases[-1][0]))
    return spans


# 40 in CI is the least that finds the device without its double-stance rule
# (20 did not; issue 27's check); FES_DEEP=1 tries 400 (tests/search_depth.py).
@hypothesis.settings(max_examples=scaled(ci=40, deep=400), deadline=None, derandomize=True)
@hypothesis.given(
    script=st.lists(
        st.tuples(
            st.sampled_from([Phase.SWING_LEFT, Phase.SWING_RIGHT, Phase.STANCE]),
            st.integers(0, 1600),
        ),
        min_size=1,
        max_size=30,
    )
)
def test_no_command_sequence_breaks_double_stance_or_the_swing_share(
    script: list[tuple[Phase, int]],
) -> None:
    d = _standing()
    config = d.fw.config
    assert config is not None
    window_us, budget_us = config.swing_window_ms * 1000, config.swing_bounds.budget_us
    seen: list[tuple[int, Phase]] = [(d.now_us, d.fw.phase)]
    # The phase is read every tick; the host beats at its own 50 ms (Driver.tick).
    for phase, wait_ms in script:
        d.phase(phase)
        for _ in range(wait_ms):
            d.tick()
            seen.append((d.now_us, d.fw.phase))
    spans = _swing_spans(seen)
    ends = sorted((b, a) for side in spans.values() for a, b in side)
    starts = sorted(a for side in spans.values() for a, _ in side)
    for start in starts:
        earlier = [end for end, s in ends if end <= start and s < start]
        if earlier:
            assert start - max(earlier) >= config.min_double_stance_ms * 1000 - TICK_US
    for side, side_spans in spans.items():
        for _, b in side_spans:  # the window ending as each swing ends
            lo = b - window_us
            used = sum(max(0, min(y, b) - max(x, lo)) for x, y in side_spans)
            assert used <= budget_us + 2 * TICK_US, (side, used, budget_us)


def test_the_bounds_are_checked_when_stored() -> None:
    base = standard_config()
    assert not problems(base, 6, 400)
    fields = {p.field for p in problems(replace(base, min_double_stance_ms=20), 6, 400)}
    assert fields == {NackField.DOUBLE_STANCE}
    fields = {
        p.field
        for p in problems(replace(base, swing_window_ms=2000, max_swing_share_pct=10), 6, 400)
    }
    assert fields == {NackField.SWING_SHARE}
    fields = {p.field for p in problems(replace(base, max_swing_share_pct=95), 6, 400)}
    assert NackField.SWING_SHARE in fields


def test_the_ledger_counts_only_what_the_window_sees() -> None:
    ledger = SwingLedger()
    bounds = SwingBounds(200_000, 10_000_000, 60)
    ledger.start("l", 0)
    ledger.end(1_500_000)
    assert ledger.swing_us("l", 1_600_000, bounds.window_us) == 1_500_000
    assert ledger.swing_us("l", 11_000_000, bounds.window_us) == 500_000
    assert ledger.swing_us("l", 12_000_000, bounds.window_us) == 0
    refused = ledger.refusal("r", 1_600_000, bounds)
    assert refused is not None and refused[0] == "double_stance"
    assert ledger.refusal("r", 1_700_000, bounds) is None


def test_the_host_walker_core_refuses_the_same_swings() -> None:
    fsm = make_fsm()
    fsm.on_event(InputEvent(0.0, Handle.RIGHT, Control.RUN, InputEventKind.PRESS))
    assert fsm.tick(2.0).state is WalkerState.STANCE
    fsm.on_event(InputEvent(2.1, Handle.LEFT, Control.SWING, InputEventKind.PRESS))
    t = 2.1
    assert fsm.tick(t).state is WalkerState.SWING_LEFT
    while fsm.state is not WalkerState.STANCE:
        t = round(t + 0.01, 3)
        fsm.tick(t)
    landed = t
    t = round(landed + 0.17, 3)  # the quadriceps is back on, the double stance too short
    fsm.tick(t)
    fsm.on_event(InputEvent(t, Handle.RIGHT, Control.SWING, InputEventKind.PRESS))
    demand = fsm.tick(t)
    assert demand.state is WalkerState.STANCE
    assert any("double stance" in e.detail for e in demand.events), demand.events
    t = round(landed + 0.25, 3)
    fsm.on_event(InputEvent(t, Handle.RIGHT, Control.SWING, InputEventKind.PRESS))
    assert fsm.tick(t).state is WalkerState.SWING_RIGHT
