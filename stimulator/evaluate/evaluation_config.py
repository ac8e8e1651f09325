"""The standing-evaluation scenario (``kind: evaluation_scenario``,
schema_version 2), format in docs/controllers.md; examples in
configs/evaluations/."""

from __future__ import annotations

import math
from typing import Literal, Self

from pydantic import Field, model_validator

from control.intensity import STRATEGIES
from hal.config_loader import FrozenModel
from hal.hardware_limits import CURRENT_MA
from stimulator.evaluate.evaluation_baselines import EvalStrategy

# The population the shipped controller gains were chosen on
# (bench/train_gains.py). An evaluation on it would grade the gains on the
# patients they were fitted to, so it is refused.
TRAINING_POPULATION_SEED = 1000
TRAINING_POPULATION_SIZE = 20

# sim.population.DRIFTING (the layers keep stimulator/ from importing sim/;
# tests/test_evaluation.py checks the two lists agree).
DRIFTING_TRAITS = (
    "threshold_ma",
    "slope_per_ma",
    "midpoint_ma",
    "strength",
    "fatigue_rate",
    "oxidative_capacity",
    "recovery_rate",
    "mwave_ptp_mv",
    "electrode_impedance_kohm",
)
MAX_DRIFT_PCT = 50.0

MismatchParameter = Literal[
    "threshold_ma",
    "slope_per_ma",
    "midpoint_ma",
    "max_force_n",
    "tau_fatigue_s",
    "floor",
    "tau_recovery_s",
    "walker_share",
    "posture_offset_deg",
    "quad_moment_arm_m",
]
SensorKind = Literal["force", "knee_angle", "emg", "handle_load", "insole_load", "knee_moment"]


class Stimulation(FrozenModel):
    frequency_hz: float = Field(20.0, ge=10.0, le=50.0)
    pulse_width_us: int = Field(300, ge=100, le=300)
    ceiling_ma: float = Field(220.0, gt=30.0, le=CURRENT_MA.hi)


class LegOverrides(FrozenModel):
    body_mass_kg: float = Field(70.0, ge=30.0, le=150.0)
    walker_share: float = Field(0.3, ge=0.0, le=0.8)


class Standing(FrozenModel):
    margin: float = Field(0.1, ge=0.0, le=1.0)
    warmup_s: float = Field(3.0, ge=0.5, le=30.0)
    leg: LegOverrides = LegOverrides()


class Disturbance(FrozenModel):
    """From t_s for duration_s: the left leg's share of the weight the walker
    does not take (the right leg has the rest), the walker's share of the
    body weight, and the lean (posture offset: the centre of mass this far
    behind the knee). Unset = as at setup."""

    t_s: float = Field(ge=0.0)
    duration_s: float = Field(gt=0.0, le=600.0)
    left_share: float | None = Field(None, ge=0.0, le=1.0)
    walker_share: float | None = Field(None, ge=0.0, le=0.8)
    posture_offset_deg: float | None = Field(None, ge=0.0, le=20.0)

    @model_validator(mode="after")
    def _something(self) -> Self:
        if (
            self.left_share is None
            and self.walker_share is None
            and self.posture_offset_deg is None
        ):
            raise ValueError("a disturbance needs left_share, walker_share or posture_offset_deg")
        return self


class RandomDisturbances(FrozenModel):
    """Weight shifts and walker-share changes at random times, drawn per
    patient (the same for every strategy): intervals exponential with mean
    ``every_s``, each lasting a uniform time in ``duration_s``, moving the
    left share by a uniform amount in ±``left_share_dev`` (the right leg
    takes the rest) and the walker share by ±``walker_share_dev``."""

    every_s: float = Field(20.0, ge=1.0, le=3600.0)
    duration_s: tuple[float, float] = (2.0, 5.0)
    left_share_dev: float = Field(0.1, ge=0.0, le=0.5)
    walker_share_dev: float = Field(0.0, ge=0.0, le=0.5)

    @model_validator(mode="after")
    def _durations(self) -> Self:
        lo, hi = self.duration_s
        if not 0.0 < lo <= hi <= 600.0:
            raise ValueError(f"duration_s {[lo, hi]}: need 0 < min <= max <= 600 s")
        return self


class Population(FrozenModel):
    size: int = Field(1, ge=1, le=500)
    seed: int = Field(0, ge=0)


class Dropout(FrozenModel):
    t_s: float = Field(ge=0.0)
    duration_s: float = Field(gt=0.0, le=600.0)


