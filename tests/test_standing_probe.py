"""Issue 26: the knee-lock probe (control/knee_probe.py) on a scripted rig
whose need is known: it finds the level that holds the knee, catches a knee
that gives at once, goes back to the level that held when the goniometer
drops out, and never takes a standing quadriceps below min_stance_ma.
Simulated time, 20 Hz, seeded."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from control.estimator import EstimatorSettings
from control.knee_probe import KneeProbe, ProbePhase, ProbeSettings
from control.muscle_model import FatigueModel, MuscleModel, RecruitmentCurve
from control.standing import (
    KneeSettings,
    NominalLeg,
    SensorFrame,
    StandingController,
    StandingSettings,
)

CURVE = RecruitmentCurve(30.0, 0.02, 110.0, 450.0)
MODEL = MuscleModel(CURVE, FatigueModel(300.0, 0.3, 300.0))
NOMINAL = NominalLeg(70.0, 0.3, 0.45, 0.05, 5.0)  # 188.6 N holding force assumed
DT = 0.05
PROBE = ProbeSettings(enabled=True, rate_per_s=0.06, margin=0.15)


def probing_settings(probe: ProbeSettings = PROBE) -> StandingSettings:
    return StandingSettings(
        margin=0.3,
        estimator=EstimatorSettings(knee_noise_deg=0.3, knee_delay_s=0.02),
        knee=KneeSettings(deadband_deg=2.0, kp_per_deg=0.3),
        intensity=replace(StandingSettings().intensity, max_rise_ma_per_s=1000.0),
        probe=probe,
    )


@dataclass
class ScriptedKnee:
    """A muscle that is the controller's model (so its fatigue is what the
    model says) with a 0.1 s activation, on a knee that stays on its stop
    while the force holds ``need_n`` and flexes in proportion to the
    deficit when it does not (the arms stop it at 4 deg); the goniometer
    reads 1 deg straight, drifts -0.15 deg/min and has 0.3 deg of noise."""

    need_n: float
    seed: int = 0
    phi: float = 1.0
    r: float = 0.0
    knee_deg: float = 0.0
    t_s: float = 0.0
    rng: np.random.Generator = field(init=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def step(self, current_ma: float) -> float:
        target_r = CURVE.fraction(current_ma)
        self.r += (1 - math.exp(-DT / 0.1)) * (target_r - self.r)
        self.phi = MODEL.fatigue.step(self.phi, DT, self.r)
        force = CURVE.max_force_n * self.r * self.phi
        deficit = (self.need_n - force) / max(self.need_n, 1e-9)
        if deficit > 0:
            self.knee_deg = min(self.knee_deg + 40.0 * deficit * DT + 0.5 * DT, 4.0)
        else:
            self.knee_deg = max(self.knee_deg - 10.0 * DT, 0.0)
        self.t_s += DT
        return force

    def reading(self) -> float:
        drift = -0.15 * self.t_s / 60.0
        return self.knee_deg - 1.0 + drift + 0.3 * float(self.rng.standard_normal())


@dataclass
class Stand:
    t_s: list[float] = field(default_factory=list)
    current_ma: list[float] = field(default_factory=list)
    force_n: list[float] = field(default_factory=list)
    knee_deg: list[float] = field(default_factory=list)
    phase: list[ProbePhase] = field(default_factory=list)


def stand(
    ctrl: StandingController,
    knee: ScriptedKnee,
    seconds: float,
    dropout: tuple[float, float] | None = None,
) -> Stand:
    out = Stand()
    ctrl.begin(0.0)
    frame = SensorFrame()
    for k in range(round(seconds / DT)):
        t = k * DT
        current = ctrl.step(t, frame).current_ma
        force = knee.step(current)
        dropped = dropout is not None and dropout[0] <= t < dropout[1]
        frame = SensorFrame(knee_deg=None if dropped else knee.reading())
        assert ctrl.probe is not None
        out.t_s.append(t)
        out.current_ma.append(current)
        out.force_n.append(force)
        out.knee_deg.append(knee.knee_deg)
        out.phase.append(ctrl.probe.phase)
    return out


def controller(probe: ProbeSettings = PROBE) -> StandingController:
    return StandingController(
        MODEL, NOMINAL, 220.0, "feedforward_feedback", ["knee_angle"], probing_settings(probe)
    )


@pytest.mark.parametrize("need_n", [110.0, 150.0])
def test_the_probe_finds_the_level_that_holds_the_knee(need_n: float) -> None:
    """The set-up assumes 188.6 N × 1.3; the knee needs less. After the
    first probe the quadriceps stands within [1.0, 1.35] × the true need
    (the margin 15 %, the lookback's 1 s at 6 %/s and the activation lag),
    not at the set-up's 1.3 × 188.6 N, and the knee stays locked."""
    ctrl = controller()
    run = stand(ctrl, ScriptedKnee(need_n), 60.0)
    assert ctrl.probe is not None and ctrl.probe.anchors >= 1
    first = next(i for i, p in enumerate(run.phase) if p is ProbePhase.CATCHING)
    settled = [f for t, f in zip(run.t_s, run.force_n, strict=True) if run.t_s[first] + 3 <= t]
    settled = settled[: round(5 / DT)]  # the 5 s after the catch has settled
    assert need_n <= min(settled) and max(settled) <= 1.35 * need_n, (min(settled), max(settled))
    assert max(run.force_n[:20]) > 1.2 * 1.3 * need_n  # it started far above
    assert max(run.knee_deg) <= 4.0
    after = [d for t, d in zip(run.t_s, run.knee_deg, strict=True) if t > run.t_s[first] + 3]
    assert max(after[: round(5 / DT)]) == 0.0


def test_a_knee_that_gives_during_a_probe_is_caught_at_once() -> None:
    """The period after the probe sees the give the current rises, and it
    is not lowered again for the catch's hold."""
    ctrl = controller()
    run = stand(ctrl, ScriptedKnee(130.0), 40.0)
    k = next(i for i, p in enumerate(run.phase) if p is ProbePhase.CATCHING)
    assert run.phase[k - 1] is ProbePhase.PROBING
    assert run.current_ma[k] > run.current_ma[k - 1]
    hold = round(PROBE.catch_hold_s / DT)
    held = run.current_ma[k : k + hold]
    assert all(b >= a - 1e-9 for a, b in itertools.pairwise(held))
    assert any("knee probe: the knee gave" in text for _t, text in ctrl.events)


def test_a_goniometer_dropout_during_a_probe_returns_to_the_level_that_held() -> None:
    """The goniometer drops out 3 s into the first probe: the probe ends,
    the current goes back to where the probe started (the level that
    held), and nothing is lowered while the knee is not seen."""
    probe = replace(PROBE, rate_per_s=0.02)
    ctrl = controller(probe)
    dry = stand(controller(probe), ScriptedKnee(60.0), 60.0)
    start = next(i for i, p in enumerate(dry.phase) if p is ProbePhase.PROBING)
    t_drop = dry.t_s[start] + 3.0
    run = stand(ctrl, ScriptedKnee(60.0), t_drop + 3.0, dropout=(t_drop, t_drop + 3.0))
    k_drop = run.t_s.index(t_drop)
    started_ma = run.current_ma[start - 1]
    assert run.current_ma[k_drop] < started_ma - 1.0  # it was probing
    lost = k_drop + round(probe.sensor_timeout_s / DT) + 1
    assert run.phase[lost] is ProbePhase.WAITING
    # nothing lowered while the knee is not seen, and back at the level that
    # held once it is lost (the knee loop may raise it meanwhile: its
    # observer carries the last velocity through the timeout)
    assert min(run.current_ma[k_drop:]) >= run.current_ma[k_drop] - 1e-9
    assert min(run.current_ma[lost + 10 :]) >= started_ma - 1.0
    assert any("knee angle lost, back to the level that held" in e for _t, e in ctrl.events)


def test_a_probe_never_goes_below_min_stance() -> None:
    """A knee that never gives (the need 0: it is locked by posture) and a
    probe floor far below: the probe stops at the programme's 60 mA."""
    probe = replace(PROBE, floor_fraction=0.01, rate_per_s=0.1)
    ctrl = controller(probe)
    run = stand(ctrl, ScriptedKnee(0.0), 60.0)
    first = next(i for i, p in enumerate(run.phase) if p is ProbePhase.PROBING)
    assert min(run.current_ma[first:]) >= probe.min_stance_ma - 1e-9
    assert min(run.current_ma[first:]) <= probe.min_stance_ma + 5.0  # it did go down to it
    assert any("no give down to its floor" in e for _t, e in ctrl.events)


def test_the_give_is_read_bias_free() -> None:
    """A goniometer 5 deg off reads a locked knee at -5 deg: the probe's
    rise is measured from its own locked reading, so the same give is seen
    whatever the offset."""
    seen = []
    for offset in (0.0, -5.0, 5.0):
        p = KneeProbe(PROBE)
        t = 0.0
        for k in range(200):
            t = k * DT
            p.update(t, offset, 0.0, 1.0, 150.0, True)
        assert p.phase is ProbePhase.PROBING
        out = None
        for k in range(200, 240):
            t = k * DT
            out = p.update(t, offset + 0.1 * (k - 200), 2.0, 1.0, 150.0, True)
            if out.anchor is not None:
                break
        assert out is not None and out.anchor is not None
        seen.append(k)
    assert len(set(seen)) == 1


def test_probe_settings_out_of_range_are_refused() -> None:
    with pytest.raises(ValueError, match="rate_per_s"):
        ProbeSettings(rate_per_s=0.0)
    with pytest.raises(ValueError, match="margin"):
        ProbeSettings(margin=2.0)
