"""The forecast of standing time left (control/standing_forecast.py) on a
simulated stand in simulated time (20 Hz periods, no clock), where the true
end is known: the muscle is the controller's model law (or the same law
fatiguing slower), the knee's holding force is the one the controller was
set up with, and the stand ends when the force at the ceiling falls below
it. The error is the forecast 30 s before that end against the 30 s that
were left (what ``fes evaluate`` reports as ``forecast_error_pct``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from control.controller_notices import NoticeKind
from control.intensity import Strategy
from control.muscle_model import FatigueModel, MuscleModel, RecruitmentCurve, WholeMuscleFatigue
from control.standing import NominalLeg, SensorFrame, StandingController, StandingSettings
from control.standing_forecast import (
    ForecastSettings,
    StandingForecast,
    forecast,
    seconds_at_ceiling,
    seconds_to_need,
    weighted_quantile,
)

CURVE = RecruitmentCurve(30.0, 0.02, 110.0, 450.0)
MODEL = MuscleModel(CURVE, FatigueModel(60.0, 0.2, 300.0))
NOMINAL = NominalLeg(70.0, 0.3, 0.45, 0.05, 5.0)
CEILING_MA = 140.0
PERIOD_S = 0.05
LEAD_S = 30.0
EVAL_DIR = Path(__file__).resolve().parent.parent / "configs" / "evaluations"
# The stop-32 forecast: the lower quartile of a flat log grid 0.7-12.
STOP_32 = ForecastSettings(
    kappa_max=12.0, kappa_points=20, prior_ln_sd=math.inf, quantile=0.25, band=None
)


@dataclass(frozen=True)
class Stand:
    end_s: float  # the force at the ceiling fell below the holding force
    told: list[tuple[float, float]]  # (t, seconds_left) once a second
    warned_s: float | None  # the first sit_down_soon

    def at(self, t_s: float) -> float:
        return [left for t, left in self.told if t <= t_s][-1]

    def error_pct(self) -> float:
        left = min(self.at(self.end_s - LEAD_S), self.end_s + 1.0)
        return 100.0 * abs(left - LEAD_S) / LEAD_S


def stand(
    kappa: float,
    strategy: Strategy,
    sensors: list[str],
    seed: int = 3,
    settings: ForecastSettings | None = None,
) -> Stand:
    """The model's muscle with its fatigue time constant x ``kappa``, a
    first-order activation, a force transducer 5 % of the holding force
    noisy (if ``sensors`` has it)."""
    rng = np.random.default_rng(seed)
    law = replace(MODEL.fatigue, tau_fatigue_s=MODEL.fatigue.tau_fatigue_s * kappa)
    ctrl = StandingController(
        MODEL,
        NOMINAL,
        CEILING_MA,
        strategy,
        sensors,
        StandingSettings(margin=0.3, forecast=settings or ForecastSettings()),
    )
    need_n = ctrl.holding_n
    phi, recruited, force_n = 1.0, 0.0, None
    told: list[tuple[float, float]] = []
    ctrl.begin(0.0)
    for k in range(round(600 / PERIOD_S)):
        t = k * PERIOD_S
        reading = None if force_n is None else force_n + 0.05 * need_n * rng.standard_normal()
        out = ctrl.step(t, SensorFrame(force_n=reading))
        if k % round(1 / PERIOD_S) == 0:
            told.append((t, out.seconds_left))
        recruited += (1 - math.exp(-PERIOD_S / 0.1)) * (CURVE.fraction(out.current_ma) - recruited)
        phi = law.step(phi, PERIOD_S, recruited)
        force_n = CURVE.max_force_n * recruited * phi
        if t > 2.0 and CURVE.max_force_n * CURVE.fraction(CEILING_MA) * phi < need_n:
            warned = [n.t_s for n in ctrl.notices if n.kind is NoticeKind.SIT_DOWN_SOON]
            return Stand(t, told, warned[0] if warned else None)
    raise AssertionError("the stand did not end in 600 s")


@pytest.mark.parametrize(
    ("strategy", "sensors", "bound_pct"),
    [
        # Measured 0.1 % and 2.1 % (seed 3): the bound leaves room for the
        # 1 s forecast grain and the transducer's noise, not more.
        ("feedforward", [], 5.0),
        ("feedforward_feedback", ["force"], 10.0),
    ],
)
def test_the_forecast_is_right_when_the_model_is(
    strategy: Strategy, sensors: list[str], bound_pct: float
) -> None:
    """The muscle is the model: 30 s before the end the forecast is within
    the bound of the 30 s left, and it runs down with the clock."""
    s = stand(1.0, strategy, sensors)
    assert s.end_s > 60.0  # a stand long enough to judge
    assert s.error_pct() <= bound_pct, (s.end_s, s.at(s.end_s - LEAD_S))
    early, late = s.at(s.end_s - 50.0), s.at(s.end_s - 10.0)
    assert early - late == pytest.approx(40.0, abs=4.0)


def test_a_force_transducer_corrects_a_muscle_that_tires_slower_than_the_model() -> None:
    """The muscle fatigues 3 x slower than the model (the end 240 s, not
    74 s): the capacity estimator's correction, two-sided on a transducer,
    carries the forecast to within 20 % 30 s before the end (measured 8.9 %,
    seed 3)."""
    s = stand(3.0, "feedforward_feedback", ["force"])
    assert s.end_s > 200.0
    assert s.error_pct() <= 20.0, (s.end_s, s.at(s.end_s - LEAD_S))


def test_standing_on_after_the_models_end_is_evidence_of_slower_fatigue() -> None:
    """No force reading, the muscle 2 x slower than the model: past the
    model's own end (74 s) the forecast is not 0 s while the patient still
    stands, because the slower rates are not ruled out. It is not accurate
    there (211 % at 30 s before the end, seed 3, 181 % with the stop-32
    quartile: survival bounds the rate only from below; docs/controllers.md):
    the test holds only the property."""
    model_end = stand(1.0, "feedforward", []).end_s
    s = stand(2.0, "feedforward", [])
    assert s.end_s > model_end + 40.0
    standing_on = [left for t, left in s.told if model_end + 5.0 <= t <= s.end_s - 5.0]
    assert standing_on and min(standing_on) > 0.0


def test_the_closed_form_at_the_ceiling_agrees_with_the_stepped_forecast() -> None:
    """The slower rates are forecast in closed form (the muscle at the
    ceiling); the stepped forecast of the same state agrees within its 2 s
    step, and neither changes the state it is given."""
    r_max = CURVE.fraction(CEILING_MA)
    state = WholeMuscleFatigue(MODEL.fatigue, 0.9)
    need_n = 0.5 * CURVE.max_force_n * r_max
    stepped = seconds_to_need(MODEL, state, need_n, 10 * need_n, CEILING_MA)
    closed = seconds_at_ceiling(state, r_max, need_n / CURVE.max_force_n)
    assert 20.0 < closed < 200.0
    assert closed == pytest.approx(stepped, abs=2.0)
    assert state.phi == 0.9
    band = forecast(MODEL, state, need_n, 10 * need_n, CEILING_MA)
    assert band.low_s < band.seconds_left < band.high_s


def test_the_slower_rates_answer_when_the_model_says_the_need_is_lost() -> None:
    """The model's own state can no longer give the need, a second at the
    ceiling has passed: the answer is the prior-weighted median of the
    slower rates that can, inside its band."""
    r_max = CURVE.fraction(CEILING_MA)
    f = StandingForecast(MODEL)
    f.observe(1.0, r_max)
    lost = WholeMuscleFatigue(MODEL.fatigue, 0.3)
    need_n = 0.5 * CURVE.max_force_n * r_max
    out = f.forecast(MODEL, lost, need_n, need_n, CEILING_MA)
    assert seconds_to_need(MODEL, lost, need_n, need_n, CEILING_MA) == 0.0
    assert 0.0 < out.low_s <= out.seconds_left <= out.high_s


def test_with_nothing_ruled_out_the_answer_is_the_priors_median() -> None:
    """Every rate of the grid can still give the need: the posterior is the
    prior, and the answer is the grid's rate at the prior's median
    (exp 0.51 = 1.67), inside its 10-90 % band."""
    s = ForecastSettings()
    r_max = CURVE.fraction(CEILING_MA)
    f = StandingForecast(MODEL, s)
    f.observe(1.0, r_max)
    need_n = 0.3 * CURVE.max_force_n * r_max  # the model itself: lost at phi 0.29
    lost = WholeMuscleFatigue(MODEL.fatigue, 0.28)
    out = f.forecast(MODEL, lost, need_n, need_n, CEILING_MA)
    cumulative = np.cumsum([math.exp(-0.5 * ((math.log(k) - 0.51) / 0.70) ** 2) for k in f.kappas])
    median_kappa = f.kappas[int(np.searchsorted(cumulative, 0.5 * cumulative[-1], side="right"))]
    assert 1.5 < median_kappa < 1.9
    law = replace(MODEL.fatigue, tau_fatigue_s=MODEL.fatigue.tau_fatigue_s * median_kappa)
    at_median = WholeMuscleFatigue(law)
    at_median.step(1.0, r_max)
    assert out.source == "survival"
    assert out.seconds_left == pytest.approx(
        seconds_at_ceiling(at_median, r_max, need_n / CURVE.max_force_n)
    )
    assert out.low_s < out.seconds_left < out.high_s


def test_the_weighted_quantile_is_the_first_value_that_reaches_it() -> None:
    """On equal weights it is the stop-32 forecast's ``sorted[int(q * n)]``."""
    values = [(1.0, 1.0), (2.0, 1.0), (3.0, 2.0)]
    assert weighted_quantile(values, 0.2) == 1.0
    assert weighted_quantile(values, 0.25) == 2.0
    assert weighted_quantile(values, 0.5) == 3.0
    assert weighted_quantile(values, 1.0) == 3.0
    equal = [(float(x), 1.0) for x in range(20)]
    assert [weighted_quantile(equal, q) for q in (0.0, 0.25, 0.5, 0.99)] == [0.0, 5.0, 10.0, 19.0]


