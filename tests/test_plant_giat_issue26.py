"""Issue 26's plant physiology, opt-in: the force-length curve near
extension, the slow energy store and the long-lasting low-frequency force
loss, on configs/plant/giat-mizrahi-issue26.yaml. The default plant
(giat-mizrahi.yaml) has them off until the evaluation's documented figures
are re-derived on them; the first tests pin that they are really off."""

from __future__ import annotations

import copy

import numpy as np

from sim.plant.base import PulseTrain
from sim.plant.giat import GiatMizrahiPlant
from sim.plant.params import PLANT_DIR, GiatMizrahiParams, load_giat
from tests.test_plant_giat import fatigue_run, tetanus_by_angle

DEFAULT = load_giat()
ISSUE26 = load_giat(str(PLANT_DIR / "giat-mizrahi-issue26.yaml"))
# The dynamometer tests the literature figures come from run at 60 deg of
# knee flexion, on the flat top of issue 26's force-length curve, where force
# follows activation and the metabolic state; near extension its fibres sit
# on the steep ascending limb (test_fatigue_reads_milder_near_extension).
RIG_DEG = 60.0


def without(
    params: GiatMizrahiParams, store: bool = False, low_frequency: bool = False
) -> GiatMizrahiParams:
    """params without the slow store and/or the low-frequency fatigue (the
    same switches the default file uses)."""
    met = params.metabolic
    update: dict[str, object] = {}
    if store:
        update["slow"] = met.slow.model_copy(update={"floor": 1.0})
    if low_frequency:
        update["low_frequency"] = met.low_frequency.model_copy(update={"max_release_loss": 0.0})
    return params.model_copy(update={"metabolic": met.model_copy(update=update)})


def with_sections_of(params: GiatMizrahiParams, source: GiatMizrahiParams) -> GiatMizrahiParams:
    met = params.metabolic.model_copy(
        update={"slow": source.metabolic.slow, "low_frequency": source.metabolic.low_frequency}
    )
    return params.model_copy(update={"metabolic": met})


# The metabolic part alone (pH, Pi), what the seed's chapter 3 models.
METABOLIC_ONLY = without(ISSUE26, store=True, low_frequency=True)


def ten_minutes_at_20_hz(params: GiatMizrahiParams) -> np.ndarray:
    t = np.arange(0, 600, 1 / 20)
    train = PulseTrain(t, np.full(t.shape, 300.0), np.full(t.shape, 300.0))
    return GiatMizrahiPlant(params).simulate(train, np.arange(1.0, 601.0, 1.0)).force_n


def test_the_default_plant_has_issue_26_off() -> None:
    """Opt-in: the default file switches both mechanisms off by their
    parameters and keeps main's force-length curve, so a 10-minute 20 Hz run
    gives exactly the force it gives with the stores driven hard (they cost
    nothing), and issue 26's sections would change it."""
    met = DEFAULT.metabolic
    assert met.slow.floor == 1.0 and met.low_frequency.max_release_loss == 0.0
    mt = DEFAULT.musculotendon
    assert mt.optimal_fibre_length_m == 0.091
    assert list(mt.fl_b) == [-9.8175, 19.6350, -8.2467], "zeros at L = 0.6 and 1.4"
    hard = met.model_copy(
        update={
            "slow": met.slow.model_copy(update={"depletion_tau_s": 1.0}),
            "low_frequency": met.low_frequency.model_copy(update={"rate_per_s": 1.0}),
        }
    )
    off = ten_minutes_at_20_hz(DEFAULT)
    driven = ten_minutes_at_20_hz(DEFAULT.model_copy(update={"metabolic": hard}))
    np.testing.assert_array_equal(off, driven)
    on = ten_minutes_at_20_hz(with_sections_of(DEFAULT, ISSUE26))
    assert on[-1] < 0.95 * off[-1], "issue 26's sections would weaken the default muscle"


def test_issue26_differs_from_the_default_only_where_documented() -> None:
    """The opt-in file is the default file plus issue 26's four changes."""
    mt = ISSUE26.musculotendon
    assert mt.optimal_fibre_length_m == 0.087
    met = ISSUE26.metabolic
    assert met.slow.floor == 0.4 and met.low_frequency.max_release_loss == 0.25
    back = with_sections_of(ISSUE26, DEFAULT).model_copy(
        update={"musculotendon": DEFAULT.musculotendon}
    )
    assert back == DEFAULT


