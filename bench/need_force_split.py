"""What the oracle's headroom is made of: the standing controller given one
piece of the truth at a time (bench-only strategies; the product's
controller never sees any of it).

    python bench/need_force_split.py [--patients 8] [--seconds 120]
        [--scenario YAML] [--drop-sensor KIND]

The oracle knows two things no wearable sensor measures here: the force the
knee needs now (its *need*: the load on the leg through the posture's lever)
and the force the quadriceps gives. Rows, each against open_loop_max per
patient (median / p10 / worst), on the harness's stand (``run_stand``):

* ``feedforward_feedback``: the product's controller on the scenario's sensors;
* ``... + the true need``: the same controller, its holding force set to the
  true need every pulse (margin 5 % and 15 %): a perfect knee-moment sensor;
* ``... + the true leg load``: its holding force scaled by the true load on the
  leg (margin 30 %): what ideal insoles would add (the lever stays assumed);
* ``oracle's law, the assumed need``: the oracle's fast law on the true force
  but the controller's assumed holding force × 1.3: a perfect force sensor;
* ``oracle``: both.

docs/controllers.md ("Stop 36: what the headroom is made of") has the table."""

from __future__ import annotations

import argparse
import statistics
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.scenario_edit import edited, quantile  # noqa: E402
from control.standing import SensorFrame, StandingController  # noqa: E402
from sim.bench_muscle import LegTruth  # noqa: E402
from stimulator.evaluate import evaluation as E  # noqa: E402
from stimulator.evaluate.evaluation_baselines import Oracle  # noqa: E402
from stimulator.evaluate.evaluation_config import EvaluationScenario  # noqa: E402

SCENARIO = ROOT / "configs" / "evaluations" / "wearable-train.yaml"


class GivenTruth:
    """A standing controller whose holding force is set from the truth
    before each step: ``need`` (the true holding force) or ``load`` (the
    set-up's holding force × the true load on the leg / the set-up's)."""

    def __init__(self, ctrl: StandingController, what: str, margin: float) -> None:
        self.ctrl, self.what, self.margin = ctrl, what, margin
        self.setup_holding_n = ctrl.holding_n
        self.setup_load_n = ctrl._nominal_leg_n
        ctrl.load = None  # the truth replaces the handles' feed-forward
        ctrl.set_margin(margin)
        self._truth: LegTruth | None = None

    @property
    def target_n(self) -> float:
        return self.ctrl.target_n

    @property
    def events(self) -> list[tuple[float, str]]:
        return self.ctrl.events

    @property
    def notices(self) -> Any:
        return self.ctrl.notices

    def begin(self, t_s: float) -> None:
        self.ctrl.begin(t_s)

    def observe(self, truth: LegTruth) -> None:
        self._truth = truth

    def step(self, t_s: float, frame: SensorFrame) -> Any:
        truth = self._truth
        if truth is not None and truth.load_n > 1.0:  # the knees carry the body
            if self.what == "need":
                self.ctrl.holding_n = max(truth.holding_n, 1.0)
            else:
                self.ctrl.holding_n = self.setup_holding_n * truth.load_n / self.setup_load_n
            self.ctrl.set_margin(self.margin)
        return self.ctrl.step(t_s, frame)


class AssumedNeedOracle(Oracle):
    """The oracle's law on the true force, aiming at the controller's
    assumed holding force (its margin 30 %) instead of the true need."""

    assumed_holding_n: float = 0.0

    def observe(self, truth: LegTruth) -> None:
        need = self.assumed_holding_n * 1.3 / (1.0 + self.margin)
        super().observe(truth._replace(holding_n=need))


Legs = Callable[[EvaluationScenario, Any, int], Sequence[Any]]


def _ffb(sc: EvaluationScenario, cal: Any, index: int) -> list[StandingController]:
    geometry = E._bench(sc).leg_geometry()
    return E.controllers_for(sc, cal, "feedforward_feedback", geometry, index)


def given(what: str, margin: float) -> Legs:
    return lambda sc, cal, index: [GivenTruth(c, what, margin) for c in _ffb(sc, cal, index)]


def assumed_need_oracle(sc: EvaluationScenario, cal: Any, index: int) -> list[Oracle]:
    holding = _ffb(sc, cal, index)[0].holding_n
    stim = sc.stimulation
    legs = []
    for _leg in range(2):
        o = AssumedNeedOracle(cal.model.recruitment, stim.ceiling_ma, 1.0 / stim.frequency_hz)
        o.assumed_holding_n = holding
        legs.append(o)
    return legs


ROWS: list[tuple[str, str, Legs | None]] = [
    ("open_loop_max", "open_loop_max", None),
    ("feedforward_feedback", "feedforward_feedback", None),
    ("ffb + the true need, margin 5 %", "feedforward_feedback", given("need", 0.05)),
    ("ffb + the true need, margin 15 %", "feedforward_feedback", given("need", 0.15)),
    ("ffb + the true leg load, margin 30 %", "feedforward_feedback", given("load", 0.3)),
    ("oracle's law, the assumed need", "oracle", assumed_need_oracle),
    ("oracle", "oracle", None),
]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=SCENARIO)
    parser.add_argument("--patients", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--drop-sensor", action="append", default=[], metavar="KIND")
    args = parser.parse_args()
    sc = edited(args.scenario, args.patients, args.seconds, drop=args.drop_sensor)
    bench = E._bench(sc)
    times: dict[str, list[float]] = {name: [] for name, _s, _l in ROWS}
    charge: dict[str, float] = dict.fromkeys(times, 0.0)
    for index in range(args.patients):
        cal = E.calibrate(sc, bench, index)
        for name, strategy, legs in ROWS:
            built = None if legs is None else legs(sc, cal, index)
            r = E.run_stand(sc, bench, cal, strategy, index, legs=built)  # type: ignore[arg-type]
            times[name].append(r.standing_time_s)
            charge[name] += r.charge_mc
        print(f"patient {index}: " + ", ".join(f"{v[-1]:.1f}" for v in times.values()),
              file=sys.stderr, flush=True)  # fmt: skip
    dropped = f", without {', '.join(args.drop_sensor)}" if args.drop_sensor else ""
    print(f"{sc.name}{dropped}: {args.patients} patients x {args.seconds:g} s (harness)\n")
    print("| strategy | standing time median (s) | ratio to open_loop_max median / p10 / worst "
          "| charge per standing minute (mC) |")  # fmt: skip
    print("|---|---|---|---|")
    base = times["open_loop_max"]
    for name, values in times.items():
        ratios = [v / b for v, b in zip(values, base, strict=True)]
        per_min = 60.0 * charge[name] / max(sum(values), 1e-9)
        print(f"| {name} | {statistics.median(values):.1f} | {statistics.median(ratios):.2f} / "
              f"{quantile(ratios, 0.1):.2f} / {min(ratios):.2f} | {per_min:.0f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
