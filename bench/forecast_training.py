"""The forecast of standing time left, measured and fitted on the training
population (docs/controllers.md, "The forecast of standing time left").

    python bench/forecast_training.py [--scenario configs/evaluations/wearable-train.yaml]
        [--cache /tmp/forecast-train.pkl] [--workers 2]

Records feedforward_feedback's stands of every patient on the three needs
of the wearable tables (walker share 0.4, 0.5, 0.3): the sensor frames the
controllers got, the currents sent, and where each stand ended (the
evaluation's own ``run_stand``: nothing here reimplements it). The forecast
never changes the currents, so each forecaster is then measured by
replaying the recorded frames through fresh controllers that carry it
(the replay checks that its currents are the recorded ones). Printed: per
forecaster, ``forecast_error_pct`` median / p90 / within 15 %, split by
what answered 30 s before the end (the model's own forecast or the
survival part), what the forecast said over the last 60 s, and the fitted
prior over the fatigue-rate ratio κ.

A scenario whose ``purpose`` is not ``training`` is refused: the choices
are fitted here, never on an evaluation population."""

from __future__ import annotations

import argparse
import copy
import math
import pickle
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from control.controller_notices import WARNINGS  # noqa: E402
from control.muscle_model import WholeMuscleFatigue  # noqa: E402
from control.stance_control import EmgReference, StanceSettings  # noqa: E402
from control.standing import SensorFrame  # noqa: E402
from control.standing_forecast import (  # noqa: E402
    Forecast,
    ForecastSettings,
    StandingForecast,
    seconds_at_ceiling,
)
from hal.config_loader import load_model  # noqa: E402
from stimulator.evaluate import evaluation as E  # noqa: E402
from stimulator.evaluate.evaluation_config import EvaluationScenario  # noqa: E402

SCENARIO = ROOT / "configs" / "evaluations" / "wearable-train.yaml"
SHARES = (0.4, 0.5, 0.3)  # the wearable tables' needs
LEAD_S = E.FORECAST_LEAD_S


@dataclass
class Recorded:
    share: float
    index: int
    cal: E.Calibration | None
    frames: list[tuple[float, SensorFrame, SensorFrame]]
    currents: list[tuple[float, float]]
    end_s: float
    buckled: bool
    warning_s: float | None
    trace: E.Trace | None


def scenario_for(base: EvaluationScenario, share: float) -> EvaluationScenario:
    data = copy.deepcopy(base.model_dump())
    data["standing"]["leg"]["walker_share"] = share
    data["strategies"] = ["feedforward_feedback"]
    return EvaluationScenario.model_validate(data)


def _record(args: tuple[str, float, int]) -> Recorded:
    sc = EvaluationScenario.model_validate_json(args[0])
    share, index = args[1], args[2]
    bench = E._bench(sc)
    try:
        cal = E.calibrate(sc, bench, index)
    except E.CalibrationError:
        return Recorded(share, index, None, [], [], 0.0, False, None, None)
    frames: list[tuple[float, SensorFrame, SensorFrame]] = []
    currents: list[tuple[float, float]] = []
    r = E.run_stand(sc, bench, cal, "feedforward_feedback", index, True, frames, currents)
    return Recorded(
        share,
        index,
        cal,
        frames,
        currents,
        r.standing_time_s - 1.0 / sc.stimulation.frequency_hz,
        r.buckled,
        r.sit_down_warning_s,
        r.trace,
    )


def record(base: EvaluationScenario, workers: int) -> list[Recorded]:
    tasks = []
    for share in SHARES:
        payload = scenario_for(base, share).model_dump_json()
        tasks += [(payload, share, i) for i in range(base.population.size)]
    E._warm_up(scenario_for(base, SHARES[0]))
    out: list[Recorded] = []
    t0 = time.monotonic()
    with E.worker_pool(workers) as pool:
        for rec in pool.imap_unordered(_record, tasks):
            out.append(rec)
            print(f"{len(out)}/{len(tasks)} {time.monotonic() - t0:.0f} s", file=sys.stderr)
    return sorted(out, key=lambda r: (SHARES.index(r.share), r.index))


