"""The standing patient's behaviour on the rig (issue 26, item 4;
sim/standing_physiology.py, docs/plant.md "Standing physiology"): posture
switching with a passive knee lock, arms that react when a knee gives, load
changes as ramps, one-leg spasms. In simulated time: the rig advances one
pulse period per call."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sim.bench_muscle import GiatStandingBench, StandingRig
from sim.plant.knee import holding_force_n
from sim.plant.leg import LegParams, load_leg
from sim.population import population
from sim.standing_physiology import Posture, Spasms, StandingTraits

PERIOD_S = 0.05  # 20 Hz
STILL = {
    "c_posture_per_min": 0.0,
    "spasms_per_min": 0.0,
    "load_ramp_min_s": 0.0,
    "load_ramp_max_s": 0.0,
}
BENCH = GiatStandingBench(1000, 0.0)


def rig_of(**leg: float) -> StandingRig:
    return BENCH.rig(0, {**STILL, **leg}, [], 200.0, 20.0, 300.0, 0)


def run(rig: StandingRig, k0: int, k1: int, current_ma: float) -> list[tuple[float, float]]:
    """Periods k0..k1-1 at one current on both legs: (left knee deg, left holding N)."""
    out = []
    for k in range(k0, k1):
        truth = rig.pulse(k * PERIOD_S, (current_ma, current_ma)).truth
        out.append((truth[0].knee_deg, truth[0].holding_n))
    return out


def test_the_leg_file_of_schema_1_still_loads_with_the_behaviour_at_its_defaults() -> None:
    data = load_leg().model_dump()
    old = {
        k: v for k, v in data.items() if k in LegParams.model_fields and k[:2] not in ("c_", "ar")
    }
    old = {k: v for k, v in old.items() if not k.startswith(("spasm", "load_ramp", "posture_sw"))}
    old["schema_version"] = 1
    leg = LegParams.model_validate(old)
    assert leg.c_posture_per_min == 0.5 and leg.arm_delay_ms == 200.0
    with pytest.raises(ValueError, match="load_ramp_max_s"):
        LegParams.model_validate({**data, "load_ramp_min_s": 1.0, "load_ramp_max_s": 0.5})


# ------------------------------------------------------------------ posture
def test_in_the_c_posture_the_knee_locks_without_the_quadriceps() -> None:
    """Centre of mass in front of the knee, knee on its stop: no quadriceps
    force needed (Kralj et al. 1986). Leaning back puts the load on the
    quadriceps again, and without them the knee gives."""
    rig = rig_of(c_posture_per_min=6.0, c_posture_hold_s=60.0)
    run(rig, 0, 40, 160.0)
    rig.standing = True
    k = 40
    while not (rig.behaviour.posture.hanging and rig.behaviour.posture.blend == 1.0):
        run(rig, k, k + 1, 160.0)
        k += 1
        assert k < 40 + 20 * 120, "never went into the C-posture"
    hang = run(rig, k, k + 100, 0.0)  # 5 s with the quadriceps off
    k += 100
    assert all(deg <= 0.05 for deg, _ in hang)  # locked on the stop
    assert all(held == 0.0 for _, held in hang)  # it needs no force
    while rig.behaviour.posture.hanging:
        run(rig, k, k + 1, 160.0)
        k += 1
    while rig.behaviour.posture.blend > 0.0:
        run(rig, k, k + 1, 160.0)
        k += 1
    upright = run(rig, k, k + 40, 0.0)
    assert upright[-1][0] > 30.0  # leaning back: the same knee gives unstimulated
    assert upright[0][1] == pytest.approx(holding_force_n(rig.leg, 0.3, 0.5, 5.0))


def test_without_the_c_posture_the_same_knee_gives_at_0_ma() -> None:
    rig = rig_of()
    run(rig, 0, 40, 160.0)
    rig.standing = True
    out = run(rig, 40, 80, 0.0)
    assert rig.knees[0].buckled and out[-1][0] > 30.0


def test_posture_switching_comes_at_the_patients_rate_and_share_of_time() -> None:
    traits = StandingTraits.of(load_leg(), {"c_posture_rate": 2.0, "c_posture_hold": 1.5})
    posture = Posture(traits, np.random.default_rng(3))
    dt, hung, entries, was = 0.05, 0, 0, False
    n = int(4 * 3600 / dt)
    for k in range(n):
        posture.step(k * dt, dt, knees_locked=True)
        hung += posture.hanging
        entries += posture.hanging and not was
        was = posture.hanging
    hold_s, every_s = 1.5 * 20.0, 60.0 / (2.0 * 0.5)
    assert hung / n == pytest.approx(hold_s / (hold_s + every_s), rel=0.15)
    assert entries / 4 == pytest.approx(3600 / (hold_s + every_s), rel=0.15)  # per hour


def test_he_does_not_hang_on_a_knee_that_is_not_straight() -> None:
    traits = StandingTraits.of(load_leg(), {"c_posture_rate": 10.0})
    posture = Posture(traits, np.random.default_rng(0))
    for k in range(20 * 600):
        posture.step(k * 0.05, 0.05, knees_locked=False)
    assert not posture.hanging and posture.blend == 0.0


# ------------------------------------------------------------------ arms
def force_at(current_ma: float) -> float:
    rig = rig_of(walker_share=0.4)
    out = [rig.pulse(k * PERIOD_S, (current_ma, current_ma)).truth[0].force_n for k in range(60)]
    return float(np.mean(out[40:]))


def current_for(force_n: float) -> float:
    lo, hi = 40.0, 220.0
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if force_at(mid) < force_n else (lo, mid)
    return hi


def given_knee(start_deg: float, current_ma: float, **leg: float) -> tuple[float, bool, float]:
    """Stand on ``current_ma``, then the knees give to ``start_deg``: the
    knee 5 s later, whether it buckled, the most the arms took."""
    rig = rig_of(walker_share=0.4, **leg)
    run(rig, 0, 40, current_ma)
    rig.standing = True
    run(rig, 40, 60, current_ma)
    for knee in rig.knees:
        knee.state[0], knee.state[1] = math.radians(start_deg), 0.0
    most = 0.0
    for k in range(60, 160):
        run(rig, k, k + 1, current_ma)
        most = max(most, rig.behaviour.arms.extra_share)
    return rig.knees[0].flexion_deg, rig.knees[0].buckled, most


def test_arms_and_quadriceps_recover_a_knee_at_3_to_4_degrees_but_not_past_5() -> None:
    """The quadriceps at 1.3 x the holding force (the evaluation's margin):
    alone they cannot bring back a knee flexed 2 deg (the load torque grows
    faster than the force); with the arms pushing on the walker after their
    reaction delay, 3 and 4 deg come back to the stop; from 5 deg on, not."""
    current = current_for(1.3 * holding_force_n(load_leg(), 0.4, 0.5, 5.0))
    for start in (3.0, 4.0):
        end, buckled, most = given_knee(start, current)
        assert not buckled and end <= 0.5 and most > 0.1
    assert given_knee(5.0, current)[1]
    assert given_knee(8.0, current)[1]
    assert given_knee(2.0, current, arm_max_share=0.0)[1]


def test_the_arms_react_after_their_delay_and_stop_at_their_strength() -> None:
    traits = StandingTraits.of(load_leg(), {"arm_strength": 0.75, "arm_delay": 1.0})
    from sim.standing_physiology import Arms

    arms = Arms(traits, PERIOD_S)
    shares = [arms.step(10.0, 0.0, 0.4) for _ in range(40)]
    delay_periods = round(0.2 / PERIOD_S)
    assert all(s == 0.0 for s in shares[:delay_periods])
    assert shares[delay_periods] > 0.0
    assert max(shares) <= 0.8 * 0.75 - 0.4 + 1e-12
    assert max(shares) == pytest.approx(0.8 * 0.75 - 0.4, rel=0.1)
    # and they tire: a minute of full push leaves much less
    for _ in range(int(60 / PERIOD_S)):
        tired = arms.step(10.0, 0.0, 0.4)
    assert tired < 0.5 * max(shares)


# ------------------------------------------------------------------ ramps
def test_a_weight_shift_reaches_the_legs_as_a_ramp_of_0_3_to_1_s() -> None:
    rig = rig_of(load_ramp_min_s=0.3, load_ramp_max_s=1.0, arm_max_share=0.0)
    run(rig, 0, 40, 160.0)
    rig.standing = True
    before = run(rig, 40, 60, 160.0)[-1][1]
    rig.set_load(0.3, 1.0, 5.0)  # everything onto the left leg
    held = [h for _, h in run(rig, 60, 100, 160.0)]
    assert held[-1] == pytest.approx(2 * before)
    arrived = next(i for i, h in enumerate(held) if h == pytest.approx(2 * before))
    assert 0.3 <= arrived * PERIOD_S <= 1.05  # the ramp's length, drawn in 0.3-1 s
    middle = held[: max(arrived, 1)]
    assert all(b >= a for a, b in itertools.pairwise(middle))  # monotonic
    assert any(before * 1.2 < h < before * 1.8 for h in middle)  # not a step


# ------------------------------------------------------------------ spasms
def test_spasms_come_at_their_rate_and_last_half_a_second_to_3_s() -> None:
    traits = StandingTraits.of(load_leg(), {"spasm_rate": 20.0, "spasm_force": 1.5})
    spasms = Spasms(traits, np.random.default_rng(5))
    dt = 0.05
    force = np.array([spasms.force_n(k * dt) for k in range(int(3600 / dt))])
    on = force > 0
    starts = np.flatnonzero(on[1:] & ~on[:-1])
    ends = np.flatnonzero(~on[1:] & on[:-1])
    lengths = (ends[: len(starts)] - starts[: len(ends)]) * dt
    assert len(starts) == pytest.approx(0.1 * 20.0 * 60, rel=0.2)  # per hour
    assert lengths.min() >= 0.5 - 2 * dt and lengths.max() <= 3.0 + dt
    assert force.max() == pytest.approx(100.0 * 1.5, rel=0.02)


def test_a_spasm_adds_force_on_one_quadriceps_only() -> None:
    """The force transducer (and the knee) feel the spasm; the strategies'
    scoring truth is the stimulated force."""
    quiet, spastic = (
        BENCH.rig(0, {**STILL, "spasms_per_min": rate}, [{"kind": "force"}], 200.0, 20.0, 300.0, 0)
        for rate in (0.0, 30.0)
    )
    for rig in (quiet, spastic):
        run(rig, 0, 40, 160.0)
        rig.standing = True
    extra = []
    for k in range(40, 40 + 20 * 60):
        a = quiet.pulse(k * PERIOD_S, (160.0, 160.0)).readings
        b = spastic.pulse(k * PERIOD_S, (160.0, 160.0)).readings
        diff = [y["force"] - x["force"] for x, y in zip(a, b, strict=True)]  # type: ignore[operator]
        extra.append((diff[0], diff[1]))
    left, right = np.array(extra).T
    assert left.max() > 50.0 and right.max() > 50.0  # both legs have spasms...
    # ...each on its own leg (the force–length of a knee pushed harder onto
    # its stop moves the other's stimulated force by a few newtons only)
    assert np.mean((left > 20.0) & (right > 20.0)) < 0.5 * np.mean((left > 20.0) | (right > 20.0))
    assert not spastic.knees[0].buckled and spastic.knees[0].flexion_deg <= 0.1  # extension


# ------------------------------------------------------------------ patients
def test_the_patients_standing_factors_follow_their_distributions() -> None:
    pop = population(400, seed=0)
    f = {
        name: np.array([p.standing_factors()[name] for p in pop])
        for name in pop[0].standing_factors()
    }
    for name in ("c_posture_rate", "c_posture_hold", "arm_strength", "spasm_rate", "spasm_force"):
        assert np.median(f[name]) == pytest.approx(1.0, abs=0.12), name
    delay_ms = 200.0 * f["arm_delay"]
    assert delay_ms.min() >= 150.0 and delay_ms.max() <= 250.0
    assert np.std(np.log(f["spasm_rate"])) > 0.7  # spasticity varies widely
    # and they reach the rig: two patients differ in what their arms can do
    a, b = (BENCH.rig(i, {}, [], 200.0, 20.0, 300.0, 0) for i in (0, 1))
    assert a.behaviour.traits.arm_max_share != b.behaviour.traits.arm_max_share
