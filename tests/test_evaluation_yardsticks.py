"""Issue 26: an honest yardstick for the standing controller. The oracle
(truth-seeing, stimulator/evaluate/evaluation_baselines.py) is never below
open_loop_max; the clinic's fixed and rule-of-thumb policies run beside it;
a run still standing at the end is censored (survival statistics), and a
patient the calibration refuses is a failure of every strategy, not a
patient dropped from the statistics."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import pytest

import stimulator.evaluate.evaluation as E
import stimulator.evaluate.evaluation_baselines as B
from control.calibration import CalibrationError
from control.muscle_model import RecruitmentCurve
from control.standing import SensorFrame
from hal.config_loader import ConfigError, load_model
from hal.configs import CONFIGS_DIR
from stimulator.evaluate.evaluation_config import EvaluationScenario
from tests.test_evaluation import small

WEARABLE = CONFIGS_DIR / "evaluations" / "wearable-giat.yaml"
# The wearable populations' patients whom the oracle stood closest to
# open_loop_max (the per-patient rows of bench/evaluation_population.py
# --only wearable's three needs, all 30 x 400 s; those still standing at
# 400 s on both left out), by walker share: the heavier need's patient 4
# stood 0.99 x open_loop_max before the oracle left a leg near its capacity
# at the ceiling (4 and 12 are held there now, 14 is its closest rationed
# patient: 1.10), the headline's 12 and 14 (1.06 each) and the lighter
# need's 12 and 16 (1.15, 1.20).
CLOSEST: dict[float, tuple[int, ...]] = {0.3: (4, 12, 14), 0.4: (12, 14), 0.5: (12, 16)}


@dataclass
class Truth:
    """One leg's truth after a pulse, as the rig reports it (the fields the
    oracle reads)."""

    force_n: float
    knee_deg: float
    holding_n: float


def test_the_oracle_is_never_below_open_loop_max() -> None:
    sc = small(
        population={"size": 6, "seed": 31},
        duration_s=150,
        strategies=["open_loop_max", "oracle", "open_loop_80pct"],
        sensor=[{"kind": "knee_angle", "noise_sd_pct": 1}],
    )
    summary, _ = E.evaluate(sc, workers=1)
    rows = summary["results"]
    by = {(r["patient"], r["strategy"]): r for r in rows}
    for p in range(6):
        oracle, ceiling = by[(p, "oracle")], by[(p, "open_loop_max")]
        assert oracle["standing_time_s"] >= ceiling["standing_time_s"], (p, oracle, ceiling)
        assert by[(p, "open_loop_80pct")]["charge_mc"] < ceiling["charge_mc"]
    # It tracks the true need closely (5 % above it) until the ceiling runs out.
    assert summary["summary"]["oracle"]["rms_error_pct"]["median"] < 5.0


@pytest.mark.parametrize(
    ("walker_share", "index"), [(w, i) for w, ids in CLOSEST.items() for i in ids]
)
def test_the_oracle_is_never_below_open_loop_max_on_the_wearable_populations_closest(
    walker_share: float, index: int
) -> None:
    """The whole stand (400 s, or until a knee buckles) of the patients
    nearest to failing the yardstick's promise, on the wearable scenario's
    three needs."""
    data = load_model(EvaluationScenario, WEARABLE).model_dump()
    data["standing"]["leg"]["walker_share"] = walker_share
    data["strategies"] = ["open_loop_max", "oracle"]
    result = E.evaluate_patient(EvaluationScenario.model_validate(data), index)
    by = {r.strategy: r for r in result.results}
    oracle, ceiling = by["oracle"], by["open_loop_max"]
    assert oracle.standing_time_s >= ceiling.standing_time_s, (oracle.events[:4], ceiling)


def test_the_oracle_holds_the_ceiling_for_a_leg_near_its_capacity() -> None:
    """No room to ration: a leg whose need (with the oracle's margin) is
    ORACLE_RATION_BELOW of its true force at the ceiling or more, once that
    force stops rising at the stand-up, gets the ceiling throughout, as
    open_loop_max; while it rises, the ceiling too."""
    curve = RecruitmentCurve(10.0, 0.05, 60.0, 300.0)
    oracle = B.Oracle(curve, 220.0, 0.05)
    oracle.begin(0.0)
    frame = SensorFrame()
    oracle.observe(Truth(force_n=150.0, knee_deg=0.0, holding_n=190.0))
    assert oracle.step(0.05, frame).current_ma == 220.0, "standing up: the ceiling"
    near = 0.81 * 300.0 / (1.0 + B.ORACLE_MARGIN)
    for k in range(40):
        oracle.observe(Truth(force_n=300.0, knee_deg=0.0, holding_n=near))
        assert oracle.step(0.1 + 0.05 * k, frame).current_ma == 220.0
    assert any("no room to ration" in text for _t, text in oracle.events)
    # With room, it rations (and falls no faster than the device lets it).
    roomy = B.Oracle(curve, 220.0, 0.05)
    roomy.begin(0.0)
    levels = []
    for k in range(40):
        roomy.observe(Truth(force_n=300.0, knee_deg=0.0, holding_n=100.0))
        levels.append(roomy.step(0.05 * k, frame).current_ma)
    assert levels[-1] < 150.0
    steps = [a - b for a, b in itertools.pairwise(levels)]
    assert max(steps) <= 220.0 / B.SIT_DOWN_S * 0.05 + 1e-9


def test_the_oracle_steps_once_per_truth() -> None:
    """A caller that steps faster than the pulses (the product's loop) gets
    the law's step once per pulse's truth, held in between."""
    curve = RecruitmentCurve(10.0, 0.05, 60.0, 300.0)
    oracle = B.Oracle(curve, 220.0, 0.05)
    oracle.begin(0.0)
    frame = SensorFrame()
    for k in range(2):  # the force's rise, then its peak: the decision
        oracle.observe(Truth(force_n=300.0, knee_deg=0.0, holding_n=100.0))
        first = oracle.step(0.05 * k, frame).current_ma
    assert first < 220.0
    assert oracle.step(0.06, frame).current_ma == first, "no new truth: held"


def test_a_run_still_standing_at_the_end_is_censored() -> None:
    sc = small(duration_s=12, strategies=["open_loop_max", "oracle"], random_disturbances=None)
    summary, _ = E.evaluate(sc, workers=1)
    assert all(r["censored"] and not r["buckled"] for r in summary["results"])
    assert summary["summary"]["oracle"]["censored"] == 2
    assert summary["summary"]["oracle"]["km_median_s"] is None, "half never fell"


def test_the_kaplan_meier_median() -> None:
    assert E.km_median([(10.0, True), (20.0, True), (30.0, True)]) == 20.0
    # Two still standing at 50 s: the events at 10 and 40 s leave S = 0.5 at 40 s.
    assert E.km_median([(10.0, True), (40.0, True), (50.0, False), (50.0, False)]) == 40.0
    assert E.km_median([(10.0, True), (50.0, False), (50.0, False)]) is None
    assert E.km_median([]) is None


def test_a_refused_calibration_is_a_failure_of_every_strategy(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def refuse(*_args: object) -> E.Calibration:
        raise CalibrationError("the fatigue fit does not converge")

    monkeypatch.setattr(E, "calibrate", refuse)
    sc = small(strategies=["open_loop_max", "feedforward_feedback"])
    summary, patients = E.evaluate(sc, workers=1)
    assert all(p.refused for p in patients)
    rows = summary["results"]
    assert len(rows) == 4 and all(r["refused"] and r["standing_time_s"] == 0.0 for r in rows)
    assert summary["summary"]["feedforward_feedback"]["refused"] == 2
    assert summary["summary"]["feedforward_feedback"]["standing_time_s"]["n"] == 2


def test_the_clinician_policy_needs_the_holding_test() -> None:
    with pytest.raises((ConfigError, ValueError), match="holding test"):
        small(strategies=["clinician"])
    sc = small(
        strategies=["clinician"],
        calibration={"holding_test": True},
        population={"size": 1, "seed": 5},
        duration_s=45,
    )
    summary, patients = E.evaluate(sc, workers=1)
    held = patients[0].calibration["holding"]["held_ma"]  # type: ignore[index]
    trace = summary["results"][0]
    assert trace["strategy"] == "clinician" and trace["standing_time_s"] > 0
    assert held > 0


def test_the_forecast_error_is_measured_30_s_before_the_end() -> None:
    forecasts = [(float(t), 60.0 - t) for t in range(0, 60)]  # a perfect forecast
    assert E.forecast_error_pct(forecasts, 60.0) == pytest.approx(0.0)
    late = [(float(t), 2 * (60.0 - t)) for t in range(0, 60)]  # twice what was left
    assert E.forecast_error_pct(late, 60.0) == pytest.approx(100.0)
    assert E.forecast_error_pct(forecasts, 20.0) is None, "not 30 s long"
    assert E.forecast_error_pct([(0.0, None)], 45.0) is None, "no forecast"
