"""Issue 15's figures: the population evaluation of the standing controller.

    python bench/evaluation_population.py [--only headline,sensors,noise,bound,speed,wearable]
        [--quick]

* headline: configs/evaluations/population-giat.yaml (30 virtual patients
  never used for training, 10 % sensor noise, 10 % drift, per-parameter
  mismatch, unannounced disturbances): per strategy standing time, the
  per-patient ratio to open_loop_max, RMS error, charge per standing minute;
  the targets of the issue (feedforward_feedback / open_loop_max: median
  >= 1.3, 10th percentile >= 1.0; RMS median <= 5 %) checked in the table;
  docs/figures/evaluation-population.png;
* sensors: the same patients with other sensor sets (force alone, knee
  angle alone, knee angle and EMG, a good goniometer);
* noise: the headline with every sensor's noise at 0-25 %: standing time
  and RMS error per strategy, docs/figures/evaluation-noise.png;
* bound: what a controller that sees the truth reaches on the same
  patients and disturbances (the true force and the true holding force of
  each leg at every period, no sensor, no model): the ratio to
  open_loop_max at a 5 % and at the scenario's margin over the true need.
  Not a strategy (no clinic has it): the ceiling of what knowing the load
  is worth on this plant;
* wearable (issue 26): configs/evaluations/wearable-giat.yaml, no force
  transducer (a 0.3 deg goniometer and the gated M-wave), against the
  yardsticks (the truth-seeing oracle, open_loop_max, open_loop_80pct), on
  the headline need (walker share 0.4) and a lighter (0.5) and a heavier
  (0.3) one; the issue's targets checked per population (ffb / open_loop_max
  median >= 1.3 and p10 >= 1.0; ffb >= 0.85 of the oracle's time, median;
  the oracle never below open_loop_max);
* speed: 30 patients x 5 strategies x 400 s of standing (run to the end,
  past any buckle), on 2 worker processes and on 1 (target: <= 60 s on 2
  cores).

Run it under ``nice -n 10`` on a shared machine: it uses both cores."""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hal.config_loader import load_model  # noqa: E402
from stimulator.evaluate.evaluation import evaluate, plot  # noqa: E402
from stimulator.evaluate.evaluation_config import EvaluationScenario  # noqa: E402

SCENARIO = ROOT / "configs" / "evaluations" / "population-giat.yaml"
WEARABLE = ROOT / "configs" / "evaluations" / "wearable-giat.yaml"
NEEDS = {"headline need (walker 0.4)": 0.4, "lighter need (walker 0.5)": 0.5,
         "heavier need (walker 0.3)": 0.3}  # fmt: skip
FIGURES = ROOT / "docs" / "figures"
NOISE_PCT = [0, 5, 10, 15, 20, 25]
SENSOR_SETS: dict[str, list[dict[str, Any]]] = {
    "force 10 % + knee 10 % (headline)": [
        {"kind": "force", "noise_sd_pct": 10, "delay_ms": 20},
        {"kind": "knee_angle", "noise_sd_pct": 10, "delay_ms": 20},
    ],
    "force 10 %": [{"kind": "force", "noise_sd_pct": 10, "delay_ms": 20}],
    "knee 10 %": [{"kind": "knee_angle", "noise_sd_pct": 10, "delay_ms": 20}],
    "knee 3 % (1 deg), its trained gains": [
        {"kind": "knee_angle", "noise_sd_pct": 3, "delay_ms": 20}
    ],
    "force 10 % + knee 3 %, its trained gains": [
        {"kind": "force", "noise_sd_pct": 10, "delay_ms": 20},
        {"kind": "knee_angle", "noise_sd_pct": 3, "delay_ms": 20},
    ],
    "EMG 10 % + knee 3 %, its trained gains": [
        {"kind": "emg", "noise_sd_pct": 10},
        {"kind": "knee_angle", "noise_sd_pct": 3, "delay_ms": 20},
    ],
    "EMG 10 %": [{"kind": "emg", "noise_sd_pct": 10}],
}