class Logged:
    """A forecaster's inputs as the controller gave them (``observe`` and
    ``forecast`` calls, in order), so that other forecasters are measured
    on them without the controller's replay."""

    def __init__(self, inner: StandingForecast) -> None:
        self.inner = inner
        self.calls: list[tuple[Any, ...]] = []
        self._charge, self._span = 0.0, 0.0

    @property
    def last(self) -> Forecast | None:
        return self.inner.last

    def observe(self, dt_s: float, recruited: float) -> None:
        self._charge += recruited * dt_s
        self._span += dt_s
        self.inner.observe(dt_s, recruited)

    def forecast(self, model: Any, state: Any, need_n: float, plan_n: float,
                 ceiling_ma: float, gain: float = 1.0) -> Forecast:  # fmt: skip
        self.calls.append((self._span, self._charge, model, state.copy(), need_n, plan_n,
                           ceiling_ma, gain))  # fmt: skip
        self._charge, self._span = 0.0, 0.0
        return self.inner.forecast(model, state, need_n, plan_n, ceiling_ma, gain)


@dataclass
class Replayed:
    rec: Recorded
    # Per leg: the forecast calls, each at the time of the period that made it.
    calls: list[list[tuple[float, tuple[Any, ...]]]]
    warning_s: float | None


def replay(base: EvaluationScenario, rec: Recorded) -> Replayed:
    """The recorded frames through fresh controllers whose forecasters are
    logged; their currents must be the recorded ones."""
    sc = scenario_for(base, rec.share)
    assert rec.cal is not None
    bench = E._bench(sc)
    ctrls = E.controllers_for(sc, rec.cal, "feedforward_feedback", bench.leg_geometry(), rec.index)
    logs = []
    for c in ctrls:
        inner = c.intensity.forecaster
        assert inner is not None
        log = Logged(inner)
        c.intensity.forecaster = log  # type: ignore[assignment]
        logs.append(log)
    cal = rec.cal
    refs = [
        EmgReference(cal.emg.fit, StanceSettings().emg_reference_pulses)
        if c.emg is None and c.uses_force and cal.emg else None
        for c in ctrls
    ]  # fmt: skip
    calls: list[list[tuple[float, tuple[Any, ...]]]] = [[], []]
    warmup = sc.standing.warmup_s
    for k, (t, f0, f1) in enumerate(rec.frames):
        if k == 0:
            for c in ctrls:
                c.begin(t)
        before = [len(log.calls) for log in logs]
        out = [ctrls[0].step(t, f0), ctrls[1].step(t, f1)]
        for i in range(2):
            if len(logs[i].calls) > before[i]:
                calls[i].append((t, logs[i].calls[-1]))
            assert abs(out[i].current_ma - rec.currents[k][i]) < 1e-6, (rec.index, t, i)
        if k + 1 < len(rec.frames):
            nxt = rec.frames[k + 1]
            for i, ref in enumerate(refs):
                ptp = (nxt[1], nxt[2])[i].ptp_mv
                if ref is not None and t >= warmup and ptp is not None and math.isfinite(ptp):
                    done = ref.add(ptp, ctrls[i].model.recruitment.fraction(rec.currents[k][i]))
                    if done is not None:
                        ctrls[i].calibrate_emg(done)
    warned = [n.t_s for c in ctrls for n in c.notices if n.kind in WARNINGS]
    return Replayed(rec, calls, min(warned) if warned else None)


Factory = Callable[[Any], Any]  # the controller's model -> a forecaster


@dataclass(frozen=True)
class Scored:
    share: float
    index: int
    end_s: float
    error_pct: float | None
    said_s: float | None  # the forecast LEAD_S before the end
    case: str  # what answered then: "model" or "survival"
    last_60: list[tuple[float, float]]  # (time before the end, forecast)


def score(rp: Replayed, make: Factory) -> Scored:
    """``make``'s forecaster fed the logged calls of both legs; the stand's
    forecast once a second is the legs' minimum, as ``fes evaluate`` takes it."""
    told: dict[float, list[tuple[float, str]]] = {}
    for leg in rp.calls:
        f = None
        for t, (span, charge, model, state, need, plan, ceiling, gain) in leg:
            if f is None:
                f = make(model)
            if span > 0:
                f.observe(span, charge / span)
            out = f.forecast(model, state.copy(), need, plan, ceiling, gain)
            told.setdefault(round(t, 3), []).append((out.seconds_left, getattr(out, "source", "?")))
    series = sorted((t, min(v)) for t, v in told.items())
    forecasts = [(t, left) for t, (left, _src) in series]
    end = rp.rec.end_s
    err = E.forecast_error_pct(forecasts, end) if rp.rec.buckled else None
    at = [x for x in series if x[0] <= end - LEAD_S]
    said, case = (at[-1][1][0], at[-1][1][1]) if at else (None, "?")
    last = [(round(end - t, 1), left) for t, (left, _s) in series if end - t <= 61.0]
    return Scored(rp.rec.share, rp.rec.index, end, err, said, case, last)


