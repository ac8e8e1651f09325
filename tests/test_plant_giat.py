"""Giat/Mizrahi plant: recruitment, activation, mechanics, fatigue and
recovery, each against an independent calculation or the seed's facts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim.plant import giat_kernel as G
from sim.plant.base import PulseTrain
from sim.plant.giat import GiatMizrahiPlant
from sim.plant.metabolic import ForceRelation, TanhCurve, concatenate
from sim.plant.params import GiatMizrahiParams, load_giat
from sim.plant.recruitment import eq21_coefficients, recruited_fraction
from tests.plant_reference import giat_reference

PARAMS = load_giat()


def ramp_pulses(
    up_s: float = 6.0, down_s: float = 6.0, lo: float = 30.0, hi: float = 220.0, f: float = 20.0
) -> PulseTrain:
    t = np.arange(0, up_s + down_s, 1 / f)
    current = np.where(t < up_s, lo + (hi - lo) * t / up_s, hi - (hi - lo) * (t - up_s) / down_s)
    return PulseTrain(t, current, np.full(t.shape, 300.0))


# ------------------------------------------------------------- recruitment
def test_recruitment_threshold_sigmoid_and_saturation() -> None:
    rc = PARAMS.recruitment
    x = np.linspace(0, 400, 801)
    r = recruited_fraction(x, rc.slope_per_ma, rc.midpoint_ma, rc.threshold_ma)
    assert np.all(r[x <= 30] == 0), "no force below the ~30 mA threshold"
    assert np.all(np.diff(r) >= 0)
    assert r[x == 220][0] > 0.9 and r[-1] > 0.99
    slope = np.diff(r)
    assert np.argmax(slope) == pytest.approx(np.searchsorted(x, rc.midpoint_ma), abs=2), (
        "steepest in the middle: linear-like rise, then levelling off"
    )
    a, b, c, d = eq21_coefficients(rc.slope_per_ma, rc.midpoint_ma, rc.threshold_ma)
    assert a * math.tanh(b * (150 - c)) + d == pytest.approx(
        float(recruited_fraction(np.array([150.0]), b, c, rc.threshold_ma)[0])
    )


def test_ramp_shows_threshold_and_derecruitment_hysteresis() -> None:
    """Item 6. Seed 2.2.1 protocol (30 -> 220 mA in 6 s, back in 6 s, 20 Hz)
    on a muscle that fatigues: no force below ~30 mA, and more force on the
    way down at 60 mA (x2.0), 80 mA (x1.5) and 125 mA (x1.07), x1.27 on
    average over 50-200 mA; the loop closes at the turning point (170-200 mA:
    within 3 %, the fibres
    recruited there fatigued during the turn). The old plant kept its loop
    (1.06 at 125 mA) only because its fatigue started flat; with fatigue
    that decays from the start, a facilitation of the old size (gain 0.12)
    reverses it (0.97 at 125 mA)."""
    train = ramp_pulses()
    t_out = np.arange(0.05, 12.0, 0.05)
    force = GiatMizrahiPlant().simulate(train, t_out).force_n
    current = np.interp(t_out, train.t_s, train.current_ma)
    assert force[current < 32].max() < 0.02 * force.max()

    def ratio(c: float) -> float:
        up = (t_out < 6) & (np.abs(current - c) < 4)
        down = (t_out > 6) & (np.abs(current - c) < 4)
        return float(force[down].mean() / force[up].mean())

    assert ratio(60) > 1.5 and ratio(80) > 1.4 and ratio(125) > 1.03, "more force on the way down"
    assert 0.97 < ratio(170) < 1.05 and 0.97 < ratio(200) < 1.03, "closes at the top"
    bands = np.arange(50, 201, 10)
    assert np.mean([ratio(float(c)) for c in bands]) > 1.2, "the loop as a whole does not reverse"


def test_twitch_is_a_fifth_of_the_tetanus() -> None:
    """Item 6. Peak twitch force / 50 Hz tetanic force = 0.21 (was 0.37).
    Electrically evoked human quadriceps twitches are ~0.1-0.25 of the
    tetanus; paralysed muscle is faster (twitch rise ~80 ms, Bickel 2004)
    and faster muscle has the higher ratio: ~0.2, peak at ~67 ms."""
    t_out = np.arange(0.0005, 1.2, 0.0005)
    twitch = GiatMizrahiPlant(fatigue=False).simulate(PulseTrain.full_activation([0.0]), t_out)
    tetanus = GiatMizrahiPlant(fatigue=False).simulate(
        PulseTrain.full_activation(np.arange(0, 1, 1 / 50)), t_out
    )
    ratio = twitch.force_n.max() / tetanus.force_n[(t_out > 0.5) & (t_out < 1.0)].mean()
    assert 0.15 < ratio < 0.25
    assert 0.06 <= t_out[np.argmax(twitch.force_n)] <= 0.09


def test_pulse_width_changes_recruitment_through_charge() -> None:
    out = np.array([1.0])
    narrow = GiatMizrahiPlant().simulate(PulseTrain.train(0, 1, 30, 120, 100), out).force_n[0]
    wide = GiatMizrahiPlant().simulate(PulseTrain.train(0, 1, 30, 120, 300), out).force_n[0]
    assert 0 <= narrow < 0.6 * wide


# -------------------------------------------------------------- activation
def activation_trace(f_hz: float, seconds: float) -> np.ndarray:
    t_out = np.arange(0.0005, seconds, 0.0005)
    pulses = PulseTrain.full_activation(np.arange(0, seconds, 1 / f_hz))
    return GiatMizrahiPlant(fatigue=False).simulate(pulses, t_out).observables["activation"]


def test_twitch_rises_in_tens_of_ms() -> None:
    a = (
        GiatMizrahiPlant(fatigue=False)
        .simulate(PulseTrain.full_activation([0.0]), np.arange(0.0005, 0.6, 0.0005))
        .observables["activation"]
    )
    t_peak = (np.argmax(a) + 1) * 0.0005
    assert 0.02 <= t_peak <= 0.08
    assert a[-1] < 0.05 * a.max(), "relaxes within half a second"


def test_fusion_with_frequency() -> None:
    ripple = {}
    mean = {}
    for f in (10, 20, 30, 50):
        a = activation_trace(f, 1.5)[-1600:]
        ripple[f] = (a.max() - a.min()) / a.max()
        mean[f] = a.mean()
    assert ripple[10] > 0.3, "partial fusion at 10 Hz"
    assert ripple[20] < 0.2 and ripple[30] < 0.06, "fused tetanus from 20-30 Hz"
    assert mean[50] > 0.85 and ripple[50] < 0.02, "fully activated at 50 Hz"
    assert mean[10] < mean[20] < mean[30] < mean[50]


def test_tetanus_relaxes_quickly() -> None:
    t_out = np.arange(0.0005, 1.5, 0.0005)
    pulses = PulseTrain.full_activation(np.arange(0, 1.0, 1 / 30))
    a = GiatMizrahiPlant(fatigue=False).simulate(pulses, t_out).observables["activation"]
    plateau = a[(t_out > 0.8) & (t_out < 0.97)].mean()
    half = t_out[(t_out > 0.97) & (a < 0.5 * plateau)][0] - 29 / 30
    assert 0.03 < half < 0.15


def test_calcium_and_troponin_against_an_independent_integration() -> None:
    """Eqs 3.18-3.20 integrated here with solve_ivp from their printed form."""
    act = PARAMS.activation
    pulses = np.arange(0, 0.3, 1 / 20)

    def rhs(t: float, y: np.ndarray) -> list[float]:
        ca, y1 = y
        u = 1.0 if np.any((t >= pulses) & (t < pulses + act.ap_duration_s)) else 0.0
        return [
            act.r0_per_s * (1 - ca / act.ca_sat) * u - act.vm_per_s * ca / (ca + act.km),
            (1 - y1) * ca / act.t_atc_s - y1 / act.t_dtc_s,
        ]

    t_out = np.linspace(0.001, 0.3, 300)
    edges = sorted({*pulses, *(pulses + act.ap_duration_s), 0.3})
    y = [0.0, 0.0]
    ref = []
    for a, b in zip([0.0, *edges], edges, strict=False):
        if b <= a:
            continue
        sel = (t_out > a) & (t_out <= b)
        if sel.any():
            ref.extend(solve_ivp(rhs, (a, b), y, rtol=1e-10, atol=1e-12, t_eval=t_out[sel]).y[1])
        y = solve_ivp(rhs, (a, b), y, rtol=1e-10, atol=1e-12).y[:, -1]
    ours = (
        GiatMizrahiPlant(fatigue=False)
        .simulate(PulseTrain.full_activation(pulses), t_out)
        .observables["y1"]
    )
    np.testing.assert_allclose(ours, np.array(ref), atol=2e-4)


# --------------------------------------------------------------- mechanics
def test_plant_matches_a_solve_ivp_reference_of_the_same_model() -> None:
    plant = GiatMizrahiPlant()
    train = PulseTrain.train(0, 4, 30, 180, 300, on_s=1.5, off_s=0.5)
    t_out = np.arange(0.01, 4, 0.01)
    s0 = plant.state.copy()
    rec = plant.recruitment(train.current_ma, train.pulse_width_us)
    ours = plant.simulate(train, t_out).force_n
    ref = giat_reference(plant.p, s0, train.t_s, rec, t_out)
    assert np.max(np.abs(ours - ref)) < 0.005 * ref.max()


def test_mass_term_is_negligible_in_isometric_contraction() -> None:
    """Eq 3.10 with the muscle mass M, integrated with Radau, against the
    plant's massless mechanics, for a 30 Hz tetanus."""
    plant = GiatMizrahiPlant(fatigue=False)
    p = plant.p
    mt = PARAMS.musculotendon
    mass_kg = mt.pcsa_cm2 * 1e-4 * mt.optimal_fibre_length_m * 1060.0
    t_out = np.arange(0.01, 0.6, 0.005)
    pulses = np.arange(0, 0.6, 1 / 30)
    massless = plant.simulate(PulseTrain.full_activation(pulses), t_out).force_n

    def rhs(t: float, y: np.ndarray) -> list[float]:
        ca, y1, lm, v = y
        u = 1.0 if np.any((t >= pulses) & (t < pulses + p[G.P_AP])) else 0.0
        a = y1 * y1
        fiso = p[G.P_FZ] * G.force_length(lm, p) * a
        fv, _ = G.force_velocity(v / p[G.P_VMAX], p)
        fm = G.passive_force(lm, p) + p[G.P_KD] * v + fiso * fv
        ft = G.tendon_force(p[G.P_LMT] - lm * p[G.P_COSA], p)
        return [
            p[G.P_R0] * (1 - ca / p[G.P_CAS]) * u - p[G.P_VM] * ca / (ca + p[G.P_KM]),
            (1 - y1) * ca / p[G.P_TATC] - y1 / p[G.P_TDTC],
            v,
            (ft - fm * p[G.P_COSA]) / (mass_kg * p[G.P_COSA]),
        ]

    y0 = [0.0, 0.0, float(GiatMizrahiPlant(fatigue=False).state[G.LM]), 0.0]
    sol = solve_ivp(
        rhs, (0, 0.6), y0, method="Radau", t_eval=t_out, max_step=0.0005, rtol=1e-7, atol=1e-9
    )
    with_mass = np.array([G.tendon_force(p[G.P_LMT] - lm * p[G.P_COSA], p) for lm in sol.y[2]])
    with_mass -= p[G.P_FT_REST]
    # Derecruitment facilitation is part of the plant, not of eq 3.10; under
    # a steady train it is 1.
    assert plant.advance_to(0.6)["facilitation"] == 0.0
    late = t_out > 0.3
    rel = np.abs(with_mass[late] - massless[late]) / massless.max()
    assert rel.max() < 0.03