# The gains bench/train_gains.py --knee-noise-pct 3 chose for a 1 deg
# goniometer (on the training population), used where the set has one.
GOOD_GONIOMETER = {"knee_deadband_deg": 2.0, "knee_kp_per_deg": 0.3, "max_rise_ma_per_s": 1000.0}


def variant(base: EvaluationScenario, **changes: Any) -> EvaluationScenario:
    data = copy.deepcopy(base.model_dump())
    data.update(changes)
    return EvaluationScenario.model_validate(data)


def fmt(stats: dict[str, Any], keys: tuple[str, ...], spec: str) -> str:
    if stats["median"] is None:
        return "—"
    return " / ".join(format(stats[k], spec) for k in keys)


def headline(base: EvaluationScenario, plot_path: Path | None) -> dict[str, Any]:
    t0 = time.monotonic()
    summary, patients = evaluate(base)
    took = time.monotonic() - t0
    print(f"\n### {base.name}: {base.population.size} patients (seed {base.population.seed}), "
          f"{took:.0f} s\n")  # fmt: skip
    print("| strategy | standing time (s) median / p10 / worst | ratio to open_loop_max median "
          "/ p10 / worst | RMS error (%) median / p90 / worst | force vs need RMS (%) median "
          "| charge per standing min (mC) median | buckled |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for strategy, s in summary["summary"].items():
        print(
            f"| {strategy} | {fmt(s['standing_time_s'], ('median', 'p10', 'worst'), '.1f')} "
            f"| {fmt(s['ratio_to_open_loop_max'], ('median', 'p10', 'worst'), '.2f')} "
            f"| {fmt(s['rms_error_pct'], ('median', 'p90', 'worst'), '.1f')} "
            f"| {fmt(s['need_error_pct'], ('median',), '.1f')} "
            f"| {fmt(s['charge_per_min_mc'], ('median',), '.0f')} "
            f"| {s['buckled']}/{s['standing_time_s']['n']} |"
        )
    ffb = summary["summary"]["feedforward_feedback"]
    checks = [
        ("ratio ffb / open_loop_max, median", ffb["ratio_to_open_loop_max"]["median"], ">=", 1.3),
        ("ratio ffb / open_loop_max, 10th percentile", ffb["ratio_to_open_loop_max"]["p10"], ">=",
         1.0),
        ("RMS error ffb, median (%)", ffb["rms_error_pct"]["median"], "<=", 5.0),
    ]  # fmt: skip
    print("\n| target | value | goal | met |")
    print("|---|---|---|---|")
    for what, value, op, goal in checks:
        met = value >= goal if op == ">=" else value <= goal
        print(f"| {what} | {value:.2f} | {op} {goal:g} | {'yes' if met else 'NO'} |")
    if plot_path is not None:
        plot(summary, patients, str(plot_path), f"{base.name}: {base.population.size} patients")
        print(f"\nfigure: {plot_path.relative_to(ROOT)}")
    return summary


def sensors(base: EvaluationScenario) -> None:
    print(f"\n### sensor sets on the same {base.population.size} patients\n")
    print("| sensors | strategy | standing time median / p10 (s) | ratio to open_loop_max "
          "median / p10 | RMS error median (%) |")  # fmt: skip
    print("|---|---|---|---|---|")
    sets = [(name, spec, base.calibration.holding_test) for name, spec in SENSOR_SETS.items()]
    sets.insert(1, ("force 10 % + knee 10 %, no holding test (the assumed leg)",
                    SENSOR_SETS["force 10 % + knee 10 % (headline)"], False))  # fmt: skip
    for name, spec, holding in sets:
        good = any(s["kind"] == "knee_angle" and s["noise_sd_pct"] <= 3 for s in spec)
        controller = {**base.controller.model_dump(), **(GOOD_GONIOMETER if good else {})}
        # The holding test needs a transducer and a goniometer: sets without
        # both use the assumed leg.
        kinds = {s["kind"] for s in spec}
        calibration = {**base.calibration.model_dump(),
                       "holding_test": holding and {"force", "knee_angle"} <= kinds}  # fmt: skip
        sc = variant(base, sensor=spec, controller=controller, calibration=calibration,
                     strategies=["open_loop_max", "feedback", "feedforward_feedback"])  # fmt: skip
        summary, _ = evaluate(sc)
        for strategy in ("feedback", "feedforward_feedback"):
            s = summary["summary"][strategy]
            print(
                f"| {name} | {strategy} "
                f"| {fmt(s['standing_time_s'], ('median', 'p10'), '.1f')} "
                f"| {fmt(s['ratio_to_open_loop_max'], ('median', 'p10'), '.2f')} "
                f"| {fmt(s['rms_error_pct'], ('median',), '.1f')} |"
            )


def noise(base: EvaluationScenario, figure: Path | None) -> None:
    """Every sensor at each noise level. The estimator is told the level (as
    a designer sets its measurement noise from the sensor's specification);
    one more row keeps it at the 10 % the gains were trained with."""
    rows: dict[str, dict[int, tuple[float, float]]] = {}
    fixed = "feedforward_feedback (estimator told 10 %)"
    for pct in NOISE_PCT:
        spec = [{**s.model_dump(), "noise_sd_pct": pct} for s in base.sensors]
        told = {
            **base.controller.model_dump(),
            "force_noise_sd": max(pct, 1) / 100,
            "knee_noise_deg": max(pct, 1) / 100 * 30.0,
        }
        summary, _ = evaluate(variant(base, sensor=spec, controller=told))
        for strategy, s in summary["summary"].items():
            rms = s["rms_error_pct"]["median"]
            rows.setdefault(strategy, {})[pct] = (s["standing_time_s"]["median"], rms)
        as_trained, _ = evaluate(
            variant(base, sensor=spec, strategies=["open_loop_max", "feedforward_feedback"])
        )
        s = as_trained["summary"]["feedforward_feedback"]
        rows.setdefault(fixed, {})[pct] = (
            s["standing_time_s"]["median"],
            s["rms_error_pct"]["median"],
        )
        print(f"noise {pct} % done", file=sys.stderr, flush=True)
    print("\n### noise sweep: every sensor's noise SD, median over the population\n")
    print("| strategy | " + " | ".join(f"{p} %: time (s) / RMS (%)" for p in NOISE_PCT) + " |")
    print("|---|" + "---|" * len(NOISE_PCT))
    for strategy, by in rows.items():
        cells = " | ".join(f"{by[p][0]:.1f} / {by[p][1]:.1f}" for p in NOISE_PCT)
        print(f"| {strategy} | {cells} |")
    if figure is None:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_e) = plt.subplots(1, 2, figsize=(11, 4))
    for strategy, by in rows.items():
        style = "o--" if strategy == fixed else "o-"
        ax_t.plot(NOISE_PCT, [by[p][0] for p in NOISE_PCT], style, label=strategy)
        ax_e.plot(NOISE_PCT, [by[p][1] for p in NOISE_PCT], style, label=strategy)
    ax_t.set_xlabel("sensor noise SD (%)")
    ax_t.set_ylabel("standing time, median (s)")
    ax_e.set_xlabel("sensor noise SD (%)")
    ax_e.set_ylabel("RMS force error, median (%)")
    ax_e.set_yscale("log")
    ax_t.legend(fontsize=8)
    fig.suptitle(f"{base.name}: {base.population.size} patients, force + knee angle sensors")
    fig.tight_layout()
    fig.savefig(figure, dpi=100)
    plt.close(fig)
    print(f"\nfigure: {figure.relative_to(ROOT)}")