def test_force_at_full_extension_is_062_of_the_peak() -> None:
    """Issue 26's curve. Tetanic force above rest, fresh, 50 Hz: 649 N at
    0 deg, 1042 N at 70 deg (the peak), 1017 N at 90 deg: 0 deg gives 0.62 of
    the peak (the default curve, zeros of eq 3.5 at L = 0.6/1.4 and a 0.091 m
    optimum: 820 N, 0.79). Quadriceps knee extension torque peaks at about
    60-70 deg of flexion and is roughly 0.5-0.7 of that peak at full
    extension; the rig's moment arm is constant (eq 3.1), so torque follows
    force. The fibres sit on the ascending limb (L < 1) at every angle and
    lengthen with flexion."""
    force, length = tetanus_by_angle(ISSUE26)
    peak = max(force, key=lambda a: force[a])
    assert 55 <= peak <= 75
    assert 0.5 <= force[0] / force[peak] <= 0.7, "full extension: 0.5-0.7 of the peak"
    assert force[90] > 0.9 * force[peak]
    lz = ISSUE26.musculotendon.optimal_fibre_length_m
    assert all(length[a] < lz for a in force), "ascending limb"
    assert all(np.diff([length[a] for a in sorted(length)]) > 0), "fibres lengthen with flexion"


def test_fatigue_reads_milder_near_extension() -> None:
    """The 3-minute test (30 Hz, 300 mA) at 0 deg (the standing knee) leaves
    0.27 of the peak at 180 s against 0.20 at 60 deg (0.30 and 0.22 without
    the slow store and low-frequency fatigue), and decays a little slower at
    first (0.85 at 10 s against 0.78): the fibres start on the steep
    ascending limb (L = 0.79 during the fresh tetanus) and, as the force and
    the tendon's stretch fall, lengthen towards the optimum. Still inside
    Rabischong's 21.1 +/- 10.6 %. Real muscle also loses Ca sensitivity at
    short lengths, which makes fatigue larger there (not modelled:
    docs/plant.md)."""
    t, straight = fatigue_run(300.0, 180.0, params=ISSUE26, knee_angle_deg=0.0)
    _t, flexed = fatigue_run(300.0, 180.0, params=ISSUE26, knee_angle_deg=RIG_DEG)
    rel_straight = straight[-1] / straight.max()
    rel_flexed = flexed[-1] / flexed.max()
    assert 0.24 < rel_straight < 0.3
    assert rel_straight > rel_flexed + 0.05
    at_10 = np.argmin(abs(t - 10))
    assert straight[at_10] / straight.max() > flexed[at_10] / flexed.max()


def test_force_keeps_falling_past_the_metabolic_plateau() -> None:
    """Continuous 20 Hz at 300 mA on the standing knee (0 deg), the slow
    store alone (low-frequency fatigue off). The metabolic state plateaus
    within minutes (0.313 of the first second's force from 3 to 60 min
    without the slow store); the slow store keeps force falling: 0.283 at
    10 min, 0.24 at 30 min, 0.20 at 60 min (0.90 / 0.77 / 0.65 of the
    metabolic plateau), so a strong patient does not stand for ever at the
    ceiling. It refills over hours: 2 h after, the metabolites are long back
    and a 2 s test train gives 0.74 of the fresh muscle's force."""
    t = np.arange(0, 3600, 1 / 20)
    train = PulseTrain(t, np.full(t.shape, 300.0), np.full(t.shape, 300.0))
    marks = np.array([1.0, 180.0, 600.0, 1800.0, 3600.0])
    store_only = without(ISSUE26, low_frequency=True)
    flat = GiatMizrahiPlant(METABOLIC_ONLY, knee_angle_deg=0.0).simulate(train, marks).force_n
    slow = GiatMizrahiPlant(store_only, knee_angle_deg=0.0).simulate(train, marks).force_n
    assert np.ptp(flat[1:]) / flat[1] < 0.01, "the metabolic part plateaus"
    rel = slow / slow[0]
    assert np.all(np.diff(rel[1:]) < -0.015), "and the force keeps falling"
    assert 0.55 < slow[-1] / flat[-1] < 0.75
    t2 = np.concatenate([t, 3600 + 7200 + np.arange(0, 2, 1 / 20)])
    train2 = PulseTrain(t2, np.full(t2.shape, 300.0), np.full(t2.shape, 300.0))
    after = GiatMizrahiPlant(store_only, knee_angle_deg=0.0).simulate(
        train2, np.array([1.0, 10801.9])
    )
    rel_after = after.force_n[1] / after.force_n[0]
    # 0.65 of the plateau at the end, 0.74 of fresh 2 h later
    assert slow[-1] / flat[-1] + 0.05 < rel_after < 0.9, "the store refills over hours"


