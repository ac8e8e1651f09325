"""``fes evaluate``'s stand through the product (issue 26, item 2): the
virtual device whose patient is the evaluation's standing rig, the
product's host loop and stance control on simulated time
(stimulator/evaluate/evaluation_loop.py), scored like the evaluation's own harness."""

from __future__ import annotations

from typing import Any

import pytest

from control.intensity import STRATEGIES
from control.stance_control import BenchTruth, ControlledQuad, StanceControl
from stimulator.evaluate import evaluation as E
from stimulator.evaluate.evaluation_baselines import BASELINES, EvalStrategy
from stimulator.evaluate.evaluation_config import EvaluationScenario
from stimulator.evaluate.evaluation_loop import run_stand_loop
from tests.test_evaluation import small

pytestmark = pytest.mark.sim_time
DURATION_S = 10.0


def scenario(**update: Any) -> EvaluationScenario:
    data: dict[str, Any] = {
        "population": {"size": 1, "seed": 5},
        "duration_s": DURATION_S,
        "random_disturbances": None,
        "sensor": [{"kind": "knee_angle", "noise_sd_pct": 1, "delay_ms": 20}],
    }
    data.update(update)
    return small(**data)


@pytest.fixture(scope="module")
def calibrated() -> tuple[EvaluationScenario, Any, E.Calibration]:
    sc = scenario()
    bench = E.open_standing_bench(sc)
    return sc, bench, E.calibrate(sc, bench, 0)


def test_the_programmes_ceiling_stands_the_patient_as_the_harness_does(
    calibrated: tuple[EvaluationScenario, Any, E.Calibration],
) -> None:
    """open_loop_max is the programme's stance level at the ceiling: the
    device delivers it to the rig's quadriceps, and the stand scores as the
    harness's (the stand-up ramp is the programme's, so the charge is a
    little lower)."""
    sc, bench, cal = calibrated
    old = E.run_stand(sc, bench, cal, "open_loop_max", 0)
    new = run_stand_loop(sc, bench, cal, "open_loop_max", 0, trace=True)
    assert new.censored and old.censored
    assert abs(new.standing_time_s - DURATION_S) < 0.1, new.standing_time_s
    assert new.trace is not None
    late = [c for t, c in zip(new.trace.t_s, new.trace.current_ma, strict=True) if t > 3.0]
    assert late and all(c == (sc.stimulation.ceiling_ma,) * 2 for c in late), late[:5]
    assert 0.8 * old.charge_mc < new.charge_mc <= old.charge_mc


def test_the_controller_stands_the_patient_in_the_loop_on_the_goniometer(
    calibrated: tuple[EvaluationScenario, Any, E.Calibration],
) -> None:
    """feedforward_feedback in STANCE: the controller's current, behind the
    supervisor and through the device, reaches the rig's quadriceps; it is
    below the ceiling and the knee holds; the goniometer's readings reach
    the loop (no fallback to the programme's level)."""
    sc, bench, cal = calibrated
    new = run_stand_loop(sc, bench, cal, "feedforward_feedback", 0, trace=True)
    assert not new.buckled, new.events
    assert new.trace is not None
    standing = [c for t, c in zip(new.trace.t_s, new.trace.current_ma, strict=True) if t > 4.0]
    assert standing
    assert all(30.0 < c < sc.stimulation.ceiling_ma for pair in standing for c in pair), standing
    assert not any("reading for" in text for _t, text in new.events), new.events
    assert new.rms_error_pct is not None and new.rms_error_pct < 60.0


def test_a_lost_goniometer_falls_back_to_the_programme_level_in_the_loop(
    calibrated: tuple[EvaluationScenario, Any, E.Calibration],
) -> None:
    """Without knee readings the loop's stance control notices (the sensor
    input is the loop's, not the harness's): the programme's level again."""
    _sc, bench, cal = calibrated
    lost = scenario(
        sensor=[
            {
                "kind": "knee_angle",
                "noise_sd_pct": 1,
                "delay_ms": 20,
                "dropouts": [{"t_s": 0.0, "duration_s": DURATION_S - 0.5}],
            }
        ]
    )
    new = run_stand_loop(lost, bench, cal, "feedforward_feedback", 0)
    assert any("no knee_angle reading" in text for _t, text in new.events), new.events


