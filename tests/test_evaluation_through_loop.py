"""``fes evaluate --through-loop`` (issue 26, item 2): the population's
stands run through the product's host loop, link and virtual device, and
give what ``run_stand_loop`` gives, patient by patient."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from hal.config_loader import ConfigError, load_model
from stimulator.evaluate import evaluation as E
from stimulator.evaluate.evaluation_config import EvaluationScenario
from stimulator.evaluate.evaluation_loop import run_stand_loop

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "configs/evaluations/wearable-giat.yaml"
STRATEGIES = ["open_loop_max", "feedforward_feedback"]

pytestmark = pytest.mark.sim_time


def small_scenario(tmp_path: Path, **extra: object) -> Path:
    data = yaml.safe_load(SCENARIO.read_text())
    data.update(
        population={"size": 1, "seed": data["population"]["seed"]},
        duration_s=10,
        strategies=STRATEGIES,
        **extra,
    )
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_flag_runs_each_stand_on_the_product_loop(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = small_scenario(tmp_path)
    out = tmp_path / "result.json"
    assert E.main([str(path), "--out", str(out), "--workers", "1", "--through-loop"]) == 0
    rows = {r["strategy"]: r for r in json.loads(out.read_text())["results"]}
    sc = load_model(EvaluationScenario, path)
    bench = E.open_standing_bench(sc)
    cal = E.calibrate(sc, bench, 0)
    for strategy in STRATEGIES:
        direct = run_stand_loop(sc, bench, cal, strategy, 0)  # type: ignore[arg-type]
        assert rows[strategy]["standing_time_s"] == pytest.approx(round(direct.standing_time_s, 2))
        assert rows[strategy]["charge_mc"] == pytest.approx(round(direct.charge_mc, 1))
        # The harness's stand is another one (its stand-up, its 20 Hz periods):
        # the rows above are the loop's, not the harness's under another name.
        harness = E.run_stand(sc, bench, cal, strategy, 0)  # type: ignore[arg-type]
        assert round(harness.charge_mc, 1) != rows[strategy]["charge_mc"]
    assert "result:" in capsys.readouterr().out


def test_the_scenario_names_where_its_stands_run_and_refuses_anything_else(
    tmp_path: Path,
) -> None:
    assert load_model(EvaluationScenario, SCENARIO).stand == "harness"
    assert load_model(EvaluationScenario, small_scenario(tmp_path, stand="product_loop")).stand == (
        "product_loop"
    )
    with pytest.raises(ConfigError, match="stand"):
        load_model(EvaluationScenario, small_scenario(tmp_path, stand="bench"))
