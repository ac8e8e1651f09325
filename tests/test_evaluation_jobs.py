"""``fes evaluate --jobs N``: the population's patients in N processes give
the rows one process gives, in the same order, on the product's loop as on
the harness (tests/test_evaluation.py shows the harness's two processes)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from hal.config_loader import load_model
from stimulator.evaluate import evaluation as E
from stimulator.evaluate.evaluation_config import EvaluationScenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "configs/evaluations/wearable-giat.yaml"

pytestmark = pytest.mark.sim_time


def small_scenario(tmp_path: Path) -> Path:
    data = yaml.safe_load(SCENARIO.read_text())
    data.update(
        population={"size": 2, "seed": data["population"]["seed"]},
        duration_s=10,
        strategies=["open_loop_max", "feedforward_feedback"],
        stand="product_loop",
    )
    path = tmp_path / "jobs.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_two_jobs_on_the_loop_give_one_jobs_results_in_order(tmp_path: Path) -> None:
    sc = load_model(EvaluationScenario, small_scenario(tmp_path))
    serial = E.run_population(sc, workers=1)
    parallel = E.run_population(sc, workers=2)
    # Each patient in its place, every strategy in the scenario's order.
    assert [(p.patient, [r.strategy for r in p.results]) for p in parallel] == [
        (i, ["open_loop_max", "feedforward_feedback"]) for i in range(2)
    ]
    # Whole, not only the rounded rows: every stand's own result, its events too.
    assert [repr(p) for p in parallel] == [repr(p) for p in serial]
    assert E.summarise(sc, parallel)["results"] == E.summarise(sc, serial)["results"]


def test_jobs_is_the_processes_asked_and_workers_its_old_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    asked: list[int | None] = []

    def evaluate(sc: EvaluationScenario, workers: int | None, progress: Any) -> Any:
        asked.append(workers)
        return E.summarise(sc, []), []

    monkeypatch.setattr(E, "evaluate", evaluate)
    monkeypatch.setattr(E, "table", lambda summary: "")
    path, out = small_scenario(tmp_path), tmp_path / "r.json"
    assert E.main([str(path), "--out", str(out), "--jobs", "3"]) == 0
    assert E.main([str(path), "--out", str(out), "--workers", "1"]) == 0
    assert E.main([str(path), "--out", str(out)]) == 0
    assert asked == [3, 1, None]
    assert E.main([str(path), "--out", str(out), "--jobs", "0"]) == 1
    assert asked == [3, 1, None]


def test_the_default_is_the_usable_cores_at_most_two(monkeypatch: pytest.MonkeyPatch) -> None:
    for cores, jobs in ((1, 1), (2, 2), (8, 2)):
        monkeypatch.setattr(E, "usable_cores", lambda n=cores: n)
        assert E.default_workers() == jobs
