"""``fes evaluate``: the standing task on a population of virtual patients
with each intensity strategy (docs/controllers.md, issue 15).

Per patient: the clinic's calibration on the **calibration-day** muscle
(recruitment ramp, fatigue test, PTP–force relation, each on a fresh
muscle), the controller's model and assumed leg then put off by the
scenario's per-parameter mismatch; then per strategy, the **use-day**
muscles (drifted by ``drift_pct``) of both legs stand the patient on the
standing rig: knees that move, loaded by the weight the walker does not
take, disturbed by weight shifts, walker-share changes and leans nobody
announces. Each leg's controller gets a ``SensorFrame`` of sensor readings
per period and nothing else (control/standing.py); the harness scores the
truth: standing time until a knee buckles, RMS error of the true force
against the true holding force × (1 + margin) over the whole stand
(saturation included), charge.

The rig comes from the entry-point group ``fes.standing_benches`` (sim/
registers ``giat`` and ``ding``), so nothing here imports sim/. Patients run
in parallel worker processes; progress goes to stderr."""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib.metadata import entry_points
from typing import Any, Literal, Protocol

import numpy as np

from control.calibration import CalibrationError
from control.controller_notices import WARNINGS, ControllerNotice, NoticeKind
from control.estimator import EmgCalibration
from control.intensity import ControllerSettings, Strategy
from control.muscle_model import FatigueModel, MuscleModel, RecruitmentCurve
from control.stance_control import EmgReference, StanceSettings
from control.standing import (
    NominalLeg,
    SensorFrame,
    StandingController,
    StandingSettings,
)
from hal.bench import BenchMuscle, BenchReading
from stimulator import exit_codes
from stimulator.evaluate.calibrate import (
    fatigue_record,
    ptp_record,
    recruitment_record,
    run_fatigue,
    run_ramp,
)
from stimulator.evaluate.evaluation_baselines import (
    ClinicianPolicy,
    ConstantLevel,
    EvalStrategy,
    Oracle,
)
from stimulator.evaluate.evaluation_config import Disturbance, EvaluationScenario
from stimulator.evaluate.holding_test import HoldingPlan, HoldingResult, run_holding_test

BENCH_GROUP = "fes.standing_benches"
TRACE_EVERY = 2  # pulses between trace samples
MAX_EVENTS = 12  # per result row
HOLDING_UNLOCK_DEG = 5.0  # the holding test's "a knee gives"


# ------------------------------------------------------------------ the rig
class LegTruthLike(Protocol):
    force_n: float
    knee_deg: float
    buckled: bool
    holding_n: float


class RigStepLike(Protocol):
    truth: Sequence[LegTruthLike]
    readings: Sequence[Mapping[str, float | None]]


class StandingRig(Protocol):
    standing: bool

    def set_load(
        self, walker_share: float, left_share: float, posture_offset_deg: float
    ) -> None: ...

    def pulse(self, t_s: float, currents_ma: tuple[float, float]) -> RigStepLike: ...


class StandingBench(Protocol):
    def describe(self, index: int) -> dict[str, Any]: ...

    def leg_geometry(self) -> dict[str, float]: ...

    def calibration_muscle(self, index: int, seed: int, **leg: float) -> BenchMuscle: ...

    def rig(
        self,
        index: int,
        leg: Mapping[str, float],
        sensors: list[Mapping[str, Any]],
        force_scale_n: float,
        frequency_hz: float,
        pulse_width_us: float,
        seed: int,
        day: Literal["calibration", "use"] = "use",
    ) -> StandingRig: ...


def standing_benches() -> list[str]:
    return sorted(ep.name for ep in entry_points(group=BENCH_GROUP))


def open_standing_bench(sc: EvaluationScenario) -> StandingBench:
    for ep in entry_points(group=BENCH_GROUP):
        if ep.name == sc.plant:
            bench: StandingBench = ep.load()(sc.population.seed, sc.drift_pct)
            return bench
    raise ValueError(f"no standing bench {sc.plant!r}; known: {standing_benches()}")


# -------------------------------------------------------------- calibration
@dataclass
class Calibration:
    model: MuscleModel
    emg: EmgCalibration | None
    report: dict[str, Any]
    holding_n: float | None = None  # from the holding test, if it ran


class _Recorder:
    """A bench muscle whose readings are kept: the fatigue test's M-waves
    give the EMG estimate its calibration-day reference."""

    def __init__(self, muscle: BenchMuscle) -> None:
        self.muscle = muscle
        self.ptp: list[float] = []

    @property
    def standing(self) -> bool:
        return self.muscle.standing

    @standing.setter
    def standing(self, value: bool) -> None:
        self.muscle.standing = value

    @property
    def load_share(self) -> float:
        return self.muscle.load_share

    @load_share.setter
    def load_share(self, value: float) -> None:
        self.muscle.load_share = value

    def pulse(self, t_s: float, current_ma: float, pulse_width_us: float) -> None:
        self.muscle.pulse(t_s, current_ma, pulse_width_us)

    def read(self, t_s: float) -> BenchReading:
        reading = self.muscle.read(t_s)
        self.ptp.append(math.nan if reading.ptp_mv is None else reading.ptp_mv)
        return reading

    def holding_force_n(self, load_share: float) -> float:
        return self.muscle.holding_force_n(load_share)