@pytest.mark.parametrize("strategy", ["open_loop_max", "feedforward_feedback"])
def test_the_clocks_idle_jumps_give_the_stand_of_fixed_steps(
    calibrated: tuple[EvaluationScenario, Any, E.Calibration], strategy: EvalStrategy
) -> None:
    """The evaluation's clock jumps to the next thing due (idle_step_s, the
    default) instead of stepping every 0.5 ms: the stand is the same. The
    device's pulses, status and the loop's ticks come at the same times;
    what may move is a frame's handling by under a step, so the controller's
    currents (and the charge) may differ in the last digits."""
    sc, bench, cal = calibrated
    short = sc.model_copy(update={"duration_s": 5.0})
    fixed = run_stand_loop(short, bench, cal, strategy, 0, idle_step_s=None)
    jumps = run_stand_loop(short, bench, cal, strategy, 0)
    assert jumps.standing_time_s == fixed.standing_time_s
    assert (jumps.censored, jumps.buckled) == (fixed.censored, fixed.buckled)
    assert jumps.charge_mc == pytest.approx(fixed.charge_mc, rel=1e-3)
    if fixed.rms_error_pct is None:
        assert jumps.rms_error_pct is None
    else:
        assert jumps.rms_error_pct == pytest.approx(fixed.rms_error_pct, abs=0.5)


# Every strategy the harness runs (the controllers' and the yardsticks').
EVERY_STRATEGY: tuple[EvalStrategy, ...] = (*STRATEGIES, *BASELINES)
PARITY_S = 30.0
# The loop's stand differs from the harness's in its stand-up (the
# programme's ramp, not the ceiling at once), in the supervisor and the
# device's slew between a command and the muscle, and in a reading arriving
# a loop tick later; where a knee goes is sensitive to all three near a
# buckle (measured at 40 s: within 1 s but open_loop_constant's weaker
# patient, 13.2 s on the harness, 15.9 s on the loop): within 2 s + 10 %.
PARITY_TOLERANCE_S, PARITY_TOLERANCE = 2.0, 0.10


@pytest.fixture(scope="module")
def two_patients() -> tuple[EvaluationScenario, Any, list[E.Calibration]]:
    """Two patients carrying nearly all their weight (walker share 0.05):
    one buckles within the 30 s on most strategies, one stands through them;
    the holding test for the clinician's policy."""
    sc = scenario(
        population={"size": 2, "seed": 5},
        duration_s=PARITY_S,
        calibration={"holding_test": True},
        standing={"margin": 0.3, "leg": {"walker_share": 0.05}},
    )
    bench = E.open_standing_bench(sc)
    return sc, bench, [E.calibrate(sc, bench, i) for i in range(2)]


@pytest.mark.parametrize("strategy", EVERY_STRATEGY)
def test_the_loop_path_stands_each_strategy_as_the_harness_does(
    two_patients: tuple[EvaluationScenario, Any, list[E.Calibration]], strategy: EvalStrategy
) -> None:
    """One controller code path (issue 26, item 2): every strategy of the
    harness, the yardsticks included, stands through the product's loop,
    as long as on the harness within the stated tolerance."""
    sc, bench, cals = two_patients
    for i, cal in enumerate(cals):
        old = E.run_stand(sc, bench, cal, strategy, i)
        new = run_stand_loop(sc, bench, cal, strategy, i)
        tolerance = PARITY_TOLERANCE_S + PARITY_TOLERANCE * old.standing_time_s
        assert abs(new.standing_time_s - old.standing_time_s) <= tolerance, (
            i,
            old.standing_time_s,
            new.standing_time_s,
            new.events[:6],
        )


def test_the_bench_truth_reaches_a_truth_sink_and_no_controller(
    calibrated: tuple[EvaluationScenario, Any, E.Calibration],
) -> None:
    """The oracle's truth is a bench-only reading: the stance control hands
    it to the quadriceps' truth sink; a controlled quadriceps without one
    (every controller's) gets nothing of it, in its frame or otherwise."""
    sc, bench, cal = calibrated
    ctrls = E.controllers_for(sc, cal, "feedforward_feedback", bench.leg_geometry(), 0)
    seen: list[object] = []
    quads = [
        ControlledQuad(1, "l", ctrls[0], truth_sink=seen.append),
        ControlledQuad(2, "r", ctrls[1]),
    ]
    stance = StanceControl(quads, "feedforward_feedback")
    marker = object()
    BenchTruth(1, marker).deliver(stance, 0.0)
    BenchTruth(2, marker).deliver(stance, 0.0)
    assert seen == [marker]
    assert all(q.last_reading_s is None for q in quads), "no sensor reading"