class SensorConfig(FrozenModel):
    kind: SensorKind
    noise_sd_pct: float = Field(0.0, ge=0.0, le=100.0)
    bias_pct: float = Field(0.0, ge=-50.0, le=50.0)
    delay_ms: float = Field(0.0, ge=0.0, le=1000.0)
    dropouts: list[Dropout] = Field(default_factory=list, max_length=50)
    dropout_rate_per_min: float = Field(0.0, ge=0.0, le=60.0)
    dropout_s: float = Field(1.0, gt=0.0, le=60.0)
    # A knee goniometer's in degrees (sim/sensors.py), instead of the pct's.
    noise_sd_deg: float | None = Field(None, ge=0.0, le=30.0)
    bias_deg: float | None = Field(None, ge=-30.0, le=30.0)
    drift_deg_per_min: float | None = Field(None, ge=-10.0, le=10.0)
    # A gain error drawn once per patient's sensor (sim/sensors.py).
    gain_sd_pct: float = Field(0.0, ge=0.0, le=100.0)

    @model_validator(mode="after")
    def _one_unit_each(self) -> Self:
        # A pct of 0 is the default, which a dumped scenario spells out: only
        # a nonzero pct beside its deg says the same thing twice.
        in_deg = [
            k
            for k in ("noise_sd_deg", "bias_deg", "drift_deg_per_min")
            if getattr(self, k) is not None
        ]
        if in_deg and self.kind != "knee_angle":
            raise ValueError(f"{', '.join(in_deg)}: for a knee_angle sensor only")
        for pct, deg in (("noise_sd_pct", "noise_sd_deg"), ("bias_pct", "bias_deg")):
            if getattr(self, pct) != 0.0 and getattr(self, deg) is not None:
                raise ValueError(f"{pct} and {deg} both given: give one of them")
        return self


class Mismatch(FrozenModel):
    """The controller's model and assumed leg off the calibrated / true
    values, per parameter, in percent; ``signs: random`` draws each
    parameter's direction per patient (seeded), ``given`` keeps the signs."""

    pct: dict[MismatchParameter, float] = Field(default_factory=dict)
    signs: Literal["given", "random"] = "random"

    @model_validator(mode="after")
    def _range(self) -> Self:
        for name, value in self.pct.items():
            if not (math.isfinite(value) and -50.0 <= value <= 50.0):
                raise ValueError(f"mismatch.pct.{name} = {value:g}: outside -50..50 %")
        return self


class CalibrationPlan(FrozenModel):
    fatigue_test_ma: float = Field(160.0, gt=30.0, le=CURRENT_MA.hi)
    fatigue_test_s: float = Field(90.0, ge=20.0, le=300.0)
    # The holding test (stimulator/evaluate/holding_test.py): the force that just
    # keeps the knees locked, measured standing on the calibration day, in
    # place of the one computed from the assumed leg.
    holding_test: bool = False
    holding_start_ma: float | None = Field(None, gt=30.0, le=CURRENT_MA.hi)


class ControllerConfig(FrozenModel):
    """Overrides of the trained gains (control/intensity.py,
    control/estimator.py, control/standing.py defaults); unset = trained."""

    kp: float | None = Field(None, ge=0.0, le=5.0)
    ki_per_s: float | None = Field(None, ge=0.0, le=20.0)
    max_rise_ma_per_s: float | None = Field(None, gt=0.0, le=2000.0)
    open_loop_margin: float | None = Field(None, ge=0.0, le=1.0)
    warn_s: float | None = Field(None, ge=0.0, le=300.0)
    knee_feedback: bool | None = None
    gain_drift_per_sqrt_s: float | None = Field(None, ge=0.0, le=1.0)
    force_noise_sd: float | None = Field(None, gt=0.0, le=2.0)
    emg_noise_sd: float | None = Field(None, gt=0.0, le=5.0)
    sensor_delay_ms: float | None = Field(None, ge=0.0, le=1000.0)
    knee_noise_deg: float | None = Field(None, gt=0.0, le=30.0)
    knee_deadband_deg: float | None = Field(None, ge=0.0, le=20.0)
    knee_kp_per_deg: float | None = Field(None, ge=0.0, le=1.0)
    knee_ki_per_deg_s: float | None = Field(None, ge=0.0, le=5.0)
    knee_kd_per_deg_s: float | None = Field(None, ge=0.0, le=1.0)
    knee_leak_s: float | None = Field(None, gt=0.0, le=600.0)
    knee_relief_per_s: float | None = Field(None, ge=0.0, le=0.5)
    feedback_filter_s: float | None = Field(None, gt=0.0, le=10.0)
    fatigue_pools: int | None = Field(None, ge=1, le=50)
    # The use-day operating-point anchor (control/knee_probe.py): probe
    # the level that holds the knee on the goniometer, stand above it.
    knee_probe: bool | None = None
    probe_margin: float | None = Field(None, ge=0.0, le=1.0)
    probe_rate_per_s: float | None = Field(None, gt=0.0, le=0.2)
    probe_reprobe_s: float | None = Field(None, gt=0.0, le=3600.0)
    probe_give_deg: float | None = Field(None, gt=0.0, le=10.0)
    # Where the EMG estimate's M-wave reference comes from: the first
    # standing pulses of the session, as the product takes it, or the
    # calibration day's fatigue test (issue 15's evaluations).
    emg_reference: Literal["session", "calibration_day"] = "session"