def summary(rows: list[Scored]) -> str:
    errs = sorted(r.error_pct for r in rows if r.error_pct is not None)
    if not errs:
        return "no stand ended"
    p90 = float(np.percentile(errs, 90))  # as the evaluation's summary
    within = sum(e <= 15.0 for e in errs)
    return (f"median {statistics.median(errs):.1f} %, p90 {p90:.1f} %, worst {errs[-1]:.0f} %, "
            f"within 15 %: {within} of {len(errs)}")  # fmt: skip


# The stop-32 forecast: the lower quartile of a flat log grid 0.7-12.
STOP_32 = ForecastSettings(
    kappa_max=12.0, kappa_points=20, prior_ln_sd=math.inf, quantile=0.25, band=None
)
WIDE = np.exp(np.linspace(math.log(0.2), math.log(20.0), 61))  # the hindsight grid


def hindsight_kappa(rp: Replayed) -> float | None:
    """The κ whose forecast (the model's law at τ × κ, propagated with the
    recruitment sent, at the ceiling), LEAD_S before the end, was the
    LEAD_S that were left: what a prior over κ is fitted to."""
    end = rp.rec.end_s
    if not rp.rec.buckled or end < LEAD_S:
        return None
    lefts = []
    for leg in rp.calls:
        states: list[WholeMuscleFatigue] = []
        left: list[float] | None = None
        for t, (span, charge, model, _state, need, _plan, ceiling, gain) in leg:
            if t > end - LEAD_S:
                break
            if not states:
                law = model.fatigue
                states = [WholeMuscleFatigue(replace(law, tau_fatigue_s=law.tau_fatigue_s * k,
                                                     pools=1)) for k in WIDE]  # fmt: skip
            for st in states:
                if span > 0:
                    st.step(span, charge / span)
            curve = model.recruitment
            need_f = need / (curve.max_force_n * max(gain, 1e-6))
            r_max = curve.fraction(ceiling)
            left = [seconds_at_ceiling(st, r_max, need_f) for st in states]
        if left is None:
            return None
        lefts.append(np.minimum(np.array(left), 1e4))
    both = np.minimum(*lefts)
    if both[0] >= LEAD_S:
        return float(WIDE[0])
    if both[-1] < LEAD_S:
        return float(WIDE[-1])
    j = int(np.argmax(both >= LEAD_S))
    ln = np.log(WIDE)
    frac = (LEAD_S - both[j - 1]) / (both[j] - both[j - 1])
    return float(math.exp(ln[j - 1] + (ln[j] - ln[j - 1]) * frac))


def future_force_bound(rec: Recorded) -> float | None:
    """The error of a forecaster that knows the muscle's true force at the
    ceiling to come but not the load to come: LEAD_S before the end it
    holds the true need of the last 5 s and answers when the true force at
    the ceiling first falls below it (the trace: bench truth, never the
    controller's)."""
    tr = rec.trace
    if tr is None or not rec.buckled or rec.end_s < LEAD_S:
        return None
    t = np.array(tr.t_s)
    force, aim = np.array(tr.force_n), np.array(tr.target_n)
    currents = np.array(tr.current_ma)
    margin = 1.3  # the wearable scenarios' (the trace's target is need x 1.3)
    at = rec.end_s - LEAD_S
    now = (t > at - 5.0) & (t <= at)
    lefts = []
    for leg in range(2):
        need = aim[now, leg].mean() / margin
        short = (t > at) & (currents[:, leg] >= currents.max() - 1e-6) & (force[:, leg] < need)
        lefts.append(t[short][0] - at if short.any() else rec.end_s + 1.0 - at)
    return 100.0 * abs(min(lefts) - LEAD_S) / LEAD_S


