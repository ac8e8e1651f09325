"""Issue 25, item 8: time cannot make a step. A clock that jumps (either way)
or a stalled device loop moves no output by more than its stored rate times
the kernel's bounded step between two ticks, cuts no fallback hold short,
starves no pulse train and hides no link loss; the fault is counted and
reported (DeviceStatus bit CLOCK_FAULT)."""

from __future__ import annotations

import itertools

import hypothesis
from hypothesis import strategies as st

from hal.protocol import DeviceState, ErrorFlag, NackCode, Phase
from sim import kernel
from tests.firmware_driver import Driver

STEP_S = kernel.MAX_STEP_US / 1e6


def _standing() -> Driver:
    d = Driver()
    d.now_us = 30_000_000  # room for the clock to go back
    d.connect_and_arm()
    d.stand(quads_ma=66.0)
    return d


def _tick(d: Driver, interval_us: int) -> None:
    d.now_us += interval_us
    d.heartbeat()
    d.sent.extend(d.fw.tick(d.now_us))


def _bounds(d: Driver) -> dict[int, tuple[float, float]]:
    out = {}
    for c, ch in d.fw.channels.items():
        cfg = ch.safety
        if cfg is None:
            continue
        fall = max(
            kernel.fall_rate_ma_per_s(cfg, p, d.fw.config.min_sit_down_ms)  # type: ignore[union-attr]
            for p in Phase
        )
        out[c] = (cfg.max_rise_ma_per_s * STEP_S, fall * STEP_S)
    return out


def test_a_200_ms_jump_moves_the_output_one_bounded_step() -> None:
    d = _standing()
    assert d.set(1, 220) is NackCode.ACK
    before = d.fw.channels[1].output_ma
    _tick(d, 200_000)
    after = d.fw.channels[1].output_ma
    cfg = d.fw.channels[1].safety
    assert cfg is not None
    assert after - before <= cfg.max_rise_ma_per_s * STEP_S + 1e-6, (before, after)
    assert d.fw.counts.get("clock_faults") == 1
    assert d.fw.error_flags() & ErrorFlag.CLOCK_FAULT


def test_a_jump_during_the_fallback_hold_does_not_end_it() -> None:
    d = _standing()
    d.advance(400_000, heartbeat_every_us=None)
    assert d.fw.state is DeviceState.FALLBACK_HOLD
    held = d.fw.channels[1].output_ma
    d.now_us += 4_500_000
    d.fw.tick(d.now_us)
    assert d.fw.state is DeviceState.FALLBACK_HOLD, "4.5 s of clock is one bounded step"
    assert d.fw.channels[1].output_ma == held
    # The hold and the ramp still take their stored times, tick by tick.
    config = d.fw.config
    assert config is not None
    ticks = 0
    while d.fw.state.in_fallback and ticks < 20_000:
        d.advance(1000, heartbeat_every_us=None)
        ticks += 1
    assert ticks >= config.grace_ms + config.min_sit_down_ms - 400 - kernel.MAX_STEP_US // 1000


def test_a_clock_that_goes_back_starves_no_pulse_and_hides_no_link_loss() -> None:
    d = _standing()
    d.advance(100_000)
    d.now_us -= 3_000_000
    d.fw.tick(d.now_us)
    assert d.fw.counts.get("clock_faults") == 1
    d.sent.clear()
    d.advance(100_000)
    pulses = [tx for tx in d.sent if tx.name == "PulseSync" and tx.signals["channel"] == 1]
    assert len(pulses) >= 1, "a 20 Hz train keeps pulsing after the clock went back"
    assert any(tx.name == "DeviceStatus" for tx in d.sent), "and the status keeps coming"
    d.advance(400_000, heartbeat_every_us=None)
    assert d.fw.state.in_fallback, "the heartbeat timeout still runs"


intervals = st.one_of(
    st.integers(-10_000_000, 10_000_000),
    st.sampled_from([0, -1, 1, 999, 1000, 1001, 5000, 5001, 200_000, 4_500_000, -200_000]),
)


@hypothesis.settings(max_examples=80, deadline=None, derandomize=True)
@hypothesis.given(
    gaps=st.lists(intervals, min_size=1, max_size=60),
    level=st.sampled_from([0, 60, 160, 220]),
    quiet=st.booleans(),
)
def test_no_tick_interval_moves_an_output_more_than_its_rate_times_the_bounded_step(
    gaps: list[int], level: int, quiet: bool
) -> None:
    """Any sequence of tick intervals (0, negative, huge), standing with a
    change pending or in the fallback: every output moves at most its rate
    times the bounded step between two ticks."""
    d = _standing()
    d.set(1, level)
    d.set(2, 220)
    bounds = _bounds(d)
    for raw_gap in gaps:
        gap = max(raw_gap, 1_000 - d.now_us)  # host times stay positive
        before = {c: ch.output_ma for c, ch in d.fw.channels.items()}
        if quiet:
            d.now_us += gap
            d.fw.tick(d.now_us)
        else:
            _tick(d, gap)
        for c, (up, down) in bounds.items():
            after = d.fw.channels[c].output_ma
            if d.fw.state in (DeviceState.ESTOP, DeviceState.DISARMED):
                continue  # a stop is at once by design (category 0)
            ch = d.fw.channels[c]
            if ch.stood and ch.safety is not None and ch.safety.role.is_quadriceps:
                up = max(up, ch.safety.stance_min_ma)  # the landing leg's floor
            assert after - before[c] <= up + 1e-6, (c, gap, before[c], after)
            assert before[c] - after <= down + 1e-6, (c, gap, before[c], after)


def test_the_swing_ends_on_its_time_after_the_clock_goes_back() -> None:
    d = _standing()
    assert d.phase(Phase.SWING_LEFT) is NackCode.ACK
    d.advance(500_000)
    d.now_us -= 5_000_000
    d.fw.tick(d.now_us)
    config = d.fw.config
    assert config is not None
    d.advance(config.max_swing_ms * 1000)
    assert d.fw.phase is Phase.STANCE, "the device still ends the swing at its maximum"


def test_a_stalled_loop_leaves_no_gap_in_the_pulses_the_muscle_gets() -> None:
    """A virtual device starved for longer than its catch-up window: the
    output stage's timer kept pulsing (as a real one does), so the muscle
    gets every pulse; the host is told of the last CATCH_UP_LIMIT_US only."""
    from sim.firmware import CATCH_UP_LIMIT_US

    d = _standing()
    for _ in range(20):
        _tick(d, 1_000)
    d.sent.clear()
    d.fw.unreported_pulses.clear()
    period = d.fw.channels[1].period_us
    before = d.fw.channels[1].next_pulse_us
    assert before is not None
    _tick(d, 2_000_000)
    silent = [t for ch, t, _ma in d.fw.unreported_pulses if ch == 1]
    reported = [
        int(tx.signals["device_time_us"])
        for tx in d.sent
        if tx.name == "PulseSync" and tx.signals["channel"] == 1
    ]
    times = silent + reported
    assert silent and reported
    assert all(b - a == period for a, b in itertools.pairwise(times)), "a gap"
    assert times[0] == before
    assert d.now_us - reported[0] <= CATCH_UP_LIMIT_US
    assert d.fw.counts.get("pulse_overruns", 0) >= 1