def _controllers() -> list[EvalStrategy]:
    return [*STRATEGIES]


class EvaluationScenario(FrozenModel):
    schema_version: Literal[2]
    kind: Literal["evaluation_scenario"]
    name: str = Field(min_length=1, max_length=64)
    plant: Literal["giat", "ding"]
    purpose: Literal["evaluation", "training"] = "evaluation"
    population: Population = Population()
    drift_pct: float | dict[str, float] = 0.0
    seed: int = Field(0, ge=0)
    duration_s: float = Field(300.0, ge=10.0, le=3600.0)
    stimulation: Stimulation = Stimulation()
    standing: Standing = Standing()
    disturbances: list[Disturbance] = Field(default_factory=list, max_length=100)
    random_disturbances: RandomDisturbances | None = None
    calibration: CalibrationPlan = CalibrationPlan()
    mismatch: Mismatch = Mismatch()
    strategies: list[EvalStrategy] = Field(default_factory=_controllers, min_length=1)
    sensor: SensorConfig | list[SensorConfig] = Field(
        default_factory=lambda: SensorConfig(kind="force")
    )
    controller: ControllerConfig = ControllerConfig()
    trace_patient: int = Field(0, ge=0)
    # Keep simulating after a knee buckles (the standing time is still the
    # first buckle): for the speed figure, which times whole runs.
    run_to_end: bool = False
    # Where each stand runs: ``harness`` (run_stand: the controllers and the
    # rig, period by period) or ``product_loop`` (run_stand_loop: the
    # virtual device firmware, the link, the host loop and its stance
    # control on one simulated clock; the same controllers, about 25 x the
    # CPU; the M-wave does not reach the loop there yet). ``fes evaluate
    # --through-loop`` sets it.
    stand: Literal["harness", "product_loop"] = "harness"

    @property
    def sensors(self) -> list[SensorConfig]:
        return list(self.sensor) if isinstance(self.sensor, list) else [self.sensor]

    @model_validator(mode="after")
    def _checks(self) -> Self:
        kinds = [s.kind for s in self.sensors]
        if len(set(kinds)) != len(kinds):
            raise ValueError(f"sensor: each kind at most once, got {kinds}")
        if not kinds:
            raise ValueError("sensor: at least one")
        drifts = self.drift_pct if isinstance(self.drift_pct, dict) else {"*": self.drift_pct}
        for name, value in drifts.items():
            if name != "*" and name not in DRIFTING_TRAITS:
                raise ValueError(
                    f"drift_pct.{name}: not a drifting trait ({', '.join(DRIFTING_TRAITS)})"
                )
            if not (math.isfinite(value) and 0.0 <= value <= MAX_DRIFT_PCT):
                raise ValueError(f"drift_pct = {value:g}: outside 0-{MAX_DRIFT_PCT:g} %")
        if self.plant == "ding" and any(v != 0 for v in drifts.values()):
            raise ValueError("drift_pct: the Ding plant has no virtual patients to drift (use 0)")
        if self.calibration.fatigue_test_ma > self.stimulation.ceiling_ma:
            raise ValueError(
                f"calibration.fatigue_test_ma {self.calibration.fatigue_test_ma:g} is above "
                f"the ceiling {self.stimulation.ceiling_ma:g}"
            )
        if self.calibration.holding_test and "knee_angle" not in kinds:
            raise ValueError(
                "calibration.holding_test needs a knee_angle sensor "
                f"(the scenario has {', '.join(kinds)})"
            )
        if "clinician" in self.strategies and not self.calibration.holding_test:
            raise ValueError(
                "strategies: clinician starts from the holding test's level "
                "(set calibration.holding_test: true)"
            )
        start = self.calibration.holding_start_ma
        if start is not None and start > self.stimulation.ceiling_ma:
            raise ValueError(
                f"calibration.holding_start_ma {start:g} is above the ceiling "
                f"{self.stimulation.ceiling_ma:g}"
            )
        for d in self.disturbances:
            if d.t_s + d.duration_s > self.duration_s:
                raise ValueError(
                    f"disturbance at {d.t_s:g} s runs past duration_s {self.duration_s:g}"
                )
        if self.trace_patient >= self.population.size:
            raise ValueError(
                f"trace_patient {self.trace_patient}: the population has "
                f"{self.population.size} (0-{self.population.size - 1})"
            )
        if self.purpose == "evaluation" and self.population.seed == TRAINING_POPULATION_SEED:
            raise ValueError(
                f"population.seed {TRAINING_POPULATION_SEED} is the training population the "
                "gains were chosen on: evaluate on another seed (or set purpose: training)"
            )
        return self