def report(base: EvaluationScenario, recs: list[Recorded], reps: list[Replayed]) -> None:
    kappas = [k for k in (hindsight_kappa(rp) for rp in reps) if k is not None]
    ln = np.log(kappas)
    print(f"\nhindsight κ of {len(kappas)} stands that ended: quantiles 10/25/50/75/90 % "
          f"{' / '.join(f'{x:.2f}' for x in np.percentile(kappas, [10, 25, 50, 75, 90]))}; "
          f"log-normal fit: ln mean {ln.mean():.2f}, ln SD {ln.std():.2f}")  # fmt: skip
    fitted = dict(prior_ln_mean=round(float(ln.mean()), 2), prior_ln_sd=round(float(ln.std()), 2))
    grid = dict(kappa_max=20.0, kappa_points=30, band=(0.1, 0.9))
    candidates: dict[str, ForecastSettings] = {"stop 32 (flat, lower quartile)": STOP_32}
    for q in (0.3, 0.4, 0.5, 0.6):
        candidates[f"fitted prior, posterior q {q}"] = ForecastSettings(
            **grid, **fitted, quantile=q
        )  # type: ignore[arg-type]
    candidates["fitted prior, q 0.5, model_kappa 1.1"] = ForecastSettings(
        **grid, **fitted, quantile=0.5, model_kappa=1.1
    )  # type: ignore[arg-type]
    candidates["the default (control/standing_forecast.py)"] = ForecastSettings()
    print("\n| forecaster | all stands | the model answered | the survival part answered |")
    print("|---|---|---|---|")
    chosen: list[Scored] = []
    for name, st in candidates.items():
        rows = [score(rp, lambda m, st=st: StandingForecast(m, st)) for rp in reps]
        by = {c: [r for r in rows if r.case == c] for c in ("model", "survival")}
        print(f"| {name} | {summary(rows)} | {summary(by['model'])} | {summary(by['survival'])} |")
        chosen = rows
    print("\nthe default's forecast over the last 60 s (s left: 60 / 45 / 30 / 15 / 5):")
    for r in chosen:
        if r.error_pct is None:
            continue
        said = []
        for before in (60.0, 45.0, 30.0, 15.0, 5.0):
            near = [left for b, left in r.last_60 if b >= before]
            said.append("—" if not near else ("inf" if math.isinf(near[-1]) else f"{near[-1]:.0f}"))
        print(f"  walker {r.share} patient {r.index:2d} end {r.end_s:6.1f} s ({r.case:8s}): "
              f"{' / '.join(said)}")  # fmt: skip
    bound = sorted(e for e in (future_force_bound(rec) for rec in recs) if e is not None)
    within = sum(e <= 15.0 for e in bound)
    print(f"\nbound (knows the true force at the ceiling to come, not the load): median "
          f"{statistics.median(bound):.1f} %, p90 {np.percentile(bound, 90):.1f} %, "
          f"within 15 %: {within} of {len(bound)}")  # fmt: skip


def evaluation_rows(path: Path, workers: int) -> None:
    """``fes evaluate``'s own ``forecast_error_pct`` of feedforward_feedback
    on the three needs of an evaluation scenario (the rows
    bench/evaluation_population.py prints as "ffb forecast error 30 s before
    the end", with feedforward_feedback alone: the forecast does not change
    the currents). Nothing is fitted here."""
    base = load_model(EvaluationScenario, path)
    for share in SHARES:
        t0 = time.monotonic()
        summary, _ = E.evaluate(scenario_for(base, share), workers=workers)
        st = summary["summary"]["feedforward_feedback"]["forecast_error_pct"]
        errs = [r["forecast_error_pct"] for r in summary["results"]
                if r["forecast_error_pct"] is not None]  # fmt: skip
        print(f"{base.name} walker {share}: median {st['median']}, p90 {st['p90']}, "
              f"worst {st['worst']}, within 15 %: {sum(e <= 15.0 for e in errs)} of {st['n']} "
              f"({time.monotonic() - t0:.0f} s)", flush=True)  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", type=Path, default=SCENARIO)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/forecast-train.pkl"))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--evaluation",
        type=Path,
        default=None,
        help="score an evaluation scenario's three needs instead (no fitting)",
    )
    args = parser.parse_args()
    if args.evaluation is not None:
        evaluation_rows(args.evaluation, args.workers)
        return 0
    base = load_model(EvaluationScenario, args.scenario)
    if base.purpose != "training":
        print(f"{args.scenario}: purpose {base.purpose}: fit on a training population only")
        return 2
    if args.cache.exists():
        recs = pickle.loads(args.cache.read_bytes())
    else:
        recs = record(base, args.workers)
        args.cache.write_bytes(pickle.dumps(recs))
    print(f"{len(recs)} stands recorded ({sum(r.cal is None for r in recs)} refused)")
    replays = args.cache.with_suffix(".replay.pkl")
    if replays.exists():
        reps = pickle.loads(replays.read_bytes())
    else:
        with E.worker_pool(args.workers) as pool:
            reps = [rp for rp in pool.map(_replay, [(base, r) for r in recs]) if rp is not None]
        replays.write_bytes(pickle.dumps(reps))
    report(base, recs, reps)
    return 0


def _replay(args: tuple[EvaluationScenario, Recorded]) -> Replayed | None:
    return None if args[1].cal is None else replay(*args)


if __name__ == "__main__":
    sys.exit(main())