@pytest.mark.parametrize(
    ("kappa", "bound_pct"),
    [
        # The muscle 1.16 x slower than the model (the prior's 30th
        # percentile): the model's own forecast answers, 36.7 % (seed 3).
        (1.16, 40.0),
        # 1.67 x (the prior's median): the survival part answers, 142 %:
        # on the model's own law the stand ends the moment the capacity
        # crosses the need, earlier than the plant's stands it was fitted on
        # (their arms and passive lock carry on past it), so it answers long.
        (1.67, 150.0),
    ],
)
def test_a_muscle_slower_than_the_model_is_forecast_within_the_measured_bound(
    kappa: float, bound_pct: float
) -> None:
    """No force reading (the wearable case): 30 s before the known end the
    error is within the stated bound, and the answer is never 0 s while the
    patient stands on."""
    s = stand(kappa, "feedforward", [])
    assert s.error_pct() <= bound_pct, (s.end_s, s.at(s.end_s - LEAD_S))
    assert min(left for t, left in s.told if 3.0 <= t <= s.end_s - 5.0) > 0.0


@pytest.mark.parametrize("kappa", [0.68, 1.67, 2.4])
def test_the_warning_is_never_later_than_the_stop_32_forecasts(kappa: float) -> None:
    """The sit-down warning, on muscles at the prior's 10th, 50th
    and 70th percentiles: with the fitted prior it comes no later than with the
    stop-32 forecast (both warn before the end)."""
    new = stand(kappa, "feedforward", [])
    old = stand(kappa, "feedforward", [], settings=STOP_32)
    assert new.end_s == old.end_s  # the forecast never changes the currents
    assert new.warned_s is not None and old.warned_s is not None
    assert new.warned_s <= old.warned_s < new.end_s
