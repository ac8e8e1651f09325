"""Issue 15, the controller side: the state estimator converges on a step,
sensor dropout falls back bumplessly, and the controller reads sensor
readings only (never the plant, the true load or the true holding force)."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from control.estimator import CapacityEstimator, EstimatorSettings, KneeObserver
from control.muscle_model import FatigueModel, MuscleModel, RecruitmentCurve
from control.standing import (
    KneeSettings,
    NominalLeg,
    SensorFrame,
    StandingController,
    StandingSettings,
)

ROOT = Path(__file__).resolve().parent.parent
CURVE = RecruitmentCurve(30.0, 0.02, 110.0, 450.0)
MODEL = MuscleModel(CURVE, FatigueModel(60.0, 0.2, 300.0))
NOMINAL = NominalLeg(70.0, 0.3, 0.45, 0.05, 5.0)


class ModelMuscle:
    """A muscle that is the model times a gain, fatiguing as the model says,
    with a first-order activation: enough to exercise the controller."""

    def __init__(self, gain: float, rng: np.random.Generator, noise_n: float) -> None:
        self.gain, self.rng, self.noise_n = gain, rng, noise_n
        self.phi, self.r = 1.0, 0.0

    def step(self, current_ma: float, dt: float) -> float:
        target_r = CURVE.fraction(current_ma)
        self.r += (1 - math.exp(-dt / 0.1)) * (target_r - self.r)
        self.phi = MODEL.fatigue.step(self.phi, dt, self.r)
        return self.gain * CURVE.max_force_n * self.r * self.phi

    def read(self, force_n: float) -> float:
        return force_n + self.noise_n * float(self.rng.standard_normal())


# -------------------------------------------------------------- estimator
def test_the_capacity_estimate_converges_on_a_step() -> None:
    """The muscle is suddenly 30 % stronger than the model (a wrong
    calibration): with readings 10 % noisy the estimated gain is within 5 %
    of 1.3 after 10 s, and its variance has shrunk."""
    est = CapacityEstimator(EstimatorSettings(activation_s=1e-3))
    rng = np.random.default_rng(0)
    r = 0.5
    for k in range(200):
        t = k * 0.05
        est.predict(t, CURVE.max_force_n, r)
        true = 1.3 * CURVE.max_force_n * r
        est.update(t, true + 0.1 * 225.0 * rng.standard_normal(), 0.1 * 225.0)
    assert est.gain == pytest.approx(1.3, rel=0.05)
    assert est.var < 0.3**2 / 10


def test_the_knee_observer_converges_on_a_step_and_filters_noise() -> None:
    obs = KneeObserver(EstimatorSettings(knee_noise_deg=2.0, knee_accel_sd=0.5))
    rng = np.random.default_rng(1)
    est = []
    for k in range(400):
        true = 0.0 if k < 40 else 5.0  # the knee flexes 5 degrees at 2 s
        obs.update(k * 0.05, true + 2.0 * float(rng.standard_normal()))
        est.append(obs.angle_deg)
    assert np.mean(est[80:]) == pytest.approx(5.0, abs=0.3)  # there within 2 s
    assert np.std(est[200:]) < 0.5 * 2.0  # steadier than one reading


@pytest.mark.parametrize("true_activation_s", [0.03, 0.12, 0.3])
def test_a_take_over_transient_is_not_read_as_a_stronger_or_weaker_muscle(
    true_activation_s: float,
) -> None:
    """A stand starts: the recruitment steps from 0 to 0.6 and the muscle's
    force builds with its own activation time, which the model's 0.12 s gets
    only roughly. The readings of the transient must not move the estimated
    capacity far: the muscle is as modelled (gain 1). Found in review: a
    muscle activating in 0.03 s was read as 60 % stronger within 0.1 s, the
    feed-forward halved the current and one quadriceps went to 0 mA."""
    est = CapacityEstimator(EstimatorSettings(sensor_delay_s=0.02))
    rng = np.random.default_rng(4)
    r, dt, force, sd = 0.6, 0.05, 0.0, 0.1 * 225.0
    gains = []
    for k in range(40):
        t = k * dt
        est.predict(t, CURVE.max_force_n, r)
        force += (1 - math.exp(-dt / true_activation_s)) * (CURVE.max_force_n * r - force)
        est.update(t, force + sd * float(rng.standard_normal()), sd)
        gains.append(est.gain)
    # Read as stronger is the dangerous side (less current): within 25 %.
    # A muscle slower than the model looks weaker for a moment, which costs
    # some current, not a knee: within 30 %.
    assert min(gains) > 0.7 and max(gains) < 1.25, [round(g, 2) for g in gains[:8]]
    assert gains[-1] == pytest.approx(1.0, abs=0.1)


def test_a_spike_is_rejected_and_a_lasting_change_is_believed() -> None:
    est = CapacityEstimator(EstimatorSettings(activation_s=1e-3))
    for k in range(100):
        est.predict(k * 0.05, 450.0, 0.5)
        est.update(k * 0.05, 225.0, 5.0)
    est.predict(5.0, 450.0, 0.5)
    assert not est.update(5.0, 2000.0, 5.0)  # a loose cable's spike
    assert est.gain == pytest.approx(1.0, rel=0.02)
    for k in range(101, 160):  # the muscle really is weaker now
        est.predict(k * 0.05, 450.0, 0.5)
        est.update(k * 0.05, 150.0, 5.0)
    assert est.gain == pytest.approx(150.0 / 225.0, rel=0.05)


# ------------------------------------------------------------ controller
def run(ctrl: StandingController, muscle: ModelMuscle, seconds: float, drop: tuple[float, float]):  # type: ignore[no-untyped-def]
    """Close the loop; readings are None inside ``drop``."""
    currents, reading = [], None
    ctrl.begin(0.0)
    for k in range(int(seconds / 0.05)):
        t = k * 0.05
        out = ctrl.step(t, SensorFrame(force_n=reading))
        currents.append(out.current_ma)
        force = muscle.step(out.current_ma, 0.05)
        reading = None if drop[0] <= t < drop[1] else muscle.read(force)
    return currents


def test_sensor_dropout_falls_back_bumplessly_and_says_so() -> None:
    ctrl = StandingController(MODEL, NOMINAL, 220.0, "feedforward_feedback", ["force"])
    muscle = ModelMuscle(0.8, np.random.default_rng(2), 0.1 * ctrl.nominal_target_n)
    currents = run(ctrl, muscle, 30.0, (15.0, 20.0))
    events = [e for _t, e in ctrl.events]
    assert any("sensor lost" in e for e in events) and any("sensor back" in e for e in events)
    steps = [abs(b - a) for a, b in itertools.pairwise(currents)]
    k_lost, k_back = int(15.0 / 0.05), int(20.0 / 0.05)
    # no jump at the loss, the timeout, or the return: nothing beyond the
    # noise-driven ripple of the 10 s before (~2 mA a period), far below what
    # the rate limit would let through (10 mA a period)
    ripple = max(steps[k_lost - 200 : k_lost - 2])
    assert max(steps[k_lost - 2 : k_lost + 10]) <= 1.5 * ripple
    assert max(steps[k_back - 2 : k_back + 10]) <= 1.5 * ripple
    assert ripple < 5.0
    # and the coasting estimate kept the force near the target meanwhile
    assert abs(muscle.step(currents[-1], 0.0) - ctrl.target_n) < 0.1 * ctrl.target_n


def test_the_estimator_makes_feedback_tolerate_noise() -> None:
    """10 % force noise: the command through the estimator ripples far less
    than the same controller fed the raw samples (what buckled early in
    issue 15's review)."""
    from control.intensity import IntensityController

    ctrl = StandingController(MODEL, NOMINAL, 220.0, "feedforward_feedback", ["force"])
    noise = 0.1 * ctrl.nominal_target_n
    filtered = run(ctrl, ModelMuscle(1.0, np.random.default_rng(3), noise), 20.0, (math.inf,) * 2)
    raw_ctrl = IntensityController(MODEL, 220.0, "feedforward_feedback")
    muscle = ModelMuscle(1.0, np.random.default_rng(3), noise)
    raw_ctrl.begin(0.0, ctrl.target_n)
    raw, reading = [], None
    for k in range(400):
        current = raw_ctrl.update(k * 0.05, ctrl.target_n, reading).current_ma
        raw.append(current)
        reading = muscle.read(muscle.step(current, 0.05))
    ripple_filtered = float(np.std(np.diff(filtered[100:])))
    ripple_raw = float(np.std(np.diff(raw[100:])))
    assert ripple_filtered < 1.0
    assert ripple_raw > 3 * ripple_filtered


def test_the_knee_loop_raises_the_target_on_flexion_and_lets_go_when_locked() -> None:
    knee = KneeSettings(deadband_deg=2.0, kp_per_deg=0.3)  # a 1 deg goniometer's gains
    ctrl = StandingController(
        MODEL, NOMINAL, 220.0, "feedforward_feedback", ["knee_angle"], StandingSettings(knee=knee)
    )
    ctrl.begin(0.0)
    for k in range(40):
        ctrl.step(k * 0.05, SensorFrame(knee_deg=0.0))
    assert ctrl.target_n == pytest.approx(ctrl.nominal_target_n)
    for k in range(40, 60):
        ctrl.step(k * 0.05, SensorFrame(knee_deg=8.0))  # the knee unlocks
    raised = ctrl.target_n
    assert raised > 1.2 * ctrl.nominal_target_n
    for k in range(60, 60 + 20 * 120):
        ctrl.step(k * 0.05, SensorFrame(knee_deg=0.0))
    assert ctrl.target_n < ctrl.nominal_target_n * 1.05  # leaked back


# ------------------------------------------- the controller sees readings only
def test_the_frame_carries_readings_only() -> None:
    fields = {f.name: f.type for f in dataclasses.fields(SensorFrame)}
    assert fields == {
        "force_n": "float | None",
        "knee_deg": "float | None",
        "ptp_mv": "float | None",
        "ptp_current_ma": "float | None",
        "handle_n": "float | None",
        "other_handle_n": "float | None",
        "insole_n": "float | None",
        "knee_moment_nm": "float | None",
    }
    assert dataclasses.is_dataclass(SensorFrame) and SensorFrame.__dataclass_params__.frozen  # type: ignore[attr-defined]
    # the controller is built from the clinic's numbers and a list of kinds
    params = list(inspect.signature(StandingController).parameters)
    assert params == [
        "model",
        "nominal",
        "ceiling_ma",
        "strategy",
        "sensors",
        "settings",
        "emg",
        "emg_reference_at_stance",
    ]
    assert list(inspect.signature(StandingController.step).parameters) == ["self", "t_s", "frame"]


CONTROLLER_MODULES = ["control/standing.py", "control/estimator.py", "control/intensity.py",
                      "control/muscle_model.py", "control/ptp_force.py",
                      "control/standing_forecast.py"]  # fmt: skip


@pytest.mark.parametrize("module", CONTROLLER_MODULES)
def test_controller_modules_import_no_world(module: str) -> None:
    tree = ast.parse((ROOT / module).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module)
    forbidden = [
        m for m in imported if m.split(".")[0] in ("sim", "stimulator") or m == "hal.bench"
    ]
    assert not forbidden, forbidden


def test_the_harness_hands_the_controller_frames_built_from_readings() -> None:
    """In stimulator/evaluate/evaluation.py every ``.step(`` call on a controller
    passes a name bound only to ``frame_of(<sensor readings>)`` results (or
    empty frames): the truth objects never reach a controller."""
    tree = ast.parse((ROOT / "stimulator" / "evaluate" / "evaluation.py").read_text())
    run_stand = next(
        n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == "run_stand"
    )
    calls = [
        n
        for n in ast.walk(run_stand)
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr == "step"
    ]
    assert calls
    for call in calls:
        frame_arg = call.args[1]
        assert isinstance(frame_arg, ast.Subscript) and isinstance(frame_arg.value, ast.Name)
        name = frame_arg.value.id
        sources = [
            a.value
            for a in ast.walk(run_stand)
            if isinstance(a, ast.Assign)
            and any(isinstance(t, ast.Name) and t.id == name for t in a.targets)
        ]
        assert sources
        for src in sources:
            assert isinstance(src, ast.Tuple)
            for elt in src.elts:
                assert isinstance(elt, ast.Call) and isinstance(elt.func, ast.Name)
                assert elt.func.id in ("frame_of", "SensorFrame")
                if elt.func.id == "frame_of":
                    text = ast.unparse(elt.args[0])
                    assert text.startswith("step.readings"), text
                else:
                    assert not elt.args and not elt.keywords  # an empty frame


REPLAY = """
import sys, json
class Block:
    def find_spec(self, name, path=None, target=None):
        if name == "sim" or name.startswith("sim."):
            raise ImportError("the controller must not need sim/: " + name)
sys.meta_path.insert(0, Block())
from control.standing import SensorFrame
from stimulator.evaluate.evaluation import controllers_for, Calibration
from stimulator.evaluate.evaluation_config import EvaluationScenario
from control.muscle_model import MuscleModel, RecruitmentCurve, FatigueModel
data = json.load(open(sys.argv[1]))
sc = EvaluationScenario.model_validate(data["scenario"])
model = MuscleModel(RecruitmentCurve(**data["curve"]), FatigueModel(**data["fatigue"]))
cal = Calibration(model, None, {})
ctrls = controllers_for(sc, cal, data["strategy"], data["geometry"], 0)
out = []
for i, (t, left, right) in enumerate(data["frames"]):
    if i == 0:
        for c in ctrls: c.begin(t)
    frames = (SensorFrame(**left), SensorFrame(**right))
    out.append([ctrls[j].step(t, frames[j]).current_ma for j in range(2)])
json.dump(out, open(sys.argv[2], "w"))
"""


def test_the_controller_replays_from_frames_alone_without_sim(tmp_path: Path) -> None:
    """Record one stand's frames; replay them, with sim/ impossible to
    import, into controllers built from the calibration: every current is
    the same, bit for bit. Whatever the controller used, it was in the
    frames (readings) and the clinic's numbers, nothing else."""
    from stimulator.evaluate import evaluation as E
    from stimulator.evaluate.evaluation_config import EvaluationScenario

    sc = EvaluationScenario.model_validate(
        {
            "schema_version": 2,
            "kind": "evaluation_scenario",
            "name": "replay",
            "plant": "giat",
            "population": {"size": 1, "seed": 3},
            "drift_pct": 10,
            "duration_s": 20,
            "standing": {"margin": 0.2},
            "random_disturbances": {"every_s": 5},
            "mismatch": {"pct": {"max_force_n": 10, "walker_share": 10}},
            "sensor": [{"kind": "force", "noise_sd_pct": 10}, {"kind": "knee_angle"}],
        }
    )
    bench = E.open_standing_bench(sc)
    cal = E.calibrate(sc, bench, 0)
    log: list[tuple[float, SensorFrame, SensorFrame]] = []
    currents: list[tuple[float, float]] = []
    E.run_stand(sc, bench, cal, "feedforward_feedback", 0, frames_out=log, currents_out=currents)
    data = {
        "scenario": sc.model_dump(mode="json"),
        "strategy": "feedforward_feedback",
        "geometry": bench.leg_geometry(),
        "curve": dataclasses.asdict(cal.model.recruitment),
        "fatigue": dataclasses.asdict(cal.model.fatigue),
        "frames": [[t, dataclasses.asdict(a), dataclasses.asdict(b)] for t, a, b in log],
    }
    src, dst = tmp_path / "frames.json", tmp_path / "currents.json"
    src.write_text(json.dumps(data))
    subprocess.run([sys.executable, "-c", REPLAY, str(src), str(dst)], check=True, cwd=ROOT)
    replayed = json.loads(dst.read_text())
    assert [tuple(c) for c in replayed] == [tuple(c) for c in currents]
