"""The standing controller of one quadriceps (issue 15): sensor readings in,
a current out. It never sees the plant, the true load or the true holding
force; what it knows is the clinic's: the calibrated muscle model, the
patient's body mass, the walker share and leg geometry assumed at setup
(``NominalLeg``), and which sensors it has.

* Target: the nominal holding force × (1 + margin), constant: weight shifts,
  a changed walker share and a lean are not announced. With the knee
  goniometer and ``knee_feedback``, a knee-angle loop raises the target when
  the knee unlocks (flexion beyond a deadband: proportional, integral and
  velocity terms, in fractions of the nominal target) and lets the raise
  leak away once it is locked again (and, if ``relief_per_s`` is set, probes
  below the nominal target while locked: the force just holding the knee is
  found, not assumed).
* Force: the intensity controller (control.intensity) inverts the model
  for the target. ``feedforward_feedback`` corrects the model's capacity with
  a Kalman filter on every force-like reading (control.estimator: the
  transducer and the EMG estimate, fused by their variances), and its PI
  acts on the filtered estimate, never on one raw sample; ``feedback`` has no
  fatigue model and its PI acts on a low-pass of the readings;
  ``feedforward`` uses no reading; open loop none at all.
* Dropout: readings that stop leave the estimate coasting on the model with
  the last correction (``sensor lost`` after 0.3 s, reported once), and the
  knee loop holding its integral: nothing jumps; when readings return the
  filters resume from where they are (bumpless).

``SensorFrame`` is all that crosses from the world into the controller per
period; the evaluation harness (stimulator/evaluate/evaluation.py) builds it from the
rig's sensor readings, and tests/test_standing_controller.py checks that the
controller cannot reach anything else."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

from control.controller_notices import ControllerNotice
from control.estimator import (
    CapacityEstimator,
    EmgCalibration,
    EmgForceEstimate,
    EstimatorSettings,
    KneeObserver,
)
from control.intensity import ControllerSettings, ControlOutput, IntensityController, Strategy
from control.knee_probe import KneeProbe, ProbeSettings
from control.muscle_model import FatigueModel, MuscleModel
from control.standing_forecast import Forecast, ForecastSettings, StandingForecast

GRAVITY = 9.81
SENSOR_KINDS = ("force", "knee_angle", "emg", "handle_load", "insole_load", "knee_moment")


@dataclass(frozen=True)
class SensorFrame:
    """One control period's readings; None = nothing (no such sensor,
    dropout, nothing measurable)."""

    force_n: float | None = None
    knee_deg: float | None = None
    ptp_mv: float | None = None
    # The current of the pulse the M-wave answered, when known (the
    # product: the M-wave arrives a few pulses after its pulse); None: the
    # present command.
    ptp_current_ma: float | None = None
    # The walker's handle load cells (N): this leg's side and the other's.
    handle_n: float | None = None
    other_handle_n: float | None = None
    # The pressure insole under this leg's foot (N): the load the leg carries.
    insole_n: float | None = None
    # The knee's extension moment needed now (N·m), from inverse statics.
    knee_moment_nm: float | None = None


@dataclass(frozen=True)
class NominalLeg:
    """What the clinic assumes about the patient's leg when setting up."""

    body_mass_kg: float
    walker_share: float
    shank_length_m: float
    quad_moment_arm_m: float
    posture_offset_deg: float
    load_share: float = 0.5
    # Measured standing on the calibration day (stimulator/evaluate/holding_test.py):
    # when set, it is the holding force, and the assumed geometry is not used.
    measured_holding_n: float | None = None

    @classmethod
    def measured(cls, holding_n: float) -> NominalLeg:
        """The holding test's result alone (the product's setup): the
        assumed geometry is never used then."""
        return cls(0.0, 0.0, 0.0, 1.0, 0.0, measured_holding_n=holding_n)

    def holding_force_n(self) -> float:
        if self.measured_holding_n is not None:
            return self.measured_holding_n
        weight = self.body_mass_kg * GRAVITY * (1.0 - self.walker_share) * self.load_share
        torque = weight * self.shank_length_m * math.sin(math.radians(self.posture_offset_deg))
        return torque / self.quad_moment_arm_m


