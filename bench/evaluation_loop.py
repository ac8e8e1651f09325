"""``fes evaluate``'s stand on its own harness against the same stand
through the product's loop (stimulator/evaluate/evaluation_loop.py): both tables on
a small population, and the CPU time of each per patient-strategy-second,
extrapolated to the issue 26 target (30 patients x 5 strategies x 400 s in
<= 60 s on 2 cores).

    python bench/evaluation_loop.py [--scenario YAML] [--patients 2] [--seconds 60]
        [--step-ms 0.5] [--idle-ms 5] [--fixed-too] [--repeat 1]

``--idle-ms``: how far the simulated clock may jump when nothing is in
flight (0: fixed ``--step-ms`` steps throughout); ``--fixed-too`` runs the
loop with fixed steps as well, to compare; ``--repeat N`` runs each stand N
times and counts its least CPU (the same stand each time: on a shared
machine the least is the figure least disturbed by the others' load).

CPU time (``time.process_time``), not wall time: the figure holds on a
shared machine. Calibration is timed apart (it is the same for both)."""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from pathlib import Path

from hal.config_loader import load_model
from stimulator.evaluate import evaluation as E
from stimulator.evaluate.evaluation_baselines import EvalStrategy
from stimulator.evaluate.evaluation_config import EvaluationScenario
from stimulator.evaluate.evaluation_loop import PROGRAMME_LEVELS, run_stand_loop

ROOT = Path(__file__).resolve().parent.parent
TARGET_PSS = 30 * 5 * 400  # patient-strategy-seconds
TARGET_S, CORES = 60.0, 2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario", type=Path, default=ROOT / "configs/evaluations/wearable-giat.yaml"
    )
    parser.add_argument("--patients", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--step-ms", type=float, default=0.5, help="SimTime's step")
    parser.add_argument(
        "--idle-ms", type=float, default=5.0, help="SimTime's longest idle jump (0: none)"
    )
    parser.add_argument("--fixed-too", action="store_true", help="also the loop on fixed steps")
    parser.add_argument("--repeat", type=int, default=1, help="runs of each stand, least CPU kept")
    args = parser.parse_args()
    base = load_model(EvaluationScenario, args.scenario)
    strategies = list(base.strategies)  # every one runs on the loop too, the yardsticks as well
    sc = base.model_copy(
        update={
            "population": base.population.model_copy(update={"size": args.patients}),
            "duration_s": args.seconds,
            "strategies": strategies,
        }
    )
    bench = E.open_standing_bench(sc)

    def harness(cal: E.Calibration, st: EvalStrategy, i: int) -> E.StandResult:
        return E.run_stand(sc, bench, cal, st, i)

    def on_loop(idle_ms: float) -> Callable[[E.Calibration, EvalStrategy, int], E.StandResult]:
        idle_s = idle_ms / 1000 if idle_ms > 0 else None

        def product(cal: E.Calibration, st: EvalStrategy, i: int) -> E.StandResult:
            return run_stand_loop(
                sc, bench, cal, st, i, step_s=args.step_ms / 1000, idle_step_s=idle_s
            )

        return product

    paths: dict[str, Callable[[E.Calibration, EvalStrategy, int], E.StandResult]] = {
        "harness": harness,
        f"product loop (idle jumps {args.idle_ms:g} ms)": on_loop(args.idle_ms),
    }
    if args.fixed_too and args.idle_ms > 0:
        paths[f"product loop (fixed {args.step_ms:g} ms steps)"] = on_loop(0.0)
    cpu = dict.fromkeys(paths, 0.0)
    patients: dict[str, list[E.PatientResult]] = {name: [] for name in paths}
    cal_s = 0.0
    for i in range(args.patients):
        t0 = time.process_time()
        cal = E.calibrate(sc, bench, i)
        cal_s += time.process_time() - t0
        for name, run in paths.items():
            results = []
            for st in strategies:
                least = math.inf
                for _ in range(max(1, args.repeat)):
                    t0 = time.process_time()
                    result = run(cal, st, i)
                    least = min(least, time.process_time() - t0)
                results.append(result)
                cpu[name] += least
            patients[name].append(E.PatientResult(i, bench.describe(i), cal.report, results))
    pss = args.patients * len(strategies) * args.seconds
    harness_per = cpu["harness"] / pss
    for name in paths:
        print(f"## {name}")
        print(E.table(E.summarise(sc, patients[name])))
        per = cpu[name] / pss
        wall = per * TARGET_PSS / CORES
        print(
            f"CPU {cpu[name]:.1f} s for {pss:.0f} patient-strategy-s: {1000 * per:.2f} ms each; "
            f"the target's {TARGET_PSS} on {CORES} cores: {wall:.0f} s (target {TARGET_S:.0f} s); "
            f"{per / harness_per:.1f} x the harness\n"
        )
    print(f"calibration: {cal_s / args.patients:.2f} s CPU per patient (both paths)")
    print(f"programme-level strategies on the loop: {', '.join(PROGRAMME_LEVELS)}")


if __name__ == "__main__":
    main()
