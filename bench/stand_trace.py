"""One virtual patient's stand on one strategy, every few seconds: what the
standing controller believed against what the muscle did. For finding out
why a strategy stands as long as it does (docs/controllers.md, "What the
traces say").

    python bench/stand_trace.py [--scenario YAML] [--patient 0]
        [--strategy feedforward_feedback] [--every-s 3] [--drop-sensor emg]

Columns (left quadriceps): the current, the force the controller's model
predicts at it (its fatigue state x its capacity correction), the true
force, the task's true need, the capacity correction, the model's fatigue
state, the controller's target, the M-wave PTP it read and the force it
took from it (None: no reading), the knee reading. The harness's stand
(``run_stand``), so a 120 s trace costs about a second."""

from __future__ import annotations

import argparse
import bisect
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from control import standing as S  # noqa: E402
from hal.config_loader import load_model  # noqa: E402
from stimulator.evaluate import evaluation as E  # noqa: E402
from stimulator.evaluate.evaluation_config import EvaluationScenario  # noqa: E402

SCENARIO = ROOT / "configs" / "evaluations" / "wearable-train.yaml"


def _scenario(path: Path, drop: list[str]) -> EvaluationScenario:
    if not drop:
        return load_model(EvaluationScenario, path)
    data = yaml.safe_load(path.read_text())
    data["sensor"] = [s for s in data["sensor"] if s["kind"] not in drop]
    with tempfile.TemporaryDirectory() as tmp:
        edited = Path(tmp) / path.name
        edited.write_text(yaml.safe_dump(data))
        return load_model(EvaluationScenario, edited)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=SCENARIO)
    parser.add_argument("--patient", type=int, default=0)
    parser.add_argument("--strategy", default="feedforward_feedback")
    parser.add_argument("--every-s", type=float, default=3.0)
    parser.add_argument("--drop-sensor", action="append", default=[], metavar="KIND")
    args = parser.parse_args()
    sc = _scenario(args.scenario, args.drop_sensor)

    seen: dict[int, list[tuple[Any, ...]]] = {}
    step = S.StandingController.step

    def watched(self: S.StandingController, t_s: float, frame: S.SensorFrame) -> Any:
        out = step(self, t_s, frame)
        c = self.intensity
        at_ma = c.current_ma if frame.ptp_current_ma is None else frame.ptp_current_ma
        emg_n = (
            self.emg.estimate(frame.ptp_mv, at_ma)
            if self.emg is not None and frame.ptp_mv is not None
            else None
        )
        row = (t_s, c.current_ma, self._predicted_n(c.current_ma), c.capacity_gain, c.phi_hat,
               self.target_n, frame.ptp_mv, emg_n, frame.knee_deg)  # fmt: skip
        seen.setdefault(id(self), []).append(row)
        return out

    S.StandingController.step = watched  # type: ignore[method-assign]
    bench = E._bench(sc)
    cal = E.calibrate(sc, bench, args.patient)
    result = E.run_stand(sc, bench, cal, args.strategy, args.patient, trace=True)
    trace = result.trace
    assert trace is not None
    buckled = f" (buckled {result.buckled_leg})" if result.buckled else ""
    print(f"{sc.name} patient {args.patient} {args.strategy}: "
          f"standing {result.standing_time_s:.1f} s{buckled}")  # fmt: skip
    rows = next(iter(seen.values()), [])
    times = [r[0] for r in rows]

    def f(v: float | None, spec: str = ".0f") -> str:
        return "-" if v is None else format(v, spec)

    print("t_s  I_mA  model_N  true_N  need_N  gain   phi    target_N  ptp_mV  emg_N  knee_deg")
    t = 0.0
    while t <= result.standing_time_s:
        k = min(bisect.bisect_left(trace.t_s, t), len(trace.t_s) - 1)
        true_n, need_n = trace.force_n[k][0], trace.target_n[k][0]
        if rows:
            r = rows[min(bisect.bisect_left(times, t), len(rows) - 1)]
            print(f"{t:4.0f} {r[1]:5.0f} {r[2]:8.0f} {true_n:7.0f} {need_n:7.0f} {r[3]:6.3f} "
                  f"{r[4]:6.3f} {r[5]:9.0f} {f(r[6], '.2f'):>7} {f(r[7]):>6} "
                  f"{f(r[8], '.1f'):>8}")  # fmt: skip
        else:  # a yardstick: no standing controller of its own
            print(f"{t:4.0f} {trace.current_ma[k][0]:5.0f} {'-':>8} {true_n:7.0f} {need_n:7.0f}")
        t += args.every_s
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
