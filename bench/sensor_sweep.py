"""feedforward_feedback against open_loop_max (and the oracle) on a scenario
with one more sensor, at several margins: how much a sensor a patient could
wear moves the standing time, and how accurate it must be.

    python bench/sensor_sweep.py [--scenario YAML] [--patients 30] [--seconds 400]
        [--add-sensor JSON] [--margin 0.15 --margin 0.3] [--oracle] [--walker-share X]

``--add-sensor '{"kind": "knee_moment", "noise_sd_pct": 10, "gain_sd_pct": 20,
"delay_ms": 50}'`` adds a sensor to the scenario's list (the keys of
docs/controllers.md, "Scenario keys"). One row per margin: ratio to
open_loop_max per patient, median / p10 / worst, and of the oracle's time
with ``--oracle``. docs/controllers.md ("Stop 36") has the tables."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.scenario_edit import edited, quantile  # noqa: E402
from stimulator.evaluate import evaluation as E  # noqa: E402
from stimulator.evaluate.evaluation_config import EvaluationScenario  # noqa: E402

SCENARIO = ROOT / "configs" / "evaluations" / "wearable-train.yaml"


def scenario(base: Path, margin: float, args: argparse.Namespace) -> EvaluationScenario:
    added = [json.loads(s) for s in args.add_sensor]
    return edited(base, args.patients, args.seconds, add=added, margin=margin,
                  walker_share=args.walker_share)  # fmt: skip


def _times(sc: EvaluationScenario, strategy: str) -> list[float]:
    bench = E._bench(sc)
    out = []
    for index in range(sc.population.size):
        cal = E.calibrate(sc, bench, index)
        out.append(E.run_stand(sc, bench, cal, strategy, index).standing_time_s)  # type: ignore[arg-type]
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=SCENARIO)
    parser.add_argument("--patients", type=int, default=30)
    parser.add_argument("--seconds", type=float, default=400.0)
    parser.add_argument("--add-sensor", action="append", default=[], metavar="JSON")
    parser.add_argument("--margin", action="append", type=float, default=[])
    parser.add_argument("--oracle", action="store_true")
    parser.add_argument("--walker-share", type=float)
    args = parser.parse_args()
    margins = args.margin or [0.3]
    first = scenario(args.scenario, margins[0], args)
    # Neither the baseline nor the oracle depends on the margin or the added sensor.
    base = _times(first, "open_loop_max")
    oracle = _times(first, "oracle") if args.oracle else None
    added = ", ".join(args.add_sensor) or "no sensor added"
    print(f"{first.name} + {added}: {args.patients} patients x {args.seconds:g} s (harness)\n")
    print("| margin | ffb standing time median (s) | ffb / open_loop_max median / p10 / worst "
          "| ffb / oracle median |")  # fmt: skip
    print("|---|---|---|---|")
    for margin in margins:
        ffb = _times(scenario(args.scenario, margin, args), "feedforward_feedback")
        ratios = [a / b for a, b in zip(ffb, base, strict=True)]
        of_oracle = (
            f"{statistics.median(a / o for a, o in zip(ffb, oracle, strict=True)):.2f}"
            if oracle
            else "-"
        )
        med, p10, worst = statistics.median(ratios), quantile(ratios, 0.1), min(ratios)
        print(f"| {margin:g} | {statistics.median(ffb):.1f} | {med:.2f} / {p10:.2f} / "
              f"{worst:.2f} | {of_oracle} |", flush=True)  # fmt: skip
    if oracle:
        ratios = [a / b for a, b in zip(oracle, base, strict=True)]
        med, p10, worst = statistics.median(ratios), quantile(ratios, 0.1), min(ratios)
        print(f"\noracle / open_loop_max: {med:.2f} / {p10:.2f} / {worst:.2f}; "
              f"open_loop_max median {statistics.median(base):.1f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