def test_knee_angle_changes_force_but_normalised_recruitment_agrees() -> None:
    train = ramp_pulses(f=20)
    t_out = np.arange(0.1, 6.0, 0.1)
    curves = {}
    for angle in (0, 30, 60, 90):
        curves[angle] = (
            GiatMizrahiPlant(fatigue=False, knee_angle_deg=angle).simulate(train, t_out).force_n
        )
    peaks = {a: c.max() for a, c in curves.items()}
    assert max(peaks.values()) > 1.1 * min(peaks.values()), "force depends on muscle length"
    normalised = np.array([c / c.max() for c in curves.values()])
    assert np.max(normalised.max(axis=0) - normalised.min(axis=0)) < 0.1, (
        "normalising to the maximal force nearly removes the length effect (seed 2.2.1)"
    )


def tetanus_by_angle(
    params: GiatMizrahiParams | None,
) -> tuple[dict[int, float], dict[int, float]]:
    """A fresh 1 s 50 Hz full tetanus at every 5 deg of knee flexion: the force
    and the fibre length at 0.9 s."""
    pulses = PulseTrain.full_activation(np.arange(0, 1, 1 / 50))
    force, length = {}, {}
    for angle in range(0, 91, 5):
        res = GiatMizrahiPlant(params, False, angle).simulate(pulses, np.array([0.9]))
        force[angle] = float(res.force_n[0])
        length[angle] = float(res.observables["fibre_length_m"][0])
    return force, length


