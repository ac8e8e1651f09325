"""What the evaluation experiments of bench/ share: a scenario file edited
in memory (fewer patients, shorter stands, a sensor dropped or added, another
margin or walker share), loaded through the same validation as a file, and
the per-patient quantile the tables print."""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from hal.config_loader import load_model
from stimulator.evaluate.evaluation_config import EvaluationScenario


def edited(
    path: Path,
    patients: int,
    seconds: float,
    drop: Sequence[str] = (),
    add: Sequence[dict[str, Any]] = (),
    margin: float | None = None,
    walker_share: float | None = None,
) -> EvaluationScenario:
    data: dict[str, Any] = yaml.safe_load(path.read_text())
    data["duration_s"] = seconds
    data["population"]["size"] = max(patients, 1)
    data["sensor"] = [s for s in data["sensor"] if s["kind"] not in drop] + list(add)
    if margin is not None:
        data["standing"]["margin"] = margin
    if walker_share is not None:
        data["standing"]["leg"]["walker_share"] = walker_share
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / path.name
        copy.write_text(yaml.safe_dump(data))
        return load_model(EvaluationScenario, copy)


def quantile(values: Sequence[float], f: float) -> float:
    """The nearest-rank quantile (10 patients' p10 is the lowest but one)."""
    ordered = sorted(values)
    return ordered[max(0, min(len(ordered) - 1, round(f * (len(ordered) - 1))))]