def _truth_stand(base: EvaluationScenario, bench: Any, index: int, margin: float | None) -> float:
    """One stand driven from the truth: margin None = the ceiling (open
    loop max); else an integral law on the true force against the true
    holding force x (1 + margin). Returns the standing time."""
    from stimulator.evaluate import evaluation as E

    stim = base.stimulation
    geometry = bench.leg_geometry()
    seed = 1_000_003 * base.seed + 7919 * index + 3  # run_stand's: the same noise draws
    scale = E.task_force_scale_n(base, geometry)
    rig = bench.rig(index, base.standing.leg.model_dump(), [], scale, stim.frequency_hz,
                    stim.pulse_width_us, seed)  # fmt: skip
    schedule = E.LoadSchedule(base, geometry, index)
    currents = [0.9 * stim.ceiling_ma] * 2
    truth = None
    n = round(base.duration_s * stim.frequency_hz)
    for k in range(n):
        t = k / stim.frequency_hz
        rig.set_load(*schedule.at(t))
        if not rig.standing and t >= base.standing.warmup_s:
            rig.standing = True
        if margin is None:
            currents = [stim.ceiling_ma] * 2
        elif truth is not None and rig.standing:
            for i in range(2):
                need = truth[i].holding_n * (1.0 + margin)
                error = (need - truth[i].force_n) / max(need, 1.0)
                currents[i] = min(stim.ceiling_ma, max(0.0, currents[i] + 40.0 * error))
        truth = rig.pulse(t, (currents[0], currents[1])).truth
        if truth[0].buckled or truth[1].buckled:
            return t
    return base.duration_s