def test_stimulated_force_peaks_at_intermediate_knee_flexion() -> None:
    """Item 4. Tetanic force above rest, fresh, 50 Hz: 820 N at 0 deg, 1039 N
    at 60-70 deg (the peak), 1017 N at 90 deg (pretrained then: 597, 534, 397 N: the
    descending limb everywhere). Quadriceps knee extension torque peaks at
    about 60-70 deg of flexion; the rig's moment arm is constant (eq 3.1), so
    torque follows force. The fibres sit on the ascending limb (L < 1) at
    every angle and lengthen with flexion."""
    force, length = tetanus_by_angle(None)
    peak = max(force, key=lambda a: force[a])
    assert 55 <= peak <= 75
    assert force[0] < 0.85 * force[peak] and force[90] > 0.9 * force[peak]
    lz = PARAMS.musculotendon.optimal_fibre_length_m
    assert all(length[a] < lz for a in force), "ascending limb"
    assert all(np.diff([length[a] for a in sorted(length)]) > 0), "fibres lengthen with flexion"


def test_knee_rig_equation_3_1() -> None:
    plant = GiatMizrahiPlant(fatigue=False, knee_angle_deg=60)
    obs = plant.advance_to(0.5)
    rig = PARAMS.knee_rig
    expect = (
        rig.r3_m * obs["tendon_force_n"]
        - rig.passive_torque_nm
        - rig.r4_m * 9.81 * rig.shank_mass_kg * math.cos(math.radians(60))
    ) / rig.r5_m
    assert obs["ankle_force_n"] == pytest.approx(expect)


