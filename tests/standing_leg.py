"""What the load-sensor tests of the standing controller share (handles,
insoles, the knee moment): the clinic's muscle model and assumed leg, a
controller on given sensor kinds, a stand on one frame, and a wearable
training scenario with one sensor."""

from __future__ import annotations

from pathlib import Path

import yaml

from control.muscle_model import FatigueModel, MuscleModel, RecruitmentCurve
from control.standing import NominalLeg, SensorFrame, StandingController
from hal.config_loader import load_model
from stimulator.evaluate.evaluation_config import EvaluationScenario

ROOT = Path(__file__).resolve().parent.parent
MODEL = MuscleModel(RecruitmentCurve(30.0, 0.02, 105.0, 500.0), FatigueModel(30.0, 0.26, 300.0))
LEG = NominalLeg(70.0, 0.4, 0.45, 0.05, 5.0)


def controller(kinds: list[str]) -> StandingController:
    c = StandingController(MODEL, LEG, 220.0, "feedforward_feedback", kinds)
    c.begin(0.0)
    return c


def stand(c: StandingController, t0: float, t1: float, frame: SensorFrame) -> float:
    """``frame`` every 50 ms from ``t0`` to ``t1``; the target at the end."""
    t = t0
    while t < t1:
        c.step(t, frame)
        t += 0.05
    return c.target_n


def one_sensor_scenario(tmp_path: Path, sensor: dict[str, object]) -> EvaluationScenario:
    """wearable-train.yaml with one patient and only ``sensor``."""
    data = yaml.safe_load((ROOT / "configs/evaluations/wearable-train.yaml").read_text())
    data["sensor"] = [sensor]
    data["population"]["size"] = 1
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_model(EvaluationScenario, path)
