"""Issue 15, the world side: knee dynamics of a standing leg
(sim/plant/knee.py), sensors with noise, bias, lag and dropouts
(sim/sensors.py), and the two-legged standing rig of virtual patients
(sim/bench_muscle.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from sim.bench_muscle import GiatStandingBench
from sim.plant.knee import Knee, holding_force_n, leg_weight_n
from sim.plant.leg import load_leg
from sim.plant.params import GiatMizrahiParams
from sim.sensors import Sensor, SensorSpec

LEG = load_leg()


def settle(
    knee: Knee, force_n: float, load_n: float, seconds: float, offset_deg: float = 5.0
) -> None:
    forces = np.full(5, force_n)
    for _ in range(int(seconds / 0.05)):
        knee.advance(force_n, forces, 0.01, load_n, offset_deg)


# ------------------------------------------------------------------ knee
def test_holding_force_is_the_documented_189_n() -> None:
    """docs/plant.md: 70 kg, 30 % on the walker, double stance: 189 N."""
    assert holding_force_n(LEG, 0.3, 0.5, 5.0) == pytest.approx(188.5, abs=0.5)
    assert leg_weight_n(LEG, 0.3, 0.5) == pytest.approx(70 * 9.81 * 0.7 * 0.5)
    # single stance (a swing): the one leg carries all of it, twice the force
    assert holding_force_n(LEG, 0.3, 1.0, 5.0) == pytest.approx(377.1, abs=0.5)


def test_unloaded_knee_rests_on_the_stop_where_the_torques_balance() -> None:
    """No load, a constant quadriceps force F: the knee extends into the
    hyperextension stop until k_s·(θ_s − θ) + k_p·(θ_n − θ) = F·r."""
    knee = Knee(LEG)
    settle(knee, 200.0, 0.0, 5.0)
    k_s, k_p = LEG.extension_stop_nm_per_rad, LEG.knee_stiffness_nm_per_rad
    theta_s, theta_n = math.radians(LEG.extension_stop_deg), math.radians(LEG.knee_neutral_deg)
    expected = (k_s * theta_s + k_p * theta_n - 200.0 * LEG.quad_moment_arm_m) / (k_s + k_p)
    assert math.radians(knee.flexion_deg) == pytest.approx(expected, abs=1e-5)
    assert not knee.buckled


def test_a_known_torque_gives_the_expected_flexion() -> None:
    """With passive stiffness above the load's unstable stiffness (W·L·cos),
    flexion has a stable equilibrium: W·L·sin(θ + θ0) = F·r + k_p·θ, solved
    here by scipy's brentq; the simulated knee settles on it."""
    leg = LEG.model_copy(update={"knee_stiffness_nm_per_rad": 200.0})
    load = leg_weight_n(leg, 0.3, 0.5)
    force = 100.0
    theta0 = math.radians(5.0)

    def balance(theta: float) -> float:
        return (
            load * leg.shank_length_m * math.sin(theta + theta0)
            - force * leg.quad_moment_arm_m
            - leg.knee_stiffness_nm_per_rad * theta
        )

    expected = brentq(balance, 0.0, 1.0)
    knee = Knee(leg)
    settle(knee, force, load, 10.0)
    assert math.radians(knee.flexion_deg) == pytest.approx(expected, abs=1e-4)
    assert 0 < knee.flexion_deg < leg.buckle_angle_deg


def test_buckling_is_flexion_beyond_the_buckle_angle_under_load() -> None:
    hold = holding_force_n(LEG, 0.3, 0.5, 5.0)
    load = leg_weight_n(LEG, 0.3, 0.5)
    strong = Knee(LEG)
    settle(strong, 1.1 * hold, load, 10.0)
    assert not strong.buckled and strong.flexion_deg <= 0.0  # resting on the stop
    weak = Knee(LEG)
    t = 0.0
    while not weak.buckled and t < 5.0:
        settle(weak, 0.7 * hold, load, 0.05)
        t += 0.05
    # 30 % short of the holding force: gone within about a second
    assert weak.buckled and t < 1.5
    assert weak.flexion_deg > LEG.buckle_angle_deg
    unloaded = Knee(LEG)
    unloaded.state[0] = math.radians(45.0)  # sitting: flexed, but carries nothing
    settle(unloaded, 0.0, 0.0, 0.1)
    assert not unloaded.buckled


# --------------------------------------------------------------- sensors
def test_sensor_noise_bias_delay_and_dropouts() -> None:
    spec = SensorSpec("force", noise_sd_pct=10.0, bias_pct=5.0, delay_ms=100.0,
                      dropouts=((5.0, 1.0),))  # fmt: skip
    sensor = Sensor(spec, 200.0, np.random.default_rng(1))
    t = np.arange(0.0, 20.0, 0.05)
    readings = [sensor.read(float(ti), float(ti), 0.05) for ti in t]  # value = its own time
    got = {round(float(ti), 2): r for ti, r in zip(t, readings, strict=True)}
    assert got[0.0] is None  # nothing is old enough yet
    assert all(got[round(x, 2)] is None for x in np.arange(5.0, 6.0, 0.05))
    errors = np.array(
        [r - (ti - 0.1) for ti, r in zip(t, readings, strict=True) if r is not None and ti > 0.2]
    )
    assert np.mean(errors) == pytest.approx(0.05 * 200.0, abs=2.0)  # bias 5 % of scale
    assert np.std(errors) == pytest.approx(0.10 * 200.0, rel=0.1)  # noise 10 % of scale