def test_training_state_scales_strength() -> None:
    """Seed Table 2.1: 760 N pretrained, 1280 N after 8 weeks (the default)."""
    pretrained = PARAMS.model_copy(
        update={
            "musculotendon": PARAMS.musculotendon.model_copy(
                update={"force_per_area_n_per_cm2": 27.0, "pcsa_cm2": 28.2}
            )
        }
    )
    assert PARAMS.musculotendon.max_force_n == pytest.approx(1280.0)
    assert pretrained.musculotendon.max_force_n == pytest.approx(761.4)
    out = np.array([1.0])
    pulses = PulseTrain.full_activation(np.arange(0, 1, 1 / 30))
    # At the optimum (65 deg): on the ascending limb a stronger muscle
    # stretches its tendon more and its fibres lose force-length, so 0 deg
    # would understate the strength ratio (1.50 instead of 1.68).
    before = GiatMizrahiPlant(pretrained, False, 65).simulate(pulses, out).force_n[0]
    after = GiatMizrahiPlant(PARAMS, False, 65).simulate(pulses, out).force_n[0]
    assert after / before == pytest.approx(1280 / 761.4, rel=0.08), "Table 2.1: 760 -> 1280 N"


# --------------------------------------------------------- fatigue, recovery
def test_printed_table_3_1_is_unusable_and_the_corrected_one_meets_the_facts() -> None:
    """Printed Table 3.1 gives pH(0) = 5.83 < d7: negative force at t = 0. The
    corrected curve keeps the printed d3 = -30.001 s, starts at rest (7.0),
    and its floor with Pi's is the ischaemic residual force of 0.15
    (Rabischong & Guiraud 1993: 14.7 +/- 2.3 % with a tourniquet)."""
    printed = PARAMS.metabolic.printed_table_3_1
    ph0 = printed["d1"] * math.tanh(printed["d2"] * (0 - printed["d3"])) + printed["d4"]
    assert ph0 == pytest.approx(5.83, abs=0.01)
    f = ForceRelation(printed["d5"], printed["d6"], printed["d7"])
    assert f.f(ph0) < 0, "as printed, force would be negative at t = 0"
    ph, pi = PARAMS.metabolic.ph, PARAMS.metabolic.pi
    curve = TanhCurve(ph.fatigue.k1, ph.fatigue.k2, ph.fatigue.k3, ph.fatigue.k4)
    assert curve.k3 == printed["d3"], "printed d3 kept"
    assert curve.value(0) == pytest.approx(ph.rest) and 7.0 <= ph.rest <= 7.2
    # t = 0 is past the inflection (d3 < 0): the decay is steepest at the start
    assert curve.slope_at_value(curve.value(0)) < curve.slope_at_value(curve.value(1)) < 0
    f_ph = ForceRelation(ph.force.d5, ph.force.d6, ph.force.d7)
    f_pi = ForceRelation(pi.force.d5, pi.force.d6, pi.force.d7)
    pi_curve = TanhCurve(pi.fatigue.k1, pi.fatigue.k2, pi.fatigue.k3, pi.fatigue.k4)
    assert pi_curve.value(0) == pytest.approx(pi.rest)
    floor = f_ph.normalised(curve.value(1e5), ph.rest) * f_pi.normalised(
        pi_curve.value(1e5), pi.rest
    )
    assert floor == pytest.approx(0.15, abs=0.005)


