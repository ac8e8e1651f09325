"""Choose the standing controller's gains on the TRAINING population
(configs/evaluations/population-train.yaml: seed 1000, never the evaluation
population), by a grid search, and print every combination's result.

    python bench/train_gains.py [--patients 20] [--quick]
    python bench/train_gains.py --probe [--patients 8] [--seconds 120]

For ``feedforward_feedback`` the grid covers the knee loop (deadband, gain,
probing below the target while locked), the estimator's drift rate and the
rise-rate limit; for ``feedback`` its PI gains and reading filter. Score per
strategy: median + 10th percentile of the per-patient ratio of standing time
to open_loop_max, minus 0.05 per percentage point the median RMS tracking
error lies above 5 %. The chosen values are the defaults in
control/standing.py, control/estimator.py and control/intensity.py (with this
script named beside them); docs/controllers.md has the table of this run.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hal.config_loader import load_model  # noqa: E402
from stimulator.evaluate.evaluation import evaluate  # noqa: E402
from stimulator.evaluate.evaluation_config import EvaluationScenario  # noqa: E402

SCENARIO = ROOT / "configs" / "evaluations" / "population-train.yaml"
FFB_GRID: dict[str, list[Any]] = {
    "knee_deadband_deg": [2.0, 4.0, 20.0],
    "knee_kp_per_deg": [0.3, 0.6],
    "knee_relief_per_s": [0.0, 0.005],
    "gain_drift_per_sqrt_s": [0.01, 0.03],
    "max_rise_ma_per_s": [200.0, 1000.0],
}
FB_GRID: dict[str, list[Any]] = {
    "kp": [0.05, 0.15],
    "ki_per_s": [0.5, 2.5],
    "feedback_filter_s": [0.2, 0.5],
}
KNEE_GRID: dict[str, list[Any]] = {
    "knee_deadband_deg": [1.5, 2.0, 3.0, 20.0],
    "knee_kp_per_deg": [0.3, 0.6],
    "knee_relief_per_s": [0.0, 0.005],
    "max_rise_ma_per_s": [1000.0],
}
TIE = 0.01
GENTLE = ("max_rise_ma_per_s", "knee_kp_per_deg", "kp", "ki_per_s", "gain_drift_per_sqrt_s")
QUICK = {"knee_deadband_deg": [4.0], "knee_kp_per_deg": [0.6], "knee_relief_per_s": [0.0]}


def score(summary: dict[str, Any], strategy: str) -> tuple[float, dict[str, float]]:
    s = summary["summary"][strategy]
    ratio, rms = s["ratio_to_open_loop_max"], s["rms_error_pct"]
    value = ratio["median"] + ratio["p10"] - 0.05 * max(0.0, rms["median"] - 5.0)
    return value, {
        "ratio_median": ratio["median"],
        "ratio_p10": ratio["p10"],
        "rms_median": rms["median"],
        "standing_median": s["standing_time_s"]["median"],
    }


def search(
    base: EvaluationScenario, strategy: str, grid: dict[str, list[Any]], fixed: dict[str, Any]
) -> dict[str, Any]:
    keys = list(grid)
    rows = []
    for values in itertools.product(*(grid[k] for k in keys)):
        chosen = dict(zip(keys, values, strict=True))
        data = base.model_dump()
        data["strategies"] = ["open_loop_max", strategy]
        data["controller"] = {**data["controller"], **fixed, **chosen}
        sc = EvaluationScenario.model_validate(data)
        t0 = time.monotonic()
        summary, _ = evaluate(sc)
        value, parts = score(summary, strategy)
        rows.append((value, chosen, parts))
        print(
            f"{strategy} {chosen}: score {value:.3f} {parts} ({time.monotonic() - t0:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    rows.sort(key=lambda r: -r[0])
    # Ties (within 0.01 of the best, below what 20 patients resolve): the
    # gentlest wins, lowest rise rate first, then the lowest gains.
    gentle = [r for r in rows if r[0] >= rows[0][0] - TIE]
    choice = min(gentle, key=lambda r: tuple(r[1].get(k, 0.0) for k in GENTLE))
    print(f"\n{strategy} on {base.name} (seed {base.population.seed}, {base.population.size} "
          "patients): best first\n")  # fmt: skip
    print("| " + " | ".join(keys) + " | ratio median | ratio p10 | rms median % | score |")
    print("|" + "---|" * (len(keys) + 4))
    for value, chosen, parts in rows:
        cells = " | ".join(f"{chosen[k]:g}" for k in keys)
        print(f"| {cells} | {parts['ratio_median']:.2f} | {parts['ratio_p10']:.2f} "
              f"| {parts['rms_median']:.1f} | {value:.3f} |")  # fmt: skip
    return choice[1]


WEARABLE_TRAIN = ROOT / "configs" / "evaluations" / "wearable-train.yaml"
# The knee-lock probe's variants measured on the wearable training patients
# (control/knee_probe.py): off, and the descent rates.
PROBE_VARIANTS: list[dict[str, Any]] = [
    {"knee_probe": False},
    {"knee_probe": True, "probe_rate_per_s": 0.01},
    {"knee_probe": True, "probe_rate_per_s": 0.03},
    {"knee_probe": True, "probe_rate_per_s": 0.06},
]


def probe_runs(patients: int, seconds: float) -> None:
    """feedforward_feedback with each probe variant on wearable-train.yaml,
    against open_loop_max and the oracle (per-patient ratios)."""
    import statistics

    base = load_model(EvaluationScenario, WEARABLE_TRAIN)
    if base.purpose != "training":
        raise SystemExit(f"{WEARABLE_TRAIN}: purpose must be training")
    print("| controller | ffb / open_loop_max median / p10 / worst | ffb / oracle median |")
    print("|---|---|---|")
    for variant in PROBE_VARIANTS:
        data = base.model_dump()
        data["population"]["size"] = patients
        data["duration_s"] = seconds
        data["strategies"] = ["open_loop_max", "feedforward_feedback", "oracle"]
        data["controller"] = {**data["controller"], **variant}
        summary, _ = evaluate(EvaluationScenario.model_validate(data))
        by: dict[int, dict[str, float]] = {}
        for r in summary["results"]:
            by.setdefault(r["patient"], {})[r["strategy"]] = r["standing_time_s"]
        ratio = summary["summary"]["feedforward_feedback"]["ratio_to_open_loop_max"]
        oracle = statistics.median(v["feedforward_feedback"] / v["oracle"] for v in by.values())
        print(
            f"| {variant} | {ratio['median']:.2f} / {ratio['p10']:.2f} / {ratio['worst']:.2f} "
            f"| {oracle:.2f} |",
            flush=True,
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--patients", type=int, default=None)
    parser.add_argument("--quick", action="store_true", help="a small grid (smoke run)")
    parser.add_argument(
        "--knee-noise-pct",
        type=float,
        default=None,
        help="train the knee loop for this goniometer noise instead (feedforward_feedback only)",
    )
    parser.add_argument(
        "--probe", action="store_true", help="the knee probe's variants on wearable-train.yaml"
    )
    parser.add_argument("--seconds", type=float, default=120.0, help="with --probe")
    args = parser.parse_args()
    if args.probe:
        probe_runs(args.patients or 8, args.seconds)
        return 0
    base = load_model(EvaluationScenario, SCENARIO)
    if base.purpose != "training":
        raise SystemExit(f"{SCENARIO}: purpose must be training")
    if args.patients:
        data = base.model_dump()
        data["population"]["size"] = args.patients
        data["trace_patient"] = 0
        base = EvaluationScenario.model_validate(data)
    if args.knee_noise_pct is not None:
        data = base.model_dump()
        for sensor in data["sensor"]:
            if sensor["kind"] == "knee_angle":
                sensor["noise_sd_pct"] = args.knee_noise_pct
        base = EvaluationScenario.model_validate(data)
        best = search(base, "feedforward_feedback", KNEE_GRID, {})
        print(f"\nchosen for a goniometer at {args.knee_noise_pct:g} %: {best}")
        return 0
    ffb_grid = {**FFB_GRID, **QUICK} if args.quick else FFB_GRID
    best_ffb = search(base, "feedforward_feedback", ffb_grid, {})
    fixed = {k: v for k, v in best_ffb.items() if k.startswith("knee") or k == "max_rise_ma_per_s"}
    fb_grid = {k: v[:1] for k, v in FB_GRID.items()} if args.quick else FB_GRID
    best_fb = search(base, "feedback", fb_grid, fixed)
    print(f"\nchosen for feedforward_feedback: {best_ffb}")
    print(f"chosen for feedback: {best_fb} (with {fixed})")
    # The PI gains are shared: score feedforward_feedback once more with them.
    data = base.model_dump()
    data["strategies"] = ["open_loop_max", "feedforward_feedback"]
    data["controller"] = {**data["controller"], **best_ffb, **best_fb}
    value, parts = score(
        evaluate(EvaluationScenario.model_validate(data))[0], "feedforward_feedback"
    )
    print(f"feedforward_feedback with both: score {value:.3f} {parts}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