def test_emg_noise_is_relative_and_random_dropouts_come_at_their_rate() -> None:
    spec = SensorSpec("emg", noise_sd_pct=20.0, dropout_rate_per_min=6.0, dropout_s=0.5)
    sensor = Sensor(spec, 1.0, np.random.default_rng(2))
    values = [sensor.read(k * 0.05, 4.0, 0.05) for k in range(20 * 600)]
    got = np.array([v for v in values if v is not None])
    assert np.std(got / 4.0) == pytest.approx(0.2, rel=0.1)
    dropped = sum(v is None for v in values) * 0.05
    assert 30 < dropped < 90  # ~60 dropouts of 0.5 s in 10 minutes (6/min)


def test_unknown_sensor_kind_is_refused() -> None:
    with pytest.raises(ValueError, match="sonar"):
        Sensor(SensorSpec("sonar"), 1.0, np.random.default_rng(0))  # type: ignore[arg-type]


# ------------------------------------------------------------------ rig
def test_the_rig_stands_two_legs_and_its_force_follows_the_knee() -> None:
    bench = GiatStandingBench(1000, 10.0)
    # A patient who stands still, and load changes as steps: the mechanics
    # alone (the standing behaviour: tests/test_standing_physiology.py).
    still = {
        "c_posture_per_min": 0,
        "spasms_per_min": 0,
        "load_ramp_min_s": 0,
        "load_ramp_max_s": 0,
    }
    rig = bench.rig(0, still, [{"kind": "force"}, {"kind": "knee_angle"}], 200.0, 20.0, 300.0, 0)
    rig.standing = True
    truth = None
    for k in range(100):
        step = rig.pulse(k / 20, (160.0, 160.0))
        truth = step.truth
        assert set(step.readings[0]) == {"force", "knee_angle"}
    assert truth is not None
    assert truth[0].force_n > truth[0].holding_n  # 160 mA holds this patient...
    assert truth[0].knee_deg <= 0.5 and not truth[0].buckled  # ...on the stop
    rig.set_load(0.3, 1.0, 5.0)  # all the weight onto the left leg
    moved = rig.pulse(5.0, (160.0, 160.0)).truth
    assert moved[0].holding_n == pytest.approx(2 * truth[0].holding_n)
    assert moved[1].holding_n == 0.0
    rig.set_load(0.6, 0.5, 5.0)  # the arms take 60 %
    assert rig.pulse(5.05, (160.0, 160.0)).truth[0].holding_n == pytest.approx(
        truth[0].holding_n * 0.4 / 0.7
    )


def test_the_use_day_differs_from_the_calibration_day() -> None:
    bench = GiatStandingBench(1000, {"threshold_ma": 30.0})
    cal = bench.calibration_muscle(0, 0)
    rig = bench.rig(0, {}, [], 200.0, 20.0, 300.0, 0)
    factor = bench.describe(0)["drift"]["threshold_ma"]
    assert abs(factor - 1.0) == pytest.approx(0.3)
    cal_params, use_params = cal.plant.params, rig.muscles[0].plant.params
    assert isinstance(cal_params, GiatMizrahiParams) and isinstance(use_params, GiatMizrahiParams)
    cal_th = cal_params.recruitment.threshold_ma
    use_th = use_params.recruitment.threshold_ma
    assert use_th == pytest.approx(cal_th * factor)


def test_the_plants_force_follows_the_knee_angle() -> None:
    """Force–length while the knee moves: a leg held at 30° of flexion gives
    the force of the same patient's plant built at 30° (isometric, Table
    3.1's C_lmt), more than the straight leg (the fibres sit on the
    ascending limb, docs/plant.md)."""
    from sim.plant.giat import GiatMizrahiPlant
    from sim.population import patient

    bench = GiatStandingBench(1000, 0.0)
    rig = bench.rig(0, {}, [], 200.0, 20.0, 300.0, 0)  # not standing: knees unloaded
    reference = GiatMizrahiPlant(patient(1000, 0).params("use", 0.0), knee_angle_deg=30.0)
    ref_force = 0.0
    for k in range(40):
        rig.knees[1].state[0] = math.radians(30.0)  # hold the right knee flexed
        rig.knees[1].state[1] = 0.0
        step = rig.pulse(k / 20, (160.0, 160.0))
        reference.deliver(k / 20, 160.0, 300.0)
        ref_force = float(
            np.mean([reference.advance_to((5 * k + j) / 100)["force_n"] for j in range(1, 6)])
        )
    straight, flexed = step.truth[0].force_n, step.truth[1].force_n
    assert flexed == pytest.approx(ref_force, rel=0.005)
    assert flexed > 1.05 * straight