def test_inverse_of_the_tanh_curve() -> None:
    curve = TanhCurve(-0.4, 0.04, 24.0, 6.7)
    for t in (-50.0, 0.0, 24.0, 80.0):
        assert curve.inverse(curve.value(t)) == pytest.approx(t, abs=1e-6)
    with pytest.raises(ValueError, match="outside the open range"):
        curve.inverse(7.2)


def test_concatenation_equals_the_autonomous_ode() -> None:
    ph = PARAMS.metabolic.ph
    fat = TanhCurve(ph.fatigue.k1, ph.fatigue.k2, ph.fatigue.k3, ph.fatigue.k4)
    rec = TanhCurve(ph.recovery.k1, ph.recovery.k2, ph.recovery.k3, ph.recovery.k4)
    segments = [(True, 40.0), (False, 90.0), (True, 25.0), (False, 300.0), (True, 60.0)]
    explicit = concatenate(fat, rec, ph.rest, segments)
    x = ph.rest
    for (stim, dur), (_, expect) in zip(segments, explicit, strict=True):
        curve = fat if stim else rec
        x = solve_ivp(
            lambda t, y, c=curve: [c.slope_at_value(y[0])], (0, dur), [x], rtol=1e-11, atol=1e-12
        ).y[0, -1]
        assert x == pytest.approx(expect, abs=1e-6)


def test_metabolic_grid_step_matches_solve_ivp() -> None:
    """The kernel advances metabolites on a 0.1 s grid (midpoint rule, dose
    held over the step); against solve_ivp of the same rates, for a pool at
    full dose without perfusion and then at rest: eq 3.7 and the recovery
    curve themselves."""
    plant = GiatMizrahiPlant()
    p, s = plant.p, plant.state.copy()
    ph = PARAMS.metabolic.ph
    fat = TanhCurve(ph.fatigue.k1, ph.fatigue.k2, ph.fatigue.k3, ph.fatigue.k4)
    for _ in range(600):  # 60 s at dose 1, perfusion 0
        s[G.DOSE0] = p[G.P_DT_MET]
        s[G.UINT] = s[G.U_MARK] + p[G.P_DT_MET] * 2.0
        G.metabolic_step(s, p)
    assert s[G.PH0] == pytest.approx(fat.value(60.0), abs=1e-6), "eq 3.7 exactly"

    def rates(_t: float, y: np.ndarray) -> list[float]:
        return list(G.metabolic_rates(y[0], y[1], 0.0, 1.0, p))

    y0 = [s[G.PH0], s[G.PI0]]
    for _ in range(3000):  # 5 min at rest, full perfusion
        s[G.UINT] = s[G.U_MARK]
        G.metabolic_step(s, p)
    ref = solve_ivp(rates, (0, 300.0), y0, rtol=1e-10, atol=1e-12).y[:, -1]
    np.testing.assert_allclose([s[G.PH0], s[G.PI0]], ref, rtol=1e-7)


