"""Issue 15: ``fes evaluate`` on virtual patient populations: the scenario
keys are validated (file, field, value, range), calibration runs on the
calibration-day muscle, results and summaries carry what the issue lists,
and runs are deterministic whether in one process or two."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
import yaml

from hal.config_loader import ConfigError, load_model
from sim.population import DRIFTING
from stimulator.evaluate import evaluation as E
from stimulator.evaluate.evaluation_config import (
    DRIFTING_TRAITS,
    TRAINING_POPULATION_SEED,
    EvaluationScenario,
)
from tests.waiting import eventually

EVAL_DIR = Path(__file__).resolve().parent.parent / "configs" / "evaluations"


def small(**update: Any) -> EvaluationScenario:
    data: dict[str, Any] = {
        "schema_version": 2,
        "kind": "evaluation_scenario",
        "name": "small",
        "plant": "giat",
        "population": {"size": 2, "seed": 5},
        "drift_pct": 10,
        "duration_s": 40,
        "standing": {"margin": 0.3, "leg": {"walker_share": 0.4}},
        "random_disturbances": {"every_s": 10},
        "mismatch": {"pct": {"max_force_n": 10, "threshold_ma": 10}},
        "strategies": ["open_loop_max", "feedforward_feedback"],
        "sensor": [
            {"kind": "force", "noise_sd_pct": 10},
            {"kind": "knee_angle", "noise_sd_pct": 3},
        ],
    }
    data.update(update)
    return EvaluationScenario.model_validate(data)


def test_the_drifting_traits_are_the_populations() -> None:
    assert tuple(DRIFTING_TRAITS) == tuple(DRIFTING)


def test_shipped_scenarios_load_and_the_evaluation_is_not_the_training_population() -> None:
    ev = load_model(EvaluationScenario, EVAL_DIR / "population-giat.yaml")
    train = load_model(EvaluationScenario, EVAL_DIR / "population-train.yaml")
    assert ev.population.size >= 30 and ev.purpose == "evaluation"
    assert train.population.seed == TRAINING_POPULATION_SEED and train.purpose == "training"
    assert ev.population.seed != train.population.seed
    # the same conditions otherwise: gains trained for what they are graded on
    skip = {"name", "population", "purpose"}
    assert {k: v for k, v in ev.model_dump().items() if k not in skip} == {
        k: v for k, v in train.model_dump().items() if k not in skip
    }
    for path in EVAL_DIR.glob("*.yaml"):
        load_model(EvaluationScenario, path)


def test_the_wearable_training_population_differs_only_in_name_population_and_purpose() -> None:
    """The knee probe's settings and the forecast's prior are chosen on
    wearable-train.yaml: the conditions of wearable-giat.yaml (sensors,
    handle loads, probe settings) on the training patients."""
    ev = load_model(EvaluationScenario, EVAL_DIR / "wearable-giat.yaml")
    train = load_model(EvaluationScenario, EVAL_DIR / "wearable-train.yaml")
    assert train.population.seed == TRAINING_POPULATION_SEED and train.purpose == "training"
    assert ev.population.seed != train.population.seed and ev.purpose == "evaluation"
    skip = {"name", "population", "purpose"}
    assert {k: v for k, v in ev.model_dump().items() if k not in skip} == {
        k: v for k, v in train.model_dump().items() if k not in skip
    }
    assert {s.kind for s in ev.sensors} == {"emg", "knee_angle", "handle_load"}
    # The probe is built and tested (tests/test_standing_probe.py) but off:
    # on the training patients it cost the worst patient half his stand.
    assert ev.controller.knee_probe is False


BAD = [
    ({"schema_version": 1}, "schema_version", "1"),
    ({"population": {"size": 0, "seed": 1}}, "population.size", "0"),
    ({"population": {"size": 5, "seed": TRAINING_POPULATION_SEED}}, "training population", ""),
    ({"drift_pct": 80}, "drift_pct", "80"),
    ({"controller": {"probe_rate_per_s": 0.5}}, "probe_rate_per_s", "0.5"),
    ({"drift_pct": {"bogus": 5}}, "drift_pct.bogus", "drifting trait"),
    ({"sensor": {"kind": "sonar"}}, "sensor", "sonar"),
    ({"sensor": {"kind": "force", "noise_sd_pct": 150}}, "noise_sd_pct", "150"),
    ({"sensor": {"kind": "force", "delay_ms": -5}}, "delay_ms", "-5"),
    ({"sensor": [{"kind": "force"}, {"kind": "force"}]}, "each kind at most once", ""),
    ({"mismatch": {"pct": {"threshold_ma": 80}}}, "mismatch.pct.threshold_ma", "80"),
    ({"mismatch": {"pct": {"bogus": 5}}}, "mismatch.pct.bogus", ""),
    ({"mismatch": [0.2]}, "mismatch", ""),
    ({"disturbances": [{"t_s": 10, "duration_s": 2}]}, "left_share, walker_share", ""),
    ({"disturbances": [{"t_s": 390, "duration_s": 20, "left_share": 0.6}]}, "past duration_s", ""),
    ({"random_disturbances": {"duration_s": [5, 2]}}, "duration_s", "5"),
    ({"trace_patient": 40}, "trace_patient 40", ""),
    ({"plant": "ding", "drift_pct": 10}, "Ding plant", ""),
    ({"controller": {"knee_kp_per_deg": 3}}, "controller.knee_kp_per_deg", "3"),
    ({"strategies": ["pid_magic"]}, "strategies", "pid_magic"),
    (
        {"calibration": {"holding_test": True}, "sensor": {"kind": "force"}},
        "holding_test needs a knee_angle sensor",
        "force",
    ),
    ({"calibration": {"holding_start_ma": 300}}, "holding_start_ma 300", "ceiling"),
    ({"calibration": {"holding_test": "maybe"}}, "calibration.holding_test", "maybe"),
]


@pytest.mark.parametrize(("patch", "field", "value"), BAD)
def test_bad_scenarios_are_refused_naming_file_field_and_value(
    tmp_path: Path, patch: dict[str, Any], field: str, value: str
) -> None:
    data = yaml.safe_load((EVAL_DIR / "population-giat.yaml").read_text())
    data.update(patch)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        load_model(EvaluationScenario, path)
    text = str(err.value)
    assert str(path) in text and field in text and value in text, text


def test_calibration_is_on_the_calibration_day_muscle() -> None:
    """30 % drift in the threshold: the clinic's fit finds the calibration
    day's threshold, not the use day's (which the stand then meets)."""
    sc = small(drift_pct={"threshold_ma": 30})
    bench = E.open_standing_bench(sc)
    cal = E.calibrate(sc, bench, 0)
    cal_th = bench.calibration_muscle(0, 0).plant.params.recruitment.threshold_ma  # type: ignore[attr-defined]
    use_th = cal_th * bench.describe(0)["drift"]["threshold_ma"]
    assert cal.model.recruitment.threshold_ma == pytest.approx(cal_th, abs=4.0)
    assert abs(cal.model.recruitment.threshold_ma - use_th) > 6.0


def test_per_parameter_mismatch_moves_each_parameter_by_its_own_amount() -> None:
    sc = small(mismatch={"pct": {"max_force_n": 10, "tau_fatigue_s": 20}, "signs": "given"})
    factors = E.mismatch_factors(sc, 0)
    assert factors == {"max_force_n": pytest.approx(1.1), "tau_fatigue_s": pytest.approx(1.2)}
    random = small(mismatch={"pct": {"max_force_n": 10}, "signs": "random"})
    signs = {round(E.mismatch_factors(random, i)["max_force_n"], 9) for i in range(12)}
    assert signs == {0.9, 1.1}  # both directions across patients


@pytest.fixture(scope="module")
def result() -> tuple[dict[str, Any], list[E.PatientResult]]:
    return E.evaluate(small(), workers=1)


def test_rows_and_summary_carry_what_the_issue_asks(result) -> None:  # type: ignore[no-untyped-def]
    summary, _patients = result
    rows = summary["results"]
    assert len(rows) == 2 * 2
    for r in rows:
        for key in ("patient", "strategy", "standing_time_s", "rms_error_pct", "charge_mc",
                    "ratio_to_open_loop_max", "need_error_pct", "charge_per_min_mc"):  # fmt: skip
            assert key in r
        assert r["rms_error_pct"] is not None  # saturation included: open loop too
    reference = [r for r in rows if r["strategy"] == "open_loop_max"]
    assert reference and all(r["ratio_to_open_loop_max"] == 1.0 for r in reference)
    s = summary["summary"]["feedforward_feedback"]
    for metric in ("standing_time_s", "rms_error_pct", "charge_mc", "ratio_to_open_loop_max"):
        assert set(s[metric]) >= {"median", "p10", "worst"}
    assert s["standing_time_s"]["worst"] <= s["standing_time_s"]["median"]
    assert s["rms_error_pct"]["worst"] >= s["rms_error_pct"]["median"]


def test_two_processes_give_the_same_numbers(result) -> None:  # type: ignore[no-untyped-def]
    summary, _ = result
    again, _ = E.evaluate(small(), workers=2)
    assert again["results"] == summary["results"]


def test_fes_evaluate_writes_json_plot_and_progress(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from stimulator.commands.cli import main

    path = tmp_path / "sc.yaml"
    path.write_text(yaml.safe_dump(small(duration_s=20).model_dump(mode="json")))
    out = tmp_path / "r.json"
    assert main(["evaluate", str(path), "--out", str(out), "--plot", "--workers", "1"]) == 0
    captured = capsys.readouterr()
    assert "2/2 patients" in captured.err
    assert "feedforward_feedback" in captured.out
    assert out.exists() and out.with_suffix(".png").stat().st_size > 10_000
    bad = tmp_path / "bad.yaml"
    bad.write_text("schema_version: 2\nkind: evaluation_scenario\nname: x\nplant: frog\n")
    assert main(["evaluate", str(bad), "--out", str(tmp_path / "x.json")]) == 2
    assert "plant" in capsys.readouterr().err


def test_a_fatigue_end_is_announced_before_the_knee_buckles() -> None:
    """docs/safety.md hazard 37: with no unannounced load (no disturbances),
    a stand ends because the muscle fatigues; the patient is told to sit down
    before the target is lost, and the target is lost before the knee gives
    way. (A weight shift beyond the assumed load buckles a knee without
    warning: docs/controllers.md says so.)"""
    sc = small(
        population={"size": 3, "seed": 5},
        duration_s=150,
        random_disturbances=None,
        sensor={"kind": "force", "noise_sd_pct": 10},
    )
    summary, _ = E.evaluate(sc, workers=1)
    ends = [
        r for r in summary["results"] if r["strategy"] == "feedforward_feedback" and r["buckled"]
    ]
    assert ends  # the test has something to judge
    for r in ends:
        assert r["unreachable_s"] is not None, r
        assert r["sit_down_warning_s"] is not None, r
        assert r["sit_down_warning_s"] < r["unreachable_s"] < r["standing_time_s"], r


def test_a_twitchy_knee_loop_never_lets_a_standing_quadriceps_go() -> None:
    """A knee loop close to its noise (deadband 4 deg at a 3 deg goniometer)
    boosts the target for a period now and then. Found in review: one such
    boost, clipped by the rise limit, was stored in the PI integrator as a
    large negative correction; when the target came back both the command and
    the force went to 0 and the knee gave 3.6 s into the stand. Whatever the
    knee loop does, a standing leg's current never falls to nothing."""
    base = load_model(EvaluationScenario, EVAL_DIR / "population-giat.yaml")
    data = base.model_dump()
    data.update(
        population={"size": 1, "seed": 2015},
        duration_s=15,
        strategies=["feedforward_feedback"],
        standing={**data["standing"], "margin": 0.15},
        controller={**data["controller"], "knee_deadband_deg": 4.0, "knee_kp_per_deg": 0.6},
    )
    sc = EvaluationScenario.model_validate(data)
    bench = E.open_standing_bench(sc)
    cal = E.calibrate(sc, bench, 0)
    currents: list[tuple[float, float]] = []
    stand = E.run_stand(sc, bench, cal, "feedforward_feedback", 0, currents_out=currents)
    assert not stand.buckled, stand.events
    standing = currents[round(sc.standing.warmup_s * sc.stimulation.frequency_hz) :]
    assert min(min(pair) for pair in standing) > 30.0


