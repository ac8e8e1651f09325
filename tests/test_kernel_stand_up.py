"""Issue 25, item 1: a seated patient's quadriceps rise at no more than the
stored rise rate from their seated value to the stance floor, whatever the
host sends and however quickly its programme goes to STANCE. The floor
exemption (back to the floor at once) is only for a quadriceps that has
already stood: the landing leg after its swing."""

from __future__ import annotations

import itertools

import hypothesis
from hypothesis import strategies as st

from hal.protocol import NackCode, Phase
from sim import kernel
from tests.firmware_driver import Driver
from tests.safety_configs import standard_config
from tests.walker_fixtures import make_supervisor

TICK_S = 0.001


def _armed() -> Driver:
    d = Driver()
    d.connect_and_arm()
    return d


def _rise_per_tick(d: Driver, channel: int) -> float:
    cfg = d.fw.channels[channel].safety
    assert cfg is not None
    return cfg.max_rise_ma_per_s * TICK_S


def test_stand_up_then_stance_at_once_rises_at_the_stored_rate() -> None:
    d = _armed()
    assert d.phase(Phase.STAND_UP) is NackCode.ACK
    assert d.phase(Phase.STANCE) is NackCode.ACK, d.last_field
    step = _rise_per_tick(d, 1)
    prev = 0.0
    for _ in range(100):
        d.advance(1000)
        out = d.fw.channels[1].output_ma
        assert out - prev <= step + 1e-6, (prev, out)
        prev = out
    cfg = d.fw.channels[1].safety
    assert cfg is not None
    assert prev >= cfg.stance_min_ma, "it still reaches the floor"


def test_the_landing_leg_returns_to_its_floor_at_once() -> None:
    d = _armed()
    d.stand()
    assert d.phase(Phase.SWING_LEFT) is NackCode.ACK
    assert d.set(1, 0) is NackCode.ACK
    assert d.set(3, 90, pw=200) is NackCode.ACK
    d.advance(300_000)
    assert d.output(1) == 0
    assert d.set(3, 0, pw=200) is NackCode.ACK
    d.advance(50_000)
    assert d.phase(Phase.STANCE) is NackCode.ACK
    d.advance(1000)
    cfg = d.fw.channels[1].safety
    assert cfg is not None
    assert d.output(1) >= cfg.stance_min_ma, "stood before: the floor at once"


def test_a_fallback_mid_stand_up_rises_at_the_rate_not_to_the_floor_at_once() -> None:
    d = _armed()
    assert d.phase(Phase.STAND_UP) is NackCode.ACK
    assert d.set(1, 30) is NackCode.ACK  # on the way up, below the floor
    d.advance(100_000)
    assert d.output(1) == 30
    outs = [d.fw.channels[1].output_ma]
    entered = False
    for _ in range(400):  # the host goes quiet: the fallback holds STANCE
        d.advance(1000, heartbeat_every_us=None)
        outs.append(d.fw.channels[1].output_ma)
        entered = entered or d.fw.state.in_fallback
    assert entered and outs[-1] > 60
    step = _rise_per_tick(d, 1)
    assert all(b - a <= step + 1e-6 for a, b in itertools.pairwise(outs)), outs


@hypothesis.settings(max_examples=60, deadline=None, derandomize=True)
@hypothesis.given(
    script=st.lists(
        st.tuples(
            st.sampled_from(list(Phase)),
            st.sampled_from([0, 30, 60, 100, 160, 220]),
            st.integers(0, 40),
        ),
        min_size=1,
        max_size=12,
    )
)
def test_no_command_sequence_raises_an_unstood_quadriceps_faster_than_its_rate(
    script: list[tuple[Phase, int, int]],
) -> None:
    """Any phases and levels, any pauses: a quadriceps below the stance
    minimum that has not stood since it last sat never rises faster than its
    stored rate (the seated patient's stand-up is never skipped)."""
    d = _armed()
    stood = {1: False, 2: False}
    prev = {1: 0.0, 2: 0.0}
    for phase, level, ticks in script:
        d.phase(phase)
        d.set(1, level)
        d.set(2, level)
        for _ in range(ticks + 1):
            d.advance(1000)
            for c in (1, 2):
                ch = d.fw.channels[c]
                cfg = ch.safety
                assert cfg is not None
                out = ch.output_ma
                if not stood[c]:
                    assert out - prev[c] <= cfg.max_rise_ma_per_s * TICK_S + 1e-6, (
                        c,
                        prev[c],
                        out,
                        d.fw.phase,
                    )
                own_swing = kernel.exempt_swing_quad(cfg.role, d.fw.phase)
                if not d.fw.phase.is_standing:
                    stood[c] = False
                elif out >= cfg.stance_min_ma - kernel.TOLERANCE_MA:
                    stood[c] = True
                elif not own_swing:
                    stood[c] = False
                prev[c] = out


def test_the_host_supervisor_does_not_skip_the_stand_up_either() -> None:
    sup = make_supervisor()
    rate = sup.limits.max_rise_ma_per_s
    sup.check(0.0, Phase.STANDBY, {})
    sup.check(0.01, Phase.STAND_UP, {1: 0, 2: 0})
    got = sup.check(0.02, Phase.STANCE, {1: 160, 2: 160})
    assert got.currents_ma[1] <= rate * 0.01 + 0.1 + 1e-9, got
    assert any("limited" in v for v in got.violations)
    low = sup.check(0.03, Phase.STANCE, {1: 0, 2: 0})
    assert low.currents_ma[1] <= got.currents_ma[1] + rate * 0.01 + 0.1 + 1e-9
    assert any("not stood up yet" in v for v in low.violations), low.violations
    got = low
    t = 0.03
    while got.currents_ma[1] < sup.limits.min_stance_ma:
        t += 0.01
        got = sup.check(t, Phase.STANCE, {1: 160, 2: 160})
    # Once stood, the landing leg's return to the floor is at once again.
    got = sup.check(t + 0.01, Phase.SWING_LEFT, {1: 0, 2: 160})
    assert got.currents_ma[1] == 0
    got = sup.check(t + 0.02, Phase.STANCE, {1: 0, 2: 160})
    assert got.currents_ma[1] == sup.limits.min_stance_ma


def test_the_standard_config_rise_rate_is_what_these_tests_assume() -> None:
    cfg = standard_config().channel(1)
    assert cfg is not None and cfg.max_rise_ma_per_s * 0.05 >= cfg.stance_min_ma