def fatigue_run(
    current_ma: float | None,
    seconds: float,
    rest_s: float = 0.0,
    test_s: float = 0.0,
    f: float = 30.0,
    params: object = None,
    knee_angle_deg: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0, seconds, 1 / f)
    if test_s:
        t = np.concatenate([t, seconds + rest_s + np.arange(0, test_s, 1 / f)])
    c = np.full(t.shape, np.nan if current_ma is None else current_ma)
    pulses = PulseTrain(t, c, np.full(t.shape, 300.0))
    t_out = np.arange(0.1, seconds + rest_s + test_s, 0.1)
    plant = GiatMizrahiPlant(params, knee_angle_deg=knee_angle_deg)  # type: ignore[arg-type]
    res = plant.simulate(pulses, t_out)
    return t_out, res.force_n


def test_fatigue_decays_like_an_exponential_from_the_start() -> None:
    """Item 1. Continuous supramaximal 30 Hz (300 mA) for 3 min: force peaks
    within the first second, is 0.82 of peak at 10 s (was 0.975-1.00: a flat
    start), decays fastest in the first seconds, a single exponential
    (tau ~25 s) fits 1-90 s with r2 = 0.985, and ends low and non-zero (0.26
    at 110 s, Rabischong 1993: 21.1 +/- 10.6 %; 0.26 at 180 s)."""
    t, force = fatigue_run(300.0, 180.0)
    peak = force.max()
    assert t[np.argmax(force)] < 1.0
    assert force[np.argmin(abs(t - 10))] / peak < 0.86
    rate = -np.diff(force)
    assert rate[(t[1:] > 2) & (t[1:] < 4)].mean() >= rate[(t[1:] > 10) & (t[1:] < 12)].mean()
    assert np.all(np.diff(force[t > 1]) < 0.05), "monotonic decay after the first second"
    sel = (t > 1) & (t < 90)
    y = np.log(force[sel] - 0.9 * force[-1])
    slope, icpt = np.polyfit(t[sel], y, 1)
    r2 = 1 - np.sum((y - (slope * t[sel] + icpt)) ** 2) / np.sum((y - y.mean()) ** 2)
    assert r2 > 0.97 and 20 < -1 / slope < 40
    at_110 = force[np.argmin(abs(t - 110))] / peak
    assert 0.15 < at_110 < 0.32, "Rabischong 1993: 21.1 +/- 10.6 % at 110 s"
    assert 0.15 < force[-1] / peak < 0.3, "low, non-zero, functionless at 3 min (seed 2.2.2)"


def test_ischaemia_lowers_the_residual_force() -> None:
    """Without perfusion (a tourniquet) the 110 s residual drops from 0.26
    to 0.18 (Rabischong & Guiraud 1993: 21.1 % -> 14.7 %)."""
    met = PARAMS.metabolic.model_copy(update={"occlusion_force_fraction": 1e-6})
    tourniquet = PARAMS.model_copy(update={"metabolic": met})
    _t, free = fatigue_run(300.0, 110.0)
    _t, cuffed = fatigue_run(300.0, 110.0, params=tourniquet)
    assert cuffed[-1] / cuffed.max() < free[-1] / free.max() - 0.05
    assert 0.12 < cuffed[-1] / cuffed.max() < 0.2


def test_fatigue_level_depends_on_the_dose() -> None:
    """Item 2. After 10 min the force left (of its initial value) depends on
    the dose: 10 Hz at 300 mA 0.42 > 20 Hz 0.28 > 50 Hz at 400 mA 0.25 (were
    0.215 and 0.201 for 10 and 50 Hz); with recovery balancing it, 10 Hz has
    settled (< 2 % change over the last 2 min)."""
    ends = {}
    for f, cur in ((10, 300.0), (20, 300.0), (50, 400.0)):
        t, force = fatigue_run(cur, 600.0, f=f)
        ends[f] = force[-1] / force[t < 3].max()
        if f == 10:
            late = force[t > 480]
            assert (late.max() - late.min()) / late.mean() < 0.02
    assert ends[10] > ends[20] + 0.1
    assert ends[20] > ends[50] + 0.02
    assert ends[10] > 0.4