# Defaults: chosen by bench/train_gains.py on the training population
# (configs/evaluations/population-train.yaml, seed 1000), 10 % noise on the
# force transducer and on the goniometer (3 deg). There the knee loop could
# not tell an unlocking knee from the noise in time and the training moved
# its deadband out to 20 deg (it acts only on a knee that is already lost).
# For a 1 deg goniometer (3 %) it chose deadband 2 deg, 0.3 per deg and a
# 1000 mA/s rise (``bench/train_gains.py --knee-noise-pct 3``): scenarios
# with such a sensor set them under ``controller:`` (standing-giat-emg.yaml).
@dataclass(frozen=True)
class KneeSettings:
    deadband_deg: float = 20.0  # flexion below this counts as a locked knee
    kp_per_deg: float = 0.3  # target raise (fraction of nominal) per degree beyond
    ki_per_deg_s: float = 0.1
    kd_per_deg_s: float = 0.005  # per deg/s of flexion velocity once unlocking
    leak_s: float = 20.0  # the integral's return to 0 while locked
    relief_per_s: float = 0.0  # probing below the nominal target while locked
    max_boost: float = 3.0  # up to the ceiling in effect: a buckling knee needs it all
    max_relief: float = 0.5
    sensor_timeout_s: float = 0.3


def trained_intensity() -> ControllerSettings:
    """The intensity controller behind the estimator: PI gains for the
    filtered force (bench/train_gains.py), gentler than the raw-sample
    defaults of control/intensity.py that control/loop.py keeps using."""
    return ControllerSettings(kp=0.05, ki_per_s=0.5, max_rise_ma_per_s=200.0)


@dataclass(frozen=True)
class LoadSettings:
    """The handle load cells' feed-forward (issue 26)."""

    arm_coupling: float = 0.5  # how far the arms follow a weight shift (assumed)
    filter_s: float = 0.15  # the load's low-pass: a step of the handles, not their noise
    hold_s: float = 5.0  # a lost reading's ratio leaks back to the set-up's over this
    # The handles may raise a leg's target, never lower it below the
    # set-up's: the arms push hardest when a knee gives, and a push read as
    # a lighter leg took force away from the knee that was going (a headline
    # patient fell at 7.5 s, stop 33). A lighter need is the probe's to find.
    min_ratio: float = 1.0
    max_ratio: float = 2.0
    # An insole weighs the leg itself, so a lighter reading is a lighter
    # leg, the arms' push included: it may lower the target, to this.
    insole_min_ratio: float = 0.5


@dataclass(frozen=True)
class MomentSettings:
    """The knee-moment estimate's feed-forward (stop 36): the holding force
    follows the measured need instead of the set-up's."""

    # Up fast, down slowly: a knee whose need rises must get it within a
    # load change's 0.3-1 s, one whose need falls loses nothing by waiting,
    # and a reading's noise then errs on the side of the knee.
    rise_s: float = 0.1
    fall_s: float = 1.0
    hold_s: float = 5.0  # a lost estimate leaks back to the set-up's holding force
    # A reading above this many times the set-up's moment is no reading (a
    # knee that could need that would have buckled).
    max_ratio: float = 4.0
    # The holding force never below this fraction of the set-up's: the
    # estimate's gain error is per patient, and one that reads low would
    # stand him on too little for the whole stand.
    min_ratio: float = 0.5


@dataclass(frozen=True)
class StandingSettings:
    margin: float = 0.1
    intensity: ControllerSettings = field(default_factory=trained_intensity)
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)
    knee: KneeSettings = field(default_factory=KneeSettings)
    knee_feedback: bool = True
    feedback_filter_s: float = 0.2  # ``feedback``'s low-pass of the readings
    # The feed-forward's fatigue law per motor-unit pool (control.muscle_model);
    # 1: the whole-muscle law the calibration fitted.
    fatigue_pools: int = 1
    # The M-wave as an upper bound on the force, never as evidence of a
    # stronger muscle: a falling M-wave (excitation failure) means less
    # force, but metabolic fatigue lowers the force with a steady M-wave
    # (measured on the virtual device: at 105 mA the force fell 40 % in 30 s
    # while the PTP stayed within 5 %; used both ways, the EMG held the
    # current flat and the knee buckled at 25 s, against 96 s on the model
    # alone, docs/controllers.md "In the product").
    emg_upper_bound: bool = True
    load: LoadSettings = field(default_factory=LoadSettings)
    moment: MomentSettings = field(default_factory=MomentSettings)
    forecast: ForecastSettings = field(default_factory=ForecastSettings)
    # The use-day operating-point anchor (control/knee_probe.py): off by
    # default; needs the knee loop's goniometer.
    probe: ProbeSettings = field(default_factory=ProbeSettings)