def calibrate(sc: EvaluationScenario, bench: StandingBench, index: int) -> Calibration:
    """The clinic's calibration on the calibration-day muscle, each routine
    on a fresh one."""
    stim, leg = sc.stimulation, sc.standing.leg.model_dump()
    base = 1_000_003 * sc.seed + 7919 * index
    ramp_muscle = bench.calibration_muscle(index, base + 1, **leg)
    rec = run_ramp(ramp_muscle, stim.ceiling_ma, stim.frequency_hz, stim.pulse_width_us)
    recorder = _Recorder(bench.calibration_muscle(index, base + 2, **leg))
    fat, ptp_fit, why_not = run_fatigue(
        recorder,
        rec.curve,
        sc.calibration.fatigue_test_ma,
        sc.calibration.fatigue_test_s,
        stim.frequency_hz,
        stim.pulse_width_us,
    )
    emg: EmgCalibration | None = None
    if ptp_fit is not None:
        ptp = np.array(recorder.ptp)
        start = int(np.argmax(ptp[: ptp.size // 3]))  # as run_fatigue normalises
        emg = EmgCalibration(
            ptp_fit, float(ptp[start]) / rec.curve.fraction(sc.calibration.fatigue_test_ma)
        )
    report = {
        "recruitment": recruitment_record(rec),
        "fatigue": fatigue_record(fat),
        "ptp_force": ptp_record(ptp_fit) if ptp_fit else {"refused": why_not},
    }
    holding: HoldingResult | None = None
    if sc.calibration.holding_test:
        holding = holding_test(sc, bench, index, base + 4, MuscleModel(rec.curve, fat.model))
        report["holding"] = holding.record()
    return Calibration(
        MuscleModel(rec.curve, fat.model),
        emg,
        report,
        None if holding is None else holding.holding_force_n,
    )


def scenario_rig(
    sc: EvaluationScenario,
    bench: StandingBench,
    index: int,
    seed: int,
    day: Literal["calibration", "use"],
) -> StandingRig:
    """Patient ``index`` on the standing rig with the scenario's leg,
    sensors and stimulation, on the given day."""
    stim = sc.stimulation
    return bench.rig(
        index,
        sc.standing.leg.model_dump(),
        [s.model_dump() for s in sc.sensors],
        task_force_scale_n(sc, bench.leg_geometry()),
        stim.frequency_hz,
        stim.pulse_width_us,
        seed,
        day=day,
    )


def holding_test(
    sc: EvaluationScenario,
    bench: StandingBench,
    index: int,
    seed: int,
    model: MuscleModel | None = None,
) -> HoldingResult:
    """The holding test standing on the calibration day: the calibration-day
    muscles, the scenario's sensors, the walker as set up, no disturbance."""
    stim = sc.stimulation
    rig = scenario_rig(sc, bench, index, seed, "calibration")
    start = sc.calibration.holding_start_ma
    # The goniometer's noise as the controller is told it (its data sheet):
    # the unlock mean spans enough readings that noise alone seldom crosses
    # the threshold (4 SD of the mean), and each level lasts 1.5 windows.
    knee_sd_deg = standing_settings(sc).estimator.knee_noise_deg
    window = max(6, math.ceil((4.0 * knee_sd_deg / HOLDING_UNLOCK_DEG) ** 2))
    plan = HoldingPlan(
        start_ma=0.9 * stim.ceiling_ma if start is None else start,
        warmup_s=sc.standing.warmup_s,
        unlock_deg=HOLDING_UNLOCK_DEG,
        unlock_window=window,
        dwell_s=max(1.0, 1.5 * window / stim.frequency_hz),
    )
    kinds = {s.kind for s in sc.sensors}
    # Without a transducer the calibrated model turns the level into a force.
    return run_holding_test(rig, plan, stim.frequency_hz, None if "force" in kinds else model)


# ----------------------------------------------------------------- mismatch
MODEL_PARAMETERS = (
    "threshold_ma",
    "slope_per_ma",
    "midpoint_ma",
    "max_force_n",
    "tau_fatigue_s",
    "floor",
    "tau_recovery_s",
)
LEG_PARAMETERS = ("walker_share", "posture_offset_deg", "quad_moment_arm_m")


def mismatch_factors(sc: EvaluationScenario, index: int) -> dict[str, float]:
    """Per parameter, the factor 1 ± pct/100 the controller's value is off
    by for this patient (random signs drawn per patient from its own seed)."""
    rng = np.random.default_rng([sc.population.seed, index, 15])
    signs = {
        name: (1.0 if rng.random() < 0.5 else -1.0) for name in MODEL_PARAMETERS + LEG_PARAMETERS
    }
    out: dict[str, float] = {}
    for name, pct in sc.mismatch.pct.items():
        sign = signs[name] if sc.mismatch.signs == "random" else 1.0
        out[name] = 1.0 + sign * pct / 100.0
    return out


def mismatched_model(model: MuscleModel, factors: Mapping[str, float]) -> MuscleModel:
    r, f = model.recruitment, model.fatigue
    g = {name: factors.get(name, 1.0) for name in MODEL_PARAMETERS}
    midpoint = r.midpoint_ma * g["midpoint_ma"]
    curve = RecruitmentCurve(
        min(r.threshold_ma * g["threshold_ma"], midpoint - 5.0),
        r.slope_per_ma * g["slope_per_ma"],
        midpoint,
        r.max_force_n * g["max_force_n"],
    )
    fatigue = FatigueModel(
        f.tau_fatigue_s * g["tau_fatigue_s"],
        min(0.95, f.floor * g["floor"]),
        f.tau_recovery_s * g["tau_recovery_s"],
        f.pools,
    )
    return MuscleModel(curve, fatigue)


def nominal_leg(
    sc: EvaluationScenario,
    geometry: Mapping[str, float],
    factors: Mapping[str, float],
    measured_holding_n: float | None = None,
) -> NominalLeg:
    """The leg as the clinic assumes it: the scenario's body mass and walker
    share, the rig's measured geometry, each off by its mismatch; and the
    holding force if the holding test measured it."""
    leg = sc.standing.leg
    return NominalLeg(
        measured_holding_n=measured_holding_n,
        body_mass_kg=leg.body_mass_kg,
        walker_share=min(0.95, leg.walker_share * factors.get("walker_share", 1.0)),
        shank_length_m=geometry["shank_length_m"],
        quad_moment_arm_m=geometry["quad_moment_arm_m"] * factors.get("quad_moment_arm_m", 1.0),
        posture_offset_deg=geometry["posture_offset_deg"] * factors.get("posture_offset_deg", 1.0),
    )


def standing_settings(sc: EvaluationScenario) -> StandingSettings:
    """The trained defaults with the scenario's overrides."""
    c = sc.controller
    base = StandingSettings()

    def pick(value: Any, default: Any) -> Any:
        return default if value is None else value

    intensity = base.intensity
    intensity = ControllerSettings(
        kp=pick(c.kp, intensity.kp),
        ki_per_s=pick(c.ki_per_s, intensity.ki_per_s),
        max_rise_ma_per_s=pick(c.max_rise_ma_per_s, intensity.max_rise_ma_per_s),
        max_fall_ma_per_s=intensity.max_fall_ma_per_s,
        open_loop_margin=pick(c.open_loop_margin, intensity.open_loop_margin),
        sensor_timeout_s=intensity.sensor_timeout_s,
        unreachable_error_pct=intensity.unreachable_error_pct,
        unreachable_after_s=intensity.unreachable_after_s,
        warn_s=pick(c.warn_s, intensity.warn_s),
        warn_reserve=intensity.warn_reserve,
    )
    e = base.estimator
    estimator = replace(
        e,
        gain_drift_per_sqrt_s=pick(c.gain_drift_per_sqrt_s, e.gain_drift_per_sqrt_s),
        force_noise_sd=pick(c.force_noise_sd, e.force_noise_sd),
        emg_noise_sd=pick(c.emg_noise_sd, e.emg_noise_sd),
        sensor_delay_s=pick(c.sensor_delay_ms, e.sensor_delay_s * 1000) / 1000,
        knee_noise_deg=pick(c.knee_noise_deg, e.knee_noise_deg),
        knee_delay_s=pick(c.sensor_delay_ms, e.knee_delay_s * 1000) / 1000,
    )
    k = base.knee
    knee = replace(
        k,
        deadband_deg=pick(c.knee_deadband_deg, k.deadband_deg),
        kp_per_deg=pick(c.knee_kp_per_deg, k.kp_per_deg),
        ki_per_deg_s=pick(c.knee_ki_per_deg_s, k.ki_per_deg_s),
        kd_per_deg_s=pick(c.knee_kd_per_deg_s, k.kd_per_deg_s),
        leak_s=pick(c.knee_leak_s, k.leak_s),
        relief_per_s=pick(c.knee_relief_per_s, k.relief_per_s),
    )
    p = base.probe
    probe = replace(
        p,
        enabled=pick(c.knee_probe, p.enabled),
        margin=pick(c.probe_margin, p.margin),
        rate_per_s=pick(c.probe_rate_per_s, p.rate_per_s),
        reprobe_s=pick(c.probe_reprobe_s, p.reprobe_s),
        give_deg=pick(c.probe_give_deg, p.give_deg),
    )
    return StandingSettings(
        margin=sc.standing.margin,
        intensity=intensity,
        estimator=estimator,
        knee=knee,
        knee_feedback=pick(c.knee_feedback, base.knee_feedback),
        feedback_filter_s=pick(c.feedback_filter_s, base.feedback_filter_s),
        fatigue_pools=pick(c.fatigue_pools, base.fatigue_pools),
        probe=probe,
    )


# ------------------------------------------------------------------ a stand
@dataclass
class Trace:
    t_s: list[float] = field(default_factory=list)
    current_ma: list[tuple[float, float]] = field(default_factory=list)
    force_n: list[tuple[float, float]] = field(default_factory=list)
    target_n: list[tuple[float, float]] = field(default_factory=list)  # the task's (truth)
    controller_target_n: list[tuple[float, float]] = field(default_factory=list)
    knee_deg: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class StandResult:
    patient: int
    strategy: EvalStrategy
    standing_time_s: float
    buckled: bool
    buckled_leg: str | None
    rms_error_pct: float | None  # true force vs the controller's own target
    need_error_pct: float | None  # true force vs the true holding force x (1 + margin)
    charge_mc: float
    sit_down_warning_s: float | None
    unreachable_s: float | None
    events: list[tuple[float, str]]
    trace: Trace | None = None
    rms_tail_pct: float | None = None  # after the ceiling stopped reaching the need
    ceiling_short_s: float | None = None  # when that happened
    censored: bool = False  # still standing at duration_s
    # |forecast - 30 s| / 30 s of the standing time left, 30 s before the end
    forecast_error_pct: float | None = None
    refused: str | None = None  # the calibration refused the patient: a failure

    @property
    def charge_per_min_mc(self) -> float:
        return 60.0 * self.charge_mc / max(self.standing_time_s, 1e-9)

    def row(self) -> dict[str, Any]:
        return {
            "patient": self.patient,
            "strategy": self.strategy,
            "standing_time_s": round(self.standing_time_s, 2),
            "buckled": self.buckled,
            "buckled_leg": self.buckled_leg,
            "rms_error_pct": None if self.rms_error_pct is None else round(self.rms_error_pct, 2),
            "need_error_pct": (
                None if self.need_error_pct is None else round(self.need_error_pct, 2)
            ),
            "charge_mc": round(self.charge_mc, 1),
            "charge_per_min_mc": round(self.charge_per_min_mc, 1),
            "sit_down_warning_s": self.sit_down_warning_s,
            "unreachable_s": self.unreachable_s,
            "events": [list(e) for e in self.events[:MAX_EVENTS]],
            "rms_tail_pct": None if self.rms_tail_pct is None else round(self.rms_tail_pct, 2),
            "ceiling_short_s": self.ceiling_short_s,
            "censored": self.censored,
            "refused": self.refused,
            "forecast_error_pct": (
                None if self.forecast_error_pct is None else round(self.forecast_error_pct, 1)
            ),
        }


def disturbances_for(sc: EvaluationScenario, index: int) -> list[Disturbance]:
    """The scenario's disturbances and this patient's random ones (seeded by
    patient: every strategy meets the same), in time order."""
    out = list(sc.disturbances)
    rd = sc.random_disturbances
    if rd is not None:
        rng = np.random.default_rng([sc.population.seed, index, 16])
        walker0 = sc.standing.leg.walker_share
        t = sc.standing.warmup_s + rng.exponential(rd.every_s)
        while t < sc.duration_s:
            duration = float(rng.uniform(*rd.duration_s))
            left = 0.5 + float(rng.uniform(-rd.left_share_dev, rd.left_share_dev))
            walker = walker0 + float(rng.uniform(-rd.walker_share_dev, rd.walker_share_dev))
            out.append(
                Disturbance(
                    t_s=float(t),
                    duration_s=min(duration, sc.duration_s - t),
                    left_share=min(max(left, 0.0), 1.0),
                    walker_share=min(max(walker, 0.0), 0.8) if rd.walker_share_dev else None,
                )
            )
            t += duration + rng.exponential(rd.every_s)
    return sorted(out, key=lambda d: d.t_s)


class LoadSchedule:
    """Load at time t from a sorted list of disturbances (later ones win
    where they overlap)."""

    def __init__(self, sc: EvaluationScenario, geometry: Mapping[str, float], index: int) -> None:
        self.walker0 = sc.standing.leg.walker_share
        self.lean0 = geometry["posture_offset_deg"]
        self.items = disturbances_for(sc, index)
        self._ends = [d.t_s + d.duration_s for d in self.items]
        self._first = 0  # items before it have ended

    def at(self, t_s: float) -> tuple[float, float, float]:
        """Times must not decrease between calls (finished items are skipped
        from then on)."""
        walker, left, lean = self.walker0, 0.5, self.lean0
        items = self.items
        while self._first < len(items) and self._ends[self._first] <= t_s:
            self._first += 1
        for d in items[self._first :]:
            if d.t_s > t_s:
                break
            if t_s < d.t_s + d.duration_s:
                walker = walker if d.walker_share is None else d.walker_share
                left = left if d.left_share is None else d.left_share
                lean = lean if d.posture_offset_deg is None else d.posture_offset_deg
        return walker, left, lean


def controllers_for(
    sc: EvaluationScenario,
    cal: Calibration,
    strategy: Strategy,
    geometry: Mapping[str, float],
    index: int,
) -> list[StandingController]:
    """Both legs' controllers, built from what the clinic has: the
    calibration (put off by the mismatch), the assumed leg, the sensor kinds."""
    factors = mismatch_factors(sc, index)
    model = mismatched_model(cal.model, factors)
    holding_n = cal.holding_n
    holding = cal.report.get("holding")
    if holding_n is not None and holding and "force" not in {s.kind for s in sc.sensors}:
        # The goniometer found the level; without a transducer the force at
        # it is the model's, and the controller's model is the one that
        # plans: its own force at the held level (its errors cancel there).
        held = float(holding["held_ma"])
        calibrated = cal.model.recruitment.force_n(held)
        if calibrated > 0:
            holding_n *= model.recruitment.force_n(held) / calibrated
    nominal = nominal_leg(sc, geometry, factors, holding_n)
    kinds = [s.kind for s in sc.sensors]
    settings = standing_settings(sc)
    # "session": the M-wave reference from the first standing pulses, as the
    # product takes it (control.stance_control.EmgReference, run_stand).
    session = sc.controller.emg_reference == "session"
    emg = None if session else cal.emg
    ctrls = [
        StandingController(
            model,
            nominal,
            sc.stimulation.ceiling_ma,
            strategy,
            kinds,
            settings,
            emg,
            emg_reference_at_stance=session and cal.emg is not None,
        )
        for _leg in range(2)
    ]
    return ctrls


FORECAST_LEAD_S = 30.0


def forecast_error_pct(
    forecasts: Sequence[tuple[float, float | None]], t_end: float
) -> float | None:
    """How far the controller's "standing time left", FORECAST_LEAD_S
    before the knee buckled, was from the FORECAST_LEAD_S that were left,
    in % of them (an infinite forecast counts as the run's length)."""
    at = t_end - FORECAST_LEAD_S
    if at < 0:
        return None
    near = [f for t, f in forecasts if t <= at]
    if not near or near[-1] is None:
        return None
    forecast = min(near[-1], t_end + 1.0)
    return 100.0 * abs(forecast - FORECAST_LEAD_S) / FORECAST_LEAD_S


class StandStrategy(Protocol):
    """A standing controller or a yardstick, as run_stand drives it."""

    target_n: float

    @property
    def events(self) -> list[tuple[float, str]]: ...
    @property
    def notices(self) -> list[ControllerNotice]: ...
    def begin(self, t_s: float) -> None: ...
    def step(self, t_s: float, frame: SensorFrame) -> Any: ...


def strategy_for(
    sc: EvaluationScenario,
    cal: Calibration,
    strategy: EvalStrategy,
    geometry: Mapping[str, float],
    index: int,
) -> list[StandStrategy]:
    """Both legs' controllers or yardsticks (stimulator.evaluate.evaluation_baselines)."""
    stim = sc.stimulation
    if strategy == "open_loop_80pct":
        return [ConstantLevel(0.8 * stim.ceiling_ma) for _leg in range(2)]
    if strategy == "clinician":
        held = (cal.report.get("holding") or {}).get("held_ma")
        if held is None:
            raise ValueError("strategy clinician needs calibration.holding_test: true")
        return [ClinicianPolicy(float(held), stim.ceiling_ma) for _leg in range(2)]
    if strategy == "oracle":
        curve = cal.model.recruitment
        return [Oracle(curve, stim.ceiling_ma, 1.0 / stim.frequency_hz) for _leg in range(2)]
    return list(controllers_for(sc, cal, strategy, geometry, index))


def frame_of(
    readings: Mapping[str, float | None], other: Mapping[str, float | None] | None = None
) -> SensorFrame:
    """The only thing the controller gets: the sensors' readings (and the
    other side's handle load cell, which the walker reports too)."""
    return SensorFrame(
        force_n=readings.get("force"),
        knee_deg=readings.get("knee_angle"),
        ptp_mv=readings.get("emg"),
        handle_n=readings.get("handle_load"),
        insole_n=readings.get("insole_load"),
        knee_moment_nm=readings.get("knee_moment"),
        other_handle_n=None if other is None else other.get("handle_load"),
    )


def task_force_scale_n(sc: EvaluationScenario, geometry: Mapping[str, float]) -> float:
    """The force sensor's scale: the nominal target without mismatch (what
    "10 % noise" is 10 % of)."""
    return nominal_leg(sc, geometry, {}).holding_force_n() * (1.0 + sc.standing.margin)


class StandScore:
    """The truth of one stand, scored per pulse period (whoever drives the
    stand: the evaluation's own loop or the product's): standing time until
    a knee buckles, RMS error of the true force against the controller's
    aim and against the true need, the tail past the point where the
    ceiling cannot reach the need, charge, the forecast once a second, an
    optional trace."""

    def __init__(self, sc: EvaluationScenario, trace: bool) -> None:
        self.ceiling_ma = sc.stimulation.ceiling_ma
        self.pulse_width_us = sc.stimulation.pulse_width_us
        self.margin = 1.0 + sc.standing.margin
        self.run_to_end = sc.run_to_end
        self.trace = Trace() if trace else None
        self.sq_error, self.sq_need, self.n_error, self.charge_nc = 0.0, 0.0, 0, 0.0
        self.sq_tail, self.n_tail = 0.0, 0
        self.forecasts: list[tuple[float, float | None]] = []  # (t, standing time left)
        self.unreachable_from: float | None = None  # the ceiling no longer reached the need
        self.buckled_leg: str | None = None
        self.t_end = 0.0
        self.periods = 0

    @property
    def done(self) -> bool:
        """A knee buckled and the scenario does not run on to the end."""
        return self.buckled_leg is not None and not self.run_to_end

    def forecast(self, t_s: float, told: Sequence[float | None]) -> None:
        known = [float(x) for x in told if x is not None]
        self.forecasts.append((t_s, min(known) if known else None))

    def period(
        self,
        t: float,
        currents: tuple[float, float],
        step: RigStepLike,
        aims: tuple[float, float],
        standing: bool,
    ) -> None:
        """One period starting at ``t`` with these currents; ``aims``: the
        controllers' targets (NaN: a baseline aims at nothing)."""
        k = self.periods
        self.periods += 1
        margin = self.margin
        if self.buckled_leg is None:
            self.charge_nc += (currents[0] + currents[1]) * self.pulse_width_us
        # A bench whose patient has no posture state stands upright throughout.
        upright = bool(getattr(step, "upright", True))
        if standing and self.buckled_leg is None:
            for leg, aim, ma in zip(step.truth, aims, currents, strict=True):
                need = leg.holding_n * margin
                aim = need if not math.isfinite(aim) else aim  # a baseline aims at nothing
                at_top = ma >= self.ceiling_ma - 1e-6 and leg.force_n < need
                if at_top and self.unreachable_from is None:
                    self.unreachable_from = t
                if self.unreachable_from is not None:
                    # Past the point where the ceiling cannot reach the need:
                    # no strategy could track there, reported apart.
                    self.sq_tail += ((leg.force_n - need) / need) ** 2 if need > 0 else 0.0
                    self.n_tail += 1
                    continue
                if aim <= 0.0 or not upright:
                    # In and out of the C-posture the knee's need is the
                    # posture's (0 while locked, a baseline's aim with it):
                    # the error counts while he stands upright.
                    continue
                self.sq_error += ((leg.force_n - aim) / aim) ** 2
                self.sq_need += ((leg.force_n - need) / need) ** 2 if need > 0 else 0.0
                self.n_error += 1
        tr = self.trace
        if tr is not None and k % TRACE_EVERY == 0:
            tr.t_s.append(round(t, 3))
            tr.current_ma.append((round(currents[0], 2), round(currents[1], 2)))
            tr.force_n.append(tuple(round(x.force_n, 1) for x in step.truth))  # type: ignore[arg-type]
            tr.target_n.append(tuple(round(x.holding_n * margin, 1) for x in step.truth))  # type: ignore[arg-type]
            tr.controller_target_n.append((round(aims[0], 1), round(aims[1], 1)))
            tr.knee_deg.append(tuple(round(x.knee_deg, 2) for x in step.truth))  # type: ignore[arg-type]
        if self.buckled_leg is None and (step.truth[0].buckled or step.truth[1].buckled):
            self.buckled_leg = "left" if step.truth[0].buckled else "right"
            self.t_end = t
        elif self.buckled_leg is None:
            self.t_end = t

    def result(
        self,
        index: int,
        strategy: EvalStrategy,
        period_s: float,
        events: list[tuple[float, str]],
        notices: Sequence[tuple[float, NoticeKind]],
    ) -> StandResult:
        """The row; ``notices`` are the controllers' (time, kind), read by
        kind, never from the sentences in ``events``."""
        warnings = [t for t, kind in notices if kind in WARNINGS]
        unreachable = [t for t, kind in notices if kind is NoticeKind.UNREACHABLE]
        buckled, t_end = self.buckled_leg, self.t_end
        n_error, n_tail = self.n_error, self.n_tail
        return StandResult(
            index,
            strategy,
            t_end + period_s,
            buckled is not None,
            buckled,
            100.0 * math.sqrt(self.sq_error / n_error) if n_error else None,
            100.0 * math.sqrt(self.sq_need / n_error) if n_error else None,
            self.charge_nc / 1e6,
            warnings[0] if warnings else None,
            unreachable[0] if unreachable else None,
            events,
            self.trace,
            rms_tail_pct=100.0 * math.sqrt(self.sq_tail / n_tail) if n_tail else None,
            ceiling_short_s=self.unreachable_from,
            censored=buckled is None,
            forecast_error_pct=forecast_error_pct(self.forecasts, t_end) if buckled else None,
        )


def run_stand(
    sc: EvaluationScenario,
    bench: StandingBench,
    cal: Calibration,
    strategy: EvalStrategy,
    index: int,
    trace: bool = False,
    frames_out: list[tuple[float, SensorFrame, SensorFrame]] | None = None,
    currents_out: list[tuple[float, float]] | None = None,
    legs: Sequence[StandStrategy] | None = None,
) -> StandResult:
    """``strategy``: a controller's, or one of the yardsticks of
    stimulator.evaluate.evaluation_baselines. ``legs``: both legs' strategies
    built by the caller instead (a bench experiment's; ``strategy`` names
    them in the row). A strategy with an ``observe`` method is given each
    leg's truth after every pulse, as the oracle is: a yardstick's or an
    experiment's privilege, never a standing controller's."""
    stim = sc.stimulation
    geometry = bench.leg_geometry()
    rig = scenario_rig(sc, bench, index, stand_seed(sc, index), "use")
    ctrls = list(legs) if legs is not None else strategy_for(sc, cal, strategy, geometry, index)
    # Never a StandingController's, whatever methods it grows: what it knows
    # comes in its SensorFrame only (tests/test_standing_controller.py).
    seeing = [
        None if isinstance(c, StandingController) else getattr(c, "observe", None) for c in ctrls
    ]
    references = [
        EmgReference(cal.emg.fit, StanceSettings().emg_reference_pulses)
        if isinstance(c, StandingController) and c.emg is None and c.uses_force and cal.emg
        else None
        for c in ctrls
    ]
    schedule = LoadSchedule(sc, geometry, index)
    frames = (SensorFrame(), SensorFrame())
    score = StandScore(sc, trace)
    n = round(sc.duration_s * stim.frequency_hz)
    for k in range(n):
        t = k / stim.frequency_hz
        walker, left, lean = schedule.at(t)
        rig.set_load(walker, left, lean)
        if k == 0:
            for c in ctrls:
                c.begin(t)
        if not rig.standing and t >= sc.standing.warmup_s:
            rig.standing = True
        if frames_out is not None:
            frames_out.append((t, frames[0], frames[1]))
        out = [ctrls[i].step(t, frames[i]) for i in range(2)]
        currents = (out[0].current_ma, out[1].current_ma)
        if k % round(stim.frequency_hz) == 0:
            score.forecast(t, [getattr(o, "seconds_left", None) for o in out])
        if currents_out is not None:
            currents_out.append(currents)
        aims = (ctrls[0].target_n, ctrls[1].target_n)
        step = rig.pulse(t, currents)
        for i, ctrl in enumerate(ctrls):
            observe = seeing[i]
            if observe is not None:
                observe(step.truth[i])
            ref, ptp = references[i], step.readings[i].get("emg")
            if ref is not None and rig.standing and ptp is not None and math.isfinite(ptp):
                assert isinstance(ctrl, StandingController)
                done = ref.add(ptp, ctrl.model.recruitment.fraction(currents[i]))
                if done is not None:
                    ctrl.calibrate_emg(done)
        frames = (
            frame_of(step.readings[0], step.readings[1]),
            frame_of(step.readings[1], step.readings[0]),
        )
        score.period(t, currents, step, aims, rig.standing)
        if score.done:
            break
    events = sorted(
        [(e[0], f"left: {e[1]}") for e in ctrls[0].events]
        + [(e[0], f"right: {e[1]}") for e in ctrls[1].events]
    )
    notices = sorted((n.t_s, n.kind) for c in ctrls for n in c.notices)
    return score.result(index, strategy, 1.0 / stim.frequency_hz, events, notices)


def stand_seed(sc: EvaluationScenario, index: int) -> int:
    """The use-day rig's seed of patient ``index`` (the same for every strategy)."""
    return 1_000_003 * sc.seed + 7919 * index + 3


# ------------------------------------------------------------ a population
@dataclass
class PatientResult:
    patient: int
    description: dict[str, Any]
    calibration: dict[str, Any] | None
    results: list[StandResult]
    refused: str | None = None


_BENCH: dict[str, StandingBench] = {}  # per worker process


def _bench(sc: EvaluationScenario) -> StandingBench:
    key = sc.model_dump_json()
    if key not in _BENCH:
        _BENCH.clear()
        _BENCH[key] = open_standing_bench(sc)
    return _BENCH[key]


def evaluate_patient(sc: EvaluationScenario, index: int) -> PatientResult:
    bench = _bench(sc)
    description = bench.describe(index)
    try:
        cal = calibrate(sc, bench, index)
    except CalibrationError as exc:
        # A patient the calibration refuses stands on no strategy: a
        # failure of each, never a patient left out of the statistics.
        failed = [
            StandResult(
                index, st, 0.0, False, None, None, None, 0.0, None, None, [], refused=str(exc)
            )
            for st in sc.strategies
        ]
        return PatientResult(index, description, None, failed, refused=str(exc))
    trace = index == sc.trace_patient
    if sc.stand == "product_loop":
        # Imported here: the loop's path builds on this module.
        from stimulator.evaluate.evaluation_loop import run_stand_loop

        results = [run_stand_loop(sc, bench, cal, st, index, trace) for st in sc.strategies]
    else:
        results = [run_stand(sc, bench, cal, st, index, trace=trace) for st in sc.strategies]
    return PatientResult(index, description, cal.report, results)


def _task(args: tuple[str, int]) -> PatientResult:
    sc = EvaluationScenario.model_validate_json(args[0])
    return evaluate_patient(sc, args[1])


Progress = Callable[[int, int, float], None]


def _quiet(_done: int, _total: int, _elapsed_s: float) -> None:
    return None


# ``fes evaluate``'s processes unless ``--jobs`` says: the cores this process
# may use, at most this many. Why at most 2: the budget (30 patients x
# 5 strategies x 400 s in 60 s) is set on 2 cores, the machines it runs on
# (.ci/run, the suite) have 2 shared by several sessions, and each worker is
# a forked copy of the bench (its compiled plant kernels and calibration),
# so a worker per core on a large machine is a choice, not a default. The
# rows are the same for any number (patients run whole, merged in order).
MAX_DEFAULT_JOBS = 2


def usable_cores() -> int:
    """The cores this process may run on (its affinity where the system
    says, as in a container or under taskset), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # no affinity on this system
        return max(1, os.cpu_count() or 1)


def default_workers() -> int:
    return min(MAX_DEFAULT_JOBS, usable_cores())


def run_population(
    sc: EvaluationScenario, workers: int | None = None, progress: Progress = _quiet
) -> list[PatientResult]:
    """Every patient, in ``workers`` processes (fork: the compiled plant
    kernels are inherited, not recompiled); results in patient order, the
    same as one process gives (a patient's stands run whole in one worker,
    seeded by the patient, and the results are sorted by patient), on either
    stand (the harness, the product's loop)."""
    workers = default_workers() if workers is None else workers
    total = sc.population.size
    t0 = time.monotonic()
    out: list[PatientResult] = []
    if workers <= 1 or total == 1:
        for i in range(total):
            out.append(evaluate_patient(sc, i))
            progress(len(out), total, time.monotonic() - t0)
        return out

    _warm_up(sc)
    payload = sc.model_dump_json()
    with worker_pool(min(workers, total)) as pool:  # no idle worker forked
        for result in pool.imap_unordered(_task, [(payload, i) for i in range(total)]):
            out.append(result)
            progress(len(out), total, time.monotonic() - t0)
    return sorted(out, key=lambda r: r.patient)


def worker_pool(workers: int) -> Any:
    """Fork: the compiled plant kernels are inherited, not recompiled.

    The workers are forked with SIGTERM at its default and SIGINT ignored
    (the parent's own handlers put back at once): a worker SIGTERMed by the
    pool's shutdown before its initializer ran still had the command's
    raising handler and printed a ``_Terminated`` traceback after a
    successful run. The initializer sets them again for a worker the pool
    forks later (one that replaces a worker that died)."""
    import multiprocessing as mp
    import signal

    saved = (
        signal.signal(signal.SIGTERM, signal.SIG_DFL),
        signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        return mp.get_context("fork").Pool(workers, initializer=_worker_signals)
    finally:
        signal.signal(signal.SIGTERM, saved[0])
        signal.signal(signal.SIGINT, saved[1])


def _worker_signals() -> None:
    """A forked worker inherits the command's handlers (stimulator.commands.cli
    raises on SIGTERM to print one line): the pool's own shutdown sends
    SIGTERM, which must end a worker quietly; Ctrl-C is the parent's."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _warm_up(sc: EvaluationScenario) -> None:
    """Compile (or load from numba's cache) the kernels once in the parent."""
    bench = _bench(sc)
    rig = bench.rig(0, sc.standing.leg.model_dump(), [], 100.0, 20.0, 300.0, 0)
    rig.pulse(0.0, (100.0, 100.0))


# ------------------------------------------------------------------ summary
def _stats(values: list[float], worst: str) -> dict[str, float | None]:
    if not values:
        return {"median": None, "p10": None, "p90": None, "worst": None, "n": 0}
    a = np.array(values, dtype=float)
    return {
        "median": round(float(np.median(a)), 3),
        "p10": round(float(np.percentile(a, 10)), 3),
        "p90": round(float(np.percentile(a, 90)), 3),
        "worst": round(float(a.min() if worst == "min" else a.max()), 3),
        "n": int(a.size),
    }


def km_median(times: list[tuple[float, bool]]) -> float | None:
    """The Kaplan-Meier median of (time, event) pairs (event False: still
    standing when the run ended); None if more than half never fell."""
    survival = 1.0
    at_risk = len(times)
    for t, event in sorted(times, key=lambda x: (x[0], not x[1])):
        if event:
            survival *= 1.0 - 1.0 / at_risk
            if survival <= 0.5:
                return round(t, 2)
        at_risk -= 1
    return None


def summarise(sc: EvaluationScenario, patients: list[PatientResult]) -> dict[str, Any]:
    rows = [r.row() for p in patients for r in p.results]
    by: dict[tuple[int, str], dict[str, Any]] = {(r["patient"], r["strategy"]): r for r in rows}
    for r in rows:
        ref = by.get((r["patient"], "open_loop_max"))
        r["ratio_to_open_loop_max"] = (
            round(r["standing_time_s"] / ref["standing_time_s"], 3)
            if ref and ref["standing_time_s"] > 0
            else None
        )
    summary: dict[str, Any] = {}
    for strategy in sc.strategies:
        mine = [r for r in rows if r["strategy"] == strategy]
        summary[strategy] = {
            "standing_time_s": _stats([r["standing_time_s"] for r in mine], "min"),
            "rms_error_pct": _stats(
                [r["rms_error_pct"] for r in mine if r["rms_error_pct"] is not None], "max"
            ),
            "need_error_pct": _stats(
                [r["need_error_pct"] for r in mine if r["need_error_pct"] is not None], "max"
            ),
            "charge_mc": _stats([r["charge_mc"] for r in mine], "max"),
            "charge_per_min_mc": _stats([r["charge_per_min_mc"] for r in mine], "max"),
            "ratio_to_open_loop_max": _stats(
                [
                    r["ratio_to_open_loop_max"]
                    for r in mine
                    if r["ratio_to_open_loop_max"] is not None
                ],
                "min",
            ),
            "rms_tail_pct": _stats(
                [r["rms_tail_pct"] for r in mine if r["rms_tail_pct"] is not None], "max"
            ),
            "forecast_error_pct": _stats(
                [r["forecast_error_pct"] for r in mine if r["forecast_error_pct"] is not None],
                "max",
            ),
            "buckled": sum(1 for r in mine if r["buckled"]),
            "censored": sum(1 for r in mine if r["censored"]),
            "refused": sum(1 for r in mine if r["refused"]),
            # Runs still standing at duration_s are censored, not failures at
            # duration_s: the Kaplan-Meier median says how long half stand.
            "km_median_s": km_median([(r["standing_time_s"], not r["censored"]) for r in mine]),
        }
    return {
        "scenario": sc.name,
        "plant": sc.plant,
        "population": sc.population.model_dump(),
        "drift_pct": sc.drift_pct,
        "sensors": [s.model_dump() for s in sc.sensors],
        "mismatch": sc.mismatch.model_dump(),
        "duration_s": sc.duration_s,
        "patients": [
            {
                "patient": p.patient,
                **p.description,
                "calibration": p.calibration,
                "refused": p.refused,
            }
            for p in patients
        ],
        "results": rows,
        "summary": summary,
    }


def evaluate(
    sc: EvaluationScenario, workers: int | None = None, progress: Progress = _quiet
) -> tuple[dict[str, Any], list[PatientResult]]:
    patients = run_population(sc, workers, progress)
    return summarise(sc, patients), patients


def table(summary: dict[str, Any]) -> str:
    sensors = ", ".join(f"{s['kind']} {s['noise_sd_pct']:g} %" for s in summary["sensors"])
    pop = summary["population"]
    lines = [
        f"{summary['scenario']} ({summary['plant']}, {pop['size']} patients seed {pop['seed']}, "
        f"drift {summary['drift_pct']} %, sensors: {sensors})",
        "| strategy | standing_time_s median / p10 / worst "
        "| ratio to open_loop_max median / p10 / worst | rms_error_pct median / p90 / worst "
        "| charge per standing min (mC) median | buckled | censored | refused |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def f(stats: dict[str, Any], keys: tuple[str, ...], fmt: str) -> str:
        if stats["median"] is None:
            return "—"
        return " / ".join(format(stats[k], fmt) for k in keys)

    for strategy, s in summary["summary"].items():
        lines.append(
            f"| {strategy} | {f(s['standing_time_s'], ('median', 'p10', 'worst'), '.1f')} "
            f"| {f(s['ratio_to_open_loop_max'], ('median', 'p10', 'worst'), '.2f')} "
            f"| {f(s['rms_error_pct'], ('median', 'p90', 'worst'), '.1f')} "
            f"| {f(s['charge_per_min_mc'], ('median',), '.0f')} "
            f"| {s['buckled']}/{s['standing_time_s']['n']} | {s['censored']} | {s['refused']} |"
        )
    return "\n".join(lines)


def plot(summary: dict[str, Any], patients: list[PatientResult], path: str, title: str) -> None:
    """The population (strip and box plots per strategy: standing time, ratio
    to open_loop_max, RMS error) and one patient's stand per strategy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    strategies = list(summary["summary"])
    rows = summary["results"]
    fig = plt.figure(figsize=(13, 10))
    grid = fig.add_gridspec(3, 3, height_ratios=[1, 1, 1])
    panels = [
        ("standing_time_s", "standing time (s)"),
        ("ratio_to_open_loop_max", "standing time / open_loop_max"),
        ("rms_error_pct", "RMS force error (%)"),
    ]
    rng = np.random.default_rng(0)
    for j, (key, label) in enumerate(panels):
        ax = fig.add_subplot(grid[0, j])
        data = [
            [r[key] for r in rows if r["strategy"] == s and r[key] is not None] for s in strategies
        ]
        ax.boxplot([d if d else [math.nan] for d in data], widths=0.5, showfliers=False)
        for i, d in enumerate(data):
            ax.scatter(i + 1 + rng.uniform(-0.15, 0.15, len(d)), d, s=8, alpha=0.6)
        ax.set_xticks(range(1, len(strategies) + 1))
        ax.set_xticklabels([s.replace("_", "\n") for s in strategies], fontsize=7)
        ax.set_ylabel(label)
        if key == "ratio_to_open_loop_max":
            ax.axhline(1.0, color="k", lw=0.8, ls=":")
    traced = next((p for p in patients if p.results and p.results[0].trace is not None), None)
    if traced is not None:
        ax_f = fig.add_subplot(grid[1, :])
        ax_k = fig.add_subplot(grid[2, :], sharex=ax_f)
        for r in traced.results:
            tr = r.trace
            assert tr is not None
            (line,) = ax_f.plot(tr.t_s, [f[0] for f in tr.force_n], lw=1, label=r.strategy)
            ax_k.plot(tr.t_s, [k[0] for k in tr.knee_deg], lw=1, color=line.get_color())
        first = traced.results[0].trace
        assert first is not None
        ax_f.plot(first.t_s, [x[0] for x in first.target_n], "k--", lw=1, label="task target")
        ax_f.set_ylabel(f"patient {traced.patient}: left quadriceps force (N)")
        ax_f.legend(fontsize=7, ncol=3)
        ax_k.set_ylabel("left knee flexion (deg)")
        ax_k.set_xlabel("time (s); each line ends where a knee buckled")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _stderr_progress(done: int, total: int, elapsed_s: float) -> None:
    print(f"fes evaluate: {done}/{total} patients ({elapsed_s:.0f} s)", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json
    from pathlib import Path

    from hal.config_loader import ConfigError, load_model

    parser = argparse.ArgumentParser(
        prog="fes evaluate", description="standing task with each intensity strategy"
    )
    parser.add_argument("scenario", type=Path, help="evaluation_scenario YAML")
    parser.add_argument("--out", type=Path, required=True, help="RESULT.json")
    parser.add_argument("--plot", action="store_true", help="also RESULT.png")
    parser.add_argument(
        "--jobs",
        "--workers",
        dest="jobs",
        type=int,
        default=None,
        metavar="N",
        help=f"patients in N processes at once, the rows the same for any N "
        f"(default: the usable cores, at most {MAX_DEFAULT_JOBS})",
    )
    parser.add_argument(
        "--through-loop",
        action="store_true",
        help="each stand through the product's host loop, link and virtual device "
        "(the scenario's stand: product_loop; about 20 x the CPU)",
    )
    args = parser.parse_args(argv)
    try:
        sc = load_model(EvaluationScenario, args.scenario)
    except ConfigError as exc:
        return exit_codes.config_failure(exc)
    if args.through_loop:
        sc = sc.model_copy(update={"stand": "product_loop"})
    try:
        if args.jobs is not None and args.jobs < 1:
            raise ValueError(f"--jobs {args.jobs}: at least 1")
        summary, patients = evaluate(sc, args.jobs, _stderr_progress)
    except ValueError as exc:
        print(f"fes evaluate: {exc}", file=sys.stderr)
        return 1
    refused = [p for p in patients if p.refused]
    for p in refused:
        print(
            f"fes evaluate: patient {p.patient}: calibration refused: {p.refused}", file=sys.stderr
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=1))
    print(table(summary))
    if args.plot:
        png = args.out.with_suffix(".png")
        plot(summary, patients, str(png), f"{sc.name}: {sc.plant}, {sc.population.size} patients")
        print(f"plot: {png}")
    print(f"result: {args.out}")
    return 0