def bound(base: EvaluationScenario) -> None:
    import numpy as np

    from stimulator.evaluate import evaluation as E

    bench = E.open_standing_bench(base)
    print(f"\n### bound: a controller that sees the truth, {base.population.size} patients\n")
    print("| margin over the true need | ratio to open_loop_max median / p10 / worst |")
    print("|---|---|")
    reference = [_truth_stand(base, bench, i, None) for i in range(base.population.size)]
    for margin in (0.05, base.standing.margin):
        ratios = np.array([_truth_stand(base, bench, i, margin) / reference[i]
                           for i in range(base.population.size)])  # fmt: skip
        print(f"| {margin:g} | {np.median(ratios):.2f} / {np.percentile(ratios, 10):.2f} / "
              f"{ratios.min():.2f} |")  # fmt: skip


def speed(base: EvaluationScenario) -> None:
    sc = variant(base, run_to_end=True, duration_s=400.0)
    n_runs = sc.population.size * len(sc.strategies)
    simulated = n_runs * sc.duration_s
    print(f"\n### speed: {sc.population.size} patients x {len(sc.strategies)} strategies x "
          f"{sc.duration_s:g} s (run to the end)\n")  # fmt: skip
    print("| evaluation | workers | wall s | simulated stand s | x real time | target |")
    print("|---|---|---|---|---|---|")
    for workers in (2, 1):
        t0 = time.monotonic()
        evaluate(sc, workers=workers)
        wall = time.monotonic() - t0
        target = "<= 60 s" if workers == 2 else "(reference: one core)"
        print(f"| {sc.population.size} x {len(sc.strategies)} x {sc.duration_s:g} s | {workers} "
              f"| {wall:.1f} | {simulated:.0f} | {simulated / wall:.0f} | {target} |")  # fmt: skip


def _per_patient(rows: list[dict[str, Any]], a: str, b: str) -> list[float]:
    by: dict[int, dict[str, float]] = {}
    for r in rows:
        by.setdefault(r["patient"], {})[r["strategy"]] = r["standing_time_s"]
    return [v[a] / v[b] for v in by.values() if v.get(b)]


def yardsticks(base: EvaluationScenario) -> None:
    """The headline scenario (transducer, holding test) with the yardsticks."""
    sc = variant(base, strategies=["open_loop_max", "open_loop_80pct", "clinician",
                                   "feedforward_feedback", "oracle"])  # fmt: skip
    summary, _ = evaluate(sc)
    print(f"\n### {sc.name} with the yardsticks: {sc.population.size} patients\n")
    print("| strategy | standing time (s) median / p10 / worst | ratio to open_loop_max "
          "median / p10 / worst | charge per min (mC) |")  # fmt: skip
    print("|---|---|---|---|")
    for strategy, st in summary["summary"].items():
        print(
            f"| {strategy} | {fmt(st['standing_time_s'], ('median', 'p10', 'worst'), '.1f')} "
            f"| {fmt(st['ratio_to_open_loop_max'], ('median', 'p10', 'worst'), '.2f')} "
            f"| {fmt(st['charge_per_min_mc'], ('median',), '.0f')} |"
        )