class StandingController:
    def __init__(
        self,
        model: MuscleModel,
        nominal: NominalLeg,
        ceiling_ma: float,
        strategy: Strategy,
        sensors: Iterable[str],
        settings: StandingSettings | None = None,
        emg: EmgCalibration | None = None,
        emg_reference_at_stance: bool = False,
    ) -> None:
        self.settings = s = settings or StandingSettings()
        self.sensors = frozenset(sensors)
        unknown = self.sensors - set(SENSOR_KINDS)
        if unknown:
            raise ValueError(f"sensors {sorted(unknown)}: allowed {', '.join(SENSOR_KINDS)}")
        if s.fatigue_pools != model.fatigue.pools:
            model = replace(model, fatigue=replace(model.fatigue, pools=s.fatigue_pools))
        self.model = model
        self.strategy = strategy
        self.holding_n = nominal.holding_force_n()
        self.margin = s.margin
        self.nominal_target_n = self.holding_n * (1.0 + s.margin)
        self.target_n = self.nominal_target_n
        closed = strategy in ("feedback", "feedforward_feedback")
        self.emg = (
            EmgForceEstimate(model, emg) if closed and emg and "emg" in self.sensors else None
        )
        # ``emg_reference_at_stance``: the EMG's reference comes later (the
        # product takes it from the session's first stance pulses, see
        # ``calibrate_emg``); the force path is planned for and waits.
        emg_later = emg_reference_at_stance and "emg" in self.sensors
        self.uses_force = closed and ("force" in self.sensors or self.emg is not None or emg_later)
        inner_model, inner_strategy = model, strategy
        if strategy == "feedback" and not self.uses_force:
            # Knee angle only: no force to feed back, no fatigue model to
            # plan with: the recruitment curve alone maps the knee loop's
            # target to a current.
            inner_model = replace(model, fatigue=FatigueModel(1e12, 1.0, 1.0))
            inner_strategy = "feedforward"
        self.intensity = IntensityController(inner_model, ceiling_ma, inner_strategy, s.intensity)
        # The standing time left: until the force that holds the knee (the
        # target without its margin) is out of the ceiling's reach.
        self.intensity.forecaster = StandingForecast(inner_model, s.forecast)
        # The capacity correction is two-sided only on a force transducer;
        # the M-wave's only lowers it (``emg_upper_bound``).
        self._forecast_trusts_gain = "force" in self.sensors or not s.emg_upper_bound
        self.capacity = (
            CapacityEstimator(s.estimator)
            if strategy == "feedforward_feedback" and self.uses_force
            else None
        )
        self.knee = (
            KneeObserver(s.estimator)
            if closed and s.knee_feedback and "knee_angle" in self.sensors
            else None
        )
        # The handle load cells: the target follows the leg's load (1: the
        # set-up's). Needs the body mass and the walker share assumed.
        # The knee's moment already carries the leg's load: with it the
        # handles and insoles do not scale the target again.
        self.moment = s.moment if closed and "knee_moment" in self.sensors else None
        self.setup_holding_n = self.holding_n
        self._moment_arm_m = nominal.quad_moment_arm_m
        loads = {"handle_load", "insole_load"} & self.sensors
        self.load = s.load if closed and self.moment is None and loads else None
        self.load_ratio = 1.0
        self._weight_n = nominal.body_mass_kg * GRAVITY
        self._nominal_leg_n = max(
            self._weight_n * (1.0 - nominal.walker_share) * nominal.load_share, 1e-6
        )
        if self.load is not None and self._weight_n <= 0:
            raise ValueError("handle_load and insole_load need the patient's body mass")
        # The knee-lock probe: the holding force found standing, on the
        # goniometer, replaces the set-up's (control/knee_probe.py).
        self.probe = KneeProbe(s.probe) if s.probe.enabled and self.knee is not None else None
        # The level the probe stands on, as the model's force fraction (set
        # when the first probe starts: from then on the probe owns the
        # current, through the intensity controller's override).
        self.stand_fraction: float | None = None
        self._probe_events: list[tuple[float, str]] = []
        self.boost = 0.0
        self.unlocking = False
        self._integral = 0.0
        self._knee_seen_s: float | None = None
        self._knee_lost = False
        self._filtered: float | None = None
        self._t: float | None = None

    @property
    def notices(self) -> list[ControllerNotice]:
        """What the controller told the clinician, typed (its intensity loop's)."""
        return self.intensity.notices

    @property
    def events(self) -> list[tuple[float, str]]:
        """The notices as (time, sentence), with the knee probe's."""
        if not self._probe_events:
            return self.intensity.events
        return sorted(self.intensity.events + self._probe_events)

    @property
    def ceiling_ma(self) -> float:
        return self.intensity.ceiling_ma

    def begin(self, t_s: float, current_ma: float | None = None) -> None:
        """Take the muscle over at ``current_ma`` (the level the programme
        reached: bumpless) or, by default, at what the strategy would
        command now."""
        self.intensity.begin(t_s, self.target_n, current_ma)
        self._t = t_s

    def follow(self, t_s: float, current_ma: float) -> None:
        """The programme commands the muscle (stand-up, a swing, the
        sit-down, a sensor fallback): the fatigue model tracks what is
        sent, so that taking over again is bumpless and planned with the
        muscle's true history."""
        self.intensity.follow(t_s, current_ma)
        self._t = t_s

    def set_margin(self, margin: float) -> None:
        """The clinician's adjustment while the controller stands the
        patient: more (or less) force above the holding force, not more
        current; the controller finds the current."""
        self.margin = margin
        self.nominal_target_n = self.holding_n * (1.0 + margin)

    def calibrate_emg(self, calibration: EmgCalibration) -> None:
        """The M-wave reference per recruited fraction, once known (the
        product takes it from the first stance pulses of the session)."""
        if "emg" in self.sensors and self.strategy in ("feedback", "feedforward_feedback"):
            self.emg = EmgForceEstimate(self.model, calibration)

    def capacity_n(self) -> float:
        """The force the muscle could give at the ceiling now, as the
        controller estimates it (model fatigue × the estimator's correction)."""
        ctrl = self.intensity
        recruited = ctrl.model.recruitment.fraction(ctrl.ceiling_ma)
        fraction = ctrl.fatigue.force_fraction(recruited)
        return ctrl.model.recruitment.max_force_n * fraction * ctrl.capacity_gain

    # ------------------------------------------------------------ readings
    def _force_readings(self, frame: SensorFrame) -> list[tuple[float, float]]:
        """(value, SD) of each force-like reading this period."""
        out: list[tuple[float, float]] = []
        sd_force = self.settings.estimator.force_noise_sd * self.nominal_target_n
        if "force" in self.sensors and frame.force_n is not None and math.isfinite(frame.force_n):
            out.append((frame.force_n, max(sd_force, 1e-3)))
        if self.emg is not None:
            at_ma = (
                self.intensity.current_ma if frame.ptp_current_ma is None else frame.ptp_current_ma
            )
            z = self.emg.estimate(frame.ptp_mv, at_ma)
            if z is not None:
                if self.settings.emg_upper_bound:
                    z = min(z, self._predicted_n(at_ma))
                sd = self.settings.estimator.emg_noise_sd * max(z, 0.05 * self.nominal_target_n)
                out.append((z, sd))
        return out

    def _predicted_n(self, current_ma: float) -> float:
        """The force the model (with its correction so far) expects at
        ``current_ma`` now."""
        ctrl = self.intensity
        fraction = ctrl.fatigue.force_fraction(ctrl.model.recruitment.fraction(current_ma))
        return ctrl.model.recruitment.max_force_n * fraction * ctrl.capacity_gain

    def _measured(self, t_s: float, dt: float, frame: SensorFrame) -> float | None:
        readings = self._force_readings(frame) if self.uses_force else []
        if self.capacity is not None:
            ctrl = self.intensity
            recruited = ctrl.model.recruitment.fraction(ctrl.current_ma)
            self.capacity.predict(t_s, ctrl.model.recruitment.max_force_n * ctrl.phi_hat, recruited)
            used = [self.capacity.update(t_s, z, sd) for z, sd in readings]
            ctrl.capacity_gain = self.capacity.gain
            return self.capacity.force_n(t_s) if any(used) else None
        if not readings:
            return None
        weights = [1.0 / (sd * sd) for _z, sd in readings]
        z = sum(w * v for w, (v, _sd) in zip(weights, readings, strict=True)) / sum(weights)
        if self._filtered is None:
            self._filtered = z
        else:
            a = 1.0 - math.exp(-dt / self.settings.feedback_filter_s) if dt > 0 else 0.0
            self._filtered += a * (z - self._filtered)
        return self._filtered

    def _load_loop(self, dt: float, frame: SensorFrame) -> None:
        """The leg's load feeds the target forward against what the set-up
        assumed: the insole's weight of the leg where it has one, else what
        the walker's handles do not carry, on this leg's share of it (read
        from the handles' difference with an assumed arm coupling,
        LoadSettings); a reading that is missing
        or implausible leaves the ratio where it is (and it leaks back to 1
        over ``hold_s``)."""
        k = self.load
        assert k is not None
        own, other = frame.handle_n, frame.other_handle_n
        ratio = None
        insole = frame.insole_n
        nominal = self._nominal_leg_n
        if insole is not None and math.isfinite(insole) and 0.1 * nominal < insole < 3.0 * nominal:
            # The leg weighed directly: the handles' guess of its share is
            # not needed.
            ratio = min(max(insole / nominal, k.insole_min_ratio), k.max_ratio)
        elif own is not None and other is not None and math.isfinite(own + other):
            total = own + other
            weight = self._weight_n
            if 0.0 <= total < 0.95 * weight and total > 1.0:
                share = 0.5 + (own - other) / (2.0 * k.arm_coupling * total)
                share = min(max(share, 0.2), 0.8)
                ratio = (weight - total) * share / self._nominal_leg_n
                ratio = min(max(ratio, k.min_ratio), k.max_ratio)
        if ratio is None:
            if dt > 0:
                self.load_ratio += (1.0 - self.load_ratio) * (1.0 - math.exp(-dt / k.hold_s))
            return
        a = 1.0 - math.exp(-dt / k.filter_s) if dt > 0 else 0.0
        self.load_ratio += a * (ratio - self.load_ratio)

    def _moment_loop(self, dt: float, frame: SensorFrame) -> None:
        """The holding force from the knee's measured moment (over the
        assumed quadriceps moment arm), low-passed; a reading that is missing
        or implausible leaves it where it is, and it leaks back to the
        set-up's over ``hold_s``."""
        k = self.moment
        assert k is not None
        setup = self.setup_holding_n
        moment = frame.knee_moment_nm
        arm = self._moment_arm_m
        need = None
        if moment is not None and math.isfinite(moment) and arm > 0:
            need = moment / arm
            # Below 0: the knee pushed into its stop (the C-posture), a
            # noisy reading of a need of nothing; far beyond the set-up's:
            # no knee that needed it would still be standing.
            if abs(need) > k.max_ratio * max(setup, 1.0):
                need = None
        if need is None:
            target, tau = setup, k.hold_s
        else:
            target = max(need, k.min_ratio * setup, 1.0)
            tau = k.rise_s if target > self.holding_n else k.fall_s
        a = 1.0 - math.exp(-dt / tau) if dt > 0 else 0.0
        self.holding_n += a * (target - self.holding_n)
        self.nominal_target_n = self.holding_n * (1.0 + self.margin)

    def _knee_loop(self, t_s: float, dt: float, reading_deg: float | None) -> None:
        assert self.knee is not None
        k = self.settings.knee
        valid = reading_deg is not None and math.isfinite(reading_deg)
        self.knee.update(t_s, reading_deg if valid else None)
        if valid:
            self._knee_seen_s = t_s
            if self._knee_lost:
                self._knee_lost = False
                self.events.append((round(t_s, 3), "knee angle back: knee loop resumed"))
        fresh = self._knee_seen_s is not None and t_s - self._knee_seen_s <= k.sensor_timeout_s
        if not fresh:
            self.unlocking = False
            if self._knee_seen_s is not None and not self._knee_lost:
                self._knee_lost = True
                self.events.append((round(t_s, 3), "knee angle lost: knee loop holds"))
            # Hold the integral; let the proportional part fade rather than drop.
            fade = math.exp(-dt / 0.3) if dt > 0 else 1.0
            self.boost = self._integral + (self.boost - self._integral) * fade
            return
        theta = self.knee.predicted_deg()
        excess = theta - k.deadband_deg
        if excess > 0:
            self._integral += k.ki_per_deg_s * excess * dt
        else:
            if self._integral > 0 and dt > 0:
                self._integral *= math.exp(-dt / k.leak_s)
            self._integral -= k.relief_per_s * dt
        self._integral = min(max(self._integral, -k.max_relief), k.max_boost)
        push = 0.0
        if excess > 0:
            push = k.kp_per_deg * excess + k.kd_per_deg_s * max(self.knee.velocity_deg_s, 0.0)
        self.boost = min(max(self._integral + push, -k.max_relief), k.max_boost)
        # A knee that is unlocking (beyond the deadband and still flexing)
        # must not be given less than it has now, whatever the force
        # estimate says: the load it needs grows with every degree.
        self.unlocking = excess > 0 and self.knee.velocity_deg_s > 0

    # ---------------------------------------------------------------- tick
    def step(self, t_s: float, frame: SensorFrame) -> ControlOutput:
        dt = 0.0 if self._t is None else max(0.0, t_s - self._t)
        self._t = t_s
        measured: float | None = None
        if self.strategy not in ("open_loop_constant", "open_loop_max", "feedforward"):
            measured = self._measured(t_s, dt, frame)
            if self.knee is not None:
                self._knee_loop(t_s, dt, frame.knee_deg)
        if self.load is not None:
            self._load_loop(dt, frame)
        if self.moment is not None:
            self._moment_loop(dt, frame)
        scale, hold = self._probe_loop(t_s, frame)
        self.target_n = self.nominal_target_n * self.load_ratio * scale * (1.0 + self.boost)
        self.intensity.plan_target_n = (
            self.nominal_target_n * self.load_ratio * (1.0 + max(self._integral, 0.0))
        )
        self.intensity.need_n = self.intensity.plan_target_n / (1.0 + self.margin)
        self.intensity.forecast_gain = (
            self.intensity.capacity_gain if self._forecast_trusts_gain else 1.0
        )
        self.intensity.hold_floor_ma = self.intensity.current_ma if self.unlocking or hold else 0.0
        return self.intensity.update(t_s, self.target_n, measured)

    def _probe_loop(self, t_s: float, frame: SensorFrame) -> tuple[float, bool]:
        """The knee-lock probe (control/knee_probe.py). Once it has started,
        the current is the model's for a force fraction found on the knee:
        the level that held × (1 + margin), carried forward by the model's
        fatigue law as a relative decline (the same force fraction needs
        more recruitment as φ̂ falls), raised by the knee loop's boost. The
        model's absolute force, its capacity correction and the PI are not
        used for it: near the steep part of the recruitment curve they are
        what is wrong. Returns (1, hold): the target is not scaled."""
        probe = self.probe
        if probe is None:
            return 1.0, False
        assert self.knee is not None
        ctrl = self.intensity
        curve = ctrl.model.recruitment
        # The knee loop not pushing (its integral may still be leaking away).
        ready = not self.unlocking and self.boost <= self._integral + 0.01
        reading = frame.knee_deg
        if reading is not None and not math.isfinite(reading):
            reading = None
        present = ctrl.fatigue.force_fraction(curve.fraction(ctrl.current_ma))
        base = present if self.stand_fraction is None else self.stand_fraction
        probes = probe.probes
        out = probe.update(t_s, reading, self.knee.velocity_deg_s, base, ctrl.current_ma, ready)
        margin = self.settings.probe.margin
        if probe.probes > probes and self.stand_fraction is None:
            # Bumpless: the probe starts from what the muscle gets now,
            # which has held the knee.
            self.stand_fraction = present
            self._integral = min(self._integral, 0.0)
        if out.anchor is not None:
            self.stand_fraction = out.anchor * (1.0 + margin)
            self._integral = min(self._integral, 0.0)
            self.boost = min(self.boost, 0.0)
        elif out.gave_unprobed and self.stand_fraction is not None:
            # The knee gave at the level it stood on: the need is above it.
            self.stand_fraction *= 1.0 + margin
        if out.event is not None:
            self._probe_events.append((round(t_s, 3), out.event))
        if self.stand_fraction is None:
            ctrl.override_ma = None
            return 1.0, out.hold
        wanted = self.stand_fraction * out.scale * (1.0 + self.boost)
        recruited = ctrl.fatigue.recruitment_for(wanted)
        r_max = curve.fraction(ctrl.ceiling_ma)
        current = ctrl.ceiling_ma if recruited >= r_max else curve.current_for(recruited)
        # Never below the programme's standing floor (the supervisor's rule,
        # kept here too: the probe does not rely on it).
        ctrl.override_ma = max(current, min(self.settings.probe.min_stance_ma, ctrl.ceiling_ma))
        return 1.0, out.hold

    def forecast(self) -> Forecast | None:
        """The last forecast of standing time left, with its band."""
        f = self.intensity.forecaster
        return None if f is None else f.last