def test_over_stimulation_fatigues_faster_and_spends_the_reserve() -> None:
    """Item 2 / seed ch. 3: a stronger current fatigues more of the muscle.
    After 3 min at 110 mA (r = 0.45) the relative force left is higher than at
    300 mA, and raising the current then to 300 mA recruits fresh fibres:
    2.45x the force left after 3 min at 300 mA."""
    _t, moderate = fatigue_run(110.0, 180.0)
    _t, strong = fatigue_run(300.0, 180.0)
    assert strong[-1] / strong.max() < moderate[-1] / moderate.max()
    pulses = np.arange(0, 185, 1 / 30)
    cur = np.where(pulses < 180, 110.0, 300.0)
    switched = (
        GiatMizrahiPlant()
        .simulate(PulseTrain(pulses, cur, np.full(cur.shape, 300.0)), np.array([184.0]))
        .force_n[0]
    )
    assert switched > 2.0 * strong[-1]


def test_recovery_has_a_fast_and_a_slow_component() -> None:
    """Item 3. After the 3-min test (0.26 of fresh force) a 2 s test train
    gives 0.51 after 1 min (a fast phase: Pi/PCr, tau 90 s), 0.75 after 6
    min, 0.90 after 15 min and 0.98 after 40 min (the slow phase: pH, back
    at 35-40 min). Was 0.24 (1 min), 0.46 (6 min), 0.88 (20 min): no fast
    phase."""
    got = {}
    for rest_min in (1, 6, 15, 40):
        t, force = fatigue_run(300.0, 180.0, rest_s=rest_min * 60.0, test_s=2.0)
        got[rest_min] = force[-5:].max() / force[t < 10].max()
    assert 0.4 < got[1] < 0.6, "fast: a quarter of the loss back within a minute"
    assert 0.65 < got[6] < 0.82
    assert 0.82 < got[15] < 0.94, "slow: still short of fresh after 15 min"
    assert got[40] > 0.95
    fatigued = 0.26
    fast_share = (got[1] - fatigued) / (1 - fatigued)
    slow_rate = (got[15] - got[6]) / 9.0
    assert fast_share / 1.0 > 5 * slow_rate, "first minute recovers >5x faster than min 6-15"


def test_metabolites_recover_in_35_to_40_minutes() -> None:
    """Seed 2.6: pH back at rest after 35-40 min; Pi (PCr resynthesis)
    within minutes: the slow and the fast descriptor."""
    plant = GiatMizrahiPlant()
    plant.simulate(PulseTrain.full_activation(np.arange(0, 180, 1 / 30)), np.array([180.0]))
    at = {m: plant.advance_to(180 + m * 60) for m in (10, 20, 38)}
    rest = PARAMS.metabolic.ph.rest
    assert rest - at[20]["ph"] > 0.05, "pH not yet recovered at 20 min"
    assert rest - at[38]["ph"] < 0.02, "pH recovered at 35-40 min"
    assert at[10]["pi_mm"] - PARAMS.metabolic.pi.rest < 0.1, "Pi back within 10 min"


# ------------------------------------------------- passive equilibrium root
@pytest.mark.parametrize("knee_angle_deg", [None, 0.0, 30.0, 60.0, 90.0])
def test_the_rest_fibre_length_is_scipy_s_root(knee_angle_deg: float | None) -> None:
    """The plant's own halving gives brentq's root (to full precision) of the
    passive balance, for the muscle at every knee angle the tests use."""
    from scipy.optimize import brentq

    from sim.plant.giat import pack, rest_fibre_length

    p = pack(PARAMS, True, knee_angle_deg)

    def balance(lm: float) -> float:
        ft = G.tendon_force(p[G.P_LMT] - lm * p[G.P_COSA], p)
        return float(G.passive_force(lm, p) * p[G.P_COSA] - ft)

    expected = brentq(balance, 1e-4, p[G.P_LMT] / p[G.P_COSA] - 1e-6, xtol=1e-16, rtol=8.9e-16)
    assert rest_fibre_length(p) == pytest.approx(expected, rel=4 * np.finfo(float).eps)


def test_the_halving_refuses_an_interval_without_a_root() -> None:
    from sim.plant.giat import bisect_root

    assert bisect_root(lambda x: x - 0.3, 0.0, 1.0) == pytest.approx(0.3, abs=1e-15)
    with pytest.raises(ValueError, match="no sign change"):
        bisect_root(lambda x: x + 1.0, 0.0, 1.0)