def wearable(quick: bool) -> None:
    import statistics

    base = load_model(EvaluationScenario, WEARABLE)
    if quick:
        base = variant(base, population={"size": 8, "seed": base.population.seed},
                       duration_s=120.0)  # fmt: skip
    for label, share in NEEDS.items():
        leg = {**base.standing.leg.model_dump(), "walker_share": share}
        sc = variant(base, standing={**base.standing.model_dump(), "leg": leg})
        t0 = time.monotonic()
        summary, _ = evaluate(sc)
        took = time.monotonic() - t0
        print(f"\n### wearable sensors, {label}: {sc.population.size} patients, {took:.0f} s\n")
        print("| strategy | standing time (s) median / p10 / worst | KM median (s) "
              "| ratio to open_loop_max median / p10 / worst | RMS (%) median (tail) "
              "| charge per min (mC) | buckled / censored / refused |")  # fmt: skip
        print("|---|---|---|---|---|---|---|")
        for strategy, st in summary["summary"].items():
            tail = st["rms_tail_pct"]["median"]
            print(
                f"| {strategy} | {fmt(st['standing_time_s'], ('median', 'p10', 'worst'), '.1f')} "
                f"| {st['km_median_s'] if st['km_median_s'] is not None else '> run'} "
                f"| {fmt(st['ratio_to_open_loop_max'], ('median', 'p10', 'worst'), '.2f')} "
                f"| {fmt(st['rms_error_pct'], ('median',), '.1f')} "
                f"({'—' if tail is None else format(tail, '.0f')}) "
                f"| {fmt(st['charge_per_min_mc'], ('median',), '.0f')} "
                f"| {st['buckled']} / {st['censored']} / {st['refused']} |"
            )
        rows = summary["results"]
        ffb = summary["summary"]["feedforward_feedback"]["ratio_to_open_loop_max"]
        oracle = summary["summary"]["oracle"]["ratio_to_open_loop_max"]
        efficiency = statistics.median(_per_patient(rows, "feedforward_feedback", "oracle"))
        checks = [
            ("ffb / open_loop_max, median", ffb["median"], ">=", 1.3),
            ("ffb / open_loop_max, p10", ffb["p10"], ">=", 1.0),
            ("ffb / oracle, median", efficiency, ">=", 0.85),
            ("oracle / open_loop_max, worst", oracle["worst"], ">=", 1.0),
            ("oracle / open_loop_max, median (the headroom)", oracle["median"], ">=", 1.3),
        ]
        forecast = summary["summary"]["feedforward_feedback"]["forecast_error_pct"]
        if forecast["median"] is not None:
            checks.append(("ffb forecast error 30 s before the end, median (%)",
                           forecast["median"], "<=", 15.0))  # fmt: skip
            print(f"\nffb forecast error 30 s before the end (%): median {forecast['median']:.1f}, "
                  f"p90 {forecast['p90']:.1f}, worst {forecast['worst']:.1f} "
                  f"({forecast['n']} stands that ended)")  # fmt: skip
        print("\n| target | value | goal | met |")
        print("|---|---|---|---|")
        for what, value, op, goal in checks:
            met = value >= goal if op == ">=" else value <= goal
            print(f"| {what} | {value:.2f} | {op} {goal:g} | {'yes' if met else 'NO'} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", default="headline,sensors,noise,bound,speed")
    parser.add_argument("--quick", action="store_true", help="8 patients, 120 s (smoke run)")
    parser.add_argument("--no-figures", action="store_true")
    args = parser.parse_args()
    base = load_model(EvaluationScenario, SCENARIO)
    if args.quick:
        base = variant(base, population={"size": 8, "seed": base.population.seed},
                       duration_s=120.0, trace_patient=0)  # fmt: skip
    figures = not args.no_figures and not args.quick
    parts = set(args.only.split(","))
    if "headline" in parts:
        headline(base, FIGURES / "evaluation-population.png" if figures else None)
    if "sensors" in parts:
        sensors(base)
    if "noise" in parts:
        noise(base, FIGURES / "evaluation-noise.png" if figures else None)
    if "bound" in parts:
        bound(base)
    if "speed" in parts:
        speed(base)
    if "wearable" in parts:
        yardsticks(base)
        wearable(args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