def test_the_whole_muscle_is_not_back_40_min_after_the_3_minute_test() -> None:
    """At 60 deg the metabolic part is back (0.98 of fresh after 40 min:
    test_recovery_has_a_fast_and_a_slow_component's figure on this curve);
    the whole muscle is not (0.84), because the store and the Ca release heal
    over hours (high-frequency force is not fully back an hour after a
    fatiguing protocol, e.g. Rankin & Stokes 1992: 68-80 % at 50 Hz)."""
    got = {}
    for name, params in (("metabolic", METABOLIC_ONLY), ("whole", ISSUE26)):
        t, force = fatigue_run(
            300.0, 180.0, rest_s=40 * 60.0, test_s=2.0, params=params, knee_angle_deg=RIG_DEG
        )
        got[name] = force[-5:].max() / force[t < 10].max()
    assert got["metabolic"] > 0.95
    assert 0.75 < got["whole"] < 0.92


def after_the_3_minute_test(
    params: GiatMizrahiParams, rests_s: tuple[float, ...], f_hz: tuple[float, ...]
) -> dict[tuple[float, float], float]:
    """Force of a 1.5 s test train at each of f_hz after the 3-minute test
    (60 deg, 300 mA, 30 Hz) and each of rests_s of rest, over that of a
    fresh muscle, by (rest_s, f_hz). One muscle rests through them all, in
    order; each test train is given to a copy of it, so no hour of rest is
    integrated twice (the 5 ms idle step over a day's rest is what this
    test's time is made of)."""
    tired = GiatMizrahiPlant(params, knee_angle_deg=RIG_DEG)
    t = np.arange(0, 180, 1 / 30)
    three_minutes = PulseTrain(t, np.full(t.shape, 300.0), np.full(t.shape, 300.0))
    tired.simulate(three_minutes, np.array([180.0]))
    got = {}
    for rest_s in sorted(rests_s):
        start = 180 + rest_s
        tired.simulate(PulseTrain(np.array([]), np.array([]), np.array([])), np.array([start]))
        for f in f_hz:
            test = np.arange(0, 1.5, 1 / f)
            train = PulseTrain(start + test, np.full(test.shape, 300.0), np.full(test.shape, 300.0))
            after = copy.deepcopy(tired).simulate(train, np.array([start + 1.45]))
            fresh_train = PulseTrain(test, np.full(test.shape, 300.0), np.full(test.shape, 300.0))
            fresh = GiatMizrahiPlant(params, knee_angle_deg=RIG_DEG).simulate(
                fresh_train, np.array([1.45])
            )
            got[(rest_s, f)] = float(after.force_n[0]) / float(fresh.force_n[0])
    return got


def test_low_frequency_force_loss_outlasts_the_metabolites() -> None:
    """Long-lasting low-frequency force loss (Edwards et al. 1977; Jones
    1996; Allen et al. 2008: less Ca released per action potential, which
    costs the partly saturated 20 Hz tetanus more than the 50 Hz one, and
    heals over hours to a day). After the 3-minute test, with the
    metabolites back: 20 Hz 0.83 and 50 Hz 0.93 of fresh at 1 h, 0.88 and
    0.96 at 4 h, 0.99 and 1.00 at 24 h. The metabolic part alone has no such
    frequency signature (it is back at 1 h)."""
    h = 3600.0
    whole = after_the_3_minute_test(ISSUE26, (h, 4 * h, 24 * h), (20.0, 50.0))
    at_1h = {f: whole[(h, f)] for f in (20.0, 50.0)}
    assert at_1h[20.0] < 0.88
    assert 1 - at_1h[20.0] > 2 * (1 - at_1h[50.0]), "low frequencies lose more"
    at_4h = {f: whole[(4 * h, f)] for f in (20.0, 50.0)}
    assert at_1h[20.0] < at_4h[20.0] < 0.92 and at_4h[20.0] / at_4h[50.0] < 0.95
    assert whole[(24 * h, 20.0)] > 0.97, "healed within a day"
    metabolic = after_the_3_minute_test(METABOLIC_ONLY, (h,), (20.0, 50.0))
    assert all(v > 0.97 for v in metabolic.values())