def _handler_names() -> tuple[str, str]:
    import signal

    def name(h: object) -> str:
        return getattr(h, "name", None) or str(h)

    return name(signal.getsignal(signal.SIGTERM)), name(signal.getsignal(signal.SIGINT))


def test_evaluation_workers_do_not_inherit_the_commands_signal_handlers() -> None:
    """The pool's shutdown SIGTERMs its workers: a worker that inherited
    ``fes``'s raising SIGTERM handler printed a traceback after a
    successful run (issue 26)."""
    import signal

    def raising(_signum: int, _frame: object) -> None:
        raise RuntimeError("the command's handler")

    previous = signal.signal(signal.SIGTERM, raising)
    try:
        with E.worker_pool(1) as pool:
            term, intr = pool.apply(_handler_names)
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert (term, intr) == ("SIG_DFL", "SIG_IGN")


_FORK_SPY: dict[str, Path] = {}  # while set: where a forked child writes its SIGTERM handler


def _record_childs_handler() -> None:
    import signal

    path = _FORK_SPY.get("path")
    if path is not None:
        handler = signal.getsignal(signal.SIGTERM)
        with path.open("a") as f:
            f.write(f"{getattr(handler, 'name', None) or 'the command handler'}\n")


os.register_at_fork(after_in_child=_record_childs_handler)


def test_the_pool_forks_its_workers_with_quiet_handlers_and_gives_the_command_its_own_back(
    tmp_path: Path,
) -> None:
    """The workers are forked with SIGTERM at its default (a SIGTERM before
    the initializer ran printed the traceback too); the command's handlers
    are the parent's again once the pool is made."""
    import signal

    def raising(_signum: int, _frame: object) -> None:
        raise RuntimeError("the command's handler")

    previous = signal.signal(signal.SIGTERM, raising)
    _FORK_SPY["path"] = tmp_path / "forked.txt"
    try:
        forked = tmp_path / "forked.txt"
        with E.worker_pool(2) as pool:
            pool.apply(_handler_names)
            assert signal.getsignal(signal.SIGTERM) is raising
            # Each child writes as it starts; a loaded machine may not have run
            # the second yet when the pool is ended (its SIGTERM, before it
            # wrote: seen in CI): wait for both, on the condition.
            eventually(lambda: forked.exists() and len(forked.read_text().split()) >= 2, 30.0)
    finally:
        _FORK_SPY.clear()
        signal.signal(signal.SIGTERM, previous)
    assert (tmp_path / "forked.txt").read_text().split() == ["SIG_DFL", "SIG_DFL"]
