"""State estimation for the standing controller (issue 15): what the
controller believes about its muscle and its knee, from sensor readings only.

* ``CapacityEstimator``: a scalar Kalman filter on g, the ratio of the
  muscle's true force capacity to the controller's model of it:

      force = g · F_max · φ̂ · r_act,    g' = g + w,  w ~ N(0, q² dt)

  φ̂ is the model's fatigue state (propagated by the intensity controller
  with the recruitment it commands) and r_act the commanded recruitment
  through a first-order activation lag (the force follows a recruitment step
  in ~0.1 s), taken at the sensor's latency. Every force-like reading (the
  transducer, the EMG estimate) is a measurement z = h·g + v with its own
  variance; a reading more than ``gate_sigma`` standard deviations from the
  prediction is rejected (a spike, a loose cable). The feed-forward plans
  with F_max·φ̂·g, so the model's drift, a wrong calibration and fatigue the
  model does not foresee are corrected at the rate the noise allows, not at
  the rate of one noisy sample. Between readings (dropout) g coasts on its
  last value: the command continues without a bump.
* ``KneeObserver``: a two-state Kalman filter (angle, angular velocity;
  constant velocity with white acceleration) on the goniometer, predicting
  through its latency.
* ``EmgForceEstimate``: force from the M-wave, calibrated on the calibration
  day: PTP per recruited fraction against that day's reference, through the
  patient's fitted PTP–force relation, times the model's force at the
  commanded current. The use-day M-wave drifts (electrodes re-placed,
  impedance) and dissociates from force (docs/plant.md): it is fused as a
  noisy measurement, never trusted alone without saying so
  (docs/controllers.md)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from control.muscle_model import MuscleModel
from control.ptp_force import PtpForceFit

SMOOTH_PULSES = 5


@dataclass(frozen=True)
class EstimatorSettings:
    gain_drift_per_sqrt_s: float = 0.01  # how fast the model may go wrong (bench/train_gains.py)
    initial_gain_sd: float = 0.3  # calibration's own uncertainty, as a ratio
    force_noise_sd: float = 0.1  # assumed transducer noise, fraction of the force scale
    emg_noise_sd: float = 0.2  # assumed EMG-estimate noise, fraction of the estimate
    gate_sigma: float = 5.0
    # Consecutive rejections after which the reading is believed and the
    # estimate's uncertainty widened: a gate that rejects a true change for
    # ever would leave the model wrong for the rest of the stand.
    gate_patience: int = 10
    activation_s: float = 0.12
    # How wrong the activation model may be in a transient, as a fraction of
    # the gap between commanded and modelled recruitment (measurement SD).
    activation_sd: float = 1.0
    sensor_delay_s: float = 0.0  # assumed latency of the force-like sensors
    knee_noise_deg: float = 2.0  # assumed goniometer noise SD
    knee_accel_sd: float = 5.0  # rad/s² per √Hz: how abruptly the knee may move
    knee_delay_s: float = 0.0
    gain_bounds: tuple[float, float] = (0.2, 3.0)


class CapacityEstimator:
    def __init__(self, settings: EstimatorSettings, history_s: float = 1.0) -> None:
        self.s = settings
        self.gain = 1.0
        self.var = settings.initial_gain_sd**2
        self.r_act = 0.0
        self._t: float | None = None
        self._history: deque[tuple[float, float, float]] = deque()
        self._history_s = max(history_s, settings.sensor_delay_s + 0.2)
        self.rejected = 0
        self.accepted = 0
        self._rejected_in_row = 0

    def predict(self, t_s: float, model_force_per_gain_n: float, recruited: float) -> None:
        """Advance to ``t_s``: ``model_force_per_gain_n`` is F_max·φ̂ now and
        ``recruited`` the recruitment commanded over the last period."""
        dt = 0.0 if self._t is None else max(0.0, t_s - self._t)
        self._t = t_s
        a = 1.0 - math.exp(-dt / self.s.activation_s) if dt > 0 else 0.0
        self.r_act += a * (recruited - self.r_act)
        self.var += self.s.gain_drift_per_sqrt_s**2 * dt
        # The gap between the commanded recruitment and the modelled
        # activation: the force in a transient, whose size the activation
        # model (one time constant for every patient) gets only roughly.
        gap_n = model_force_per_gain_n * abs(recruited - self.r_act)
        self._history.append((t_s, model_force_per_gain_n * self.r_act, gap_n))
        while self._history and self._history[0][0] < t_s - self._history_s:
            self._history.popleft()

    def _at(self, t_s: float) -> tuple[float, float]:
        """The model's force per unit gain, and the activation gap, at
        ``t_s`` minus the latency (the latest entry at or before it; searched
        from the newest end, where it is within a step or two)."""
        when = t_s - self.s.sensor_delay_s + 1e-9
        history = self._history
        for i in range(len(history) - 1, -1, -1):
            if history[i][0] <= when:
                return history[i][1], history[i][2]
        return (history[0][1], history[0][2]) if history else (0.0, 0.0)

    def _h(self, t_s: float) -> float:
        return self._at(t_s)[0]

    def update(self, t_s: float, z_n: float, sd_n: float) -> bool:
        """One force-like reading with standard deviation ``sd_n``; False if
        rejected (gate) or uninformative (no force expected)."""
        h, gap_n = self._at(t_s)
        if h <= 1e-6 or not math.isfinite(z_n) or sd_n <= 0:
            return False
        # In a transient (a take-over, a knee catch) the reading says more
        # about the activation's speed than about the muscle's capacity: its
        # variance grows with the gap (review of issue 15: the first 0.1 s of
        # a stand, read as a muscle 60 % stronger than modelled, sent one
        # quadriceps to 0 mA and the knee gave when the load came).
        sd_n = math.hypot(sd_n, self.s.activation_sd * self.gain * gap_n)
        innovation = z_n - h * self.gain
        s = h * h * self.var + sd_n * sd_n
        if innovation * innovation > self.s.gate_sigma**2 * s:
            self.rejected += 1
            self._rejected_in_row += 1
            if self._rejected_in_row < self.s.gate_patience:
                return False
            self.var = max(self.var, (innovation / h) ** 2)
            s = h * h * self.var + sd_n * sd_n
        self._rejected_in_row = 0
        k = self.var * h / s
        lo, hi = self.s.gain_bounds
        self.gain = min(max(self.gain + k * innovation, lo), hi)
        self.var = (1.0 - k * h) * self.var
        self.accepted += 1
        return True

    def force_n(self, t_s: float | None = None) -> float:
        """Estimated force now (or at a reading's time)."""
        if not self._history:
            return 0.0
        return (self._h(t_s) if t_s is not None else self._history[-1][1]) * self.gain


class KneeObserver:
    def __init__(self, settings: EstimatorSettings) -> None:
        self.s = settings
        self.angle_deg = 0.0
        self.velocity_deg_s = 0.0
        # covariance [[p00, p01], [p01, p11]] in deg, deg/s
        self.p00, self.p01, self.p11 = 25.0, 0.0, 100.0
        self._t: float | None = None
        self.started = False

    def update(self, t_s: float, reading_deg: float | None) -> None:
        dt = 0.0 if self._t is None else max(0.0, t_s - self._t)
        self._t = t_s
        if dt > 0:
            self.angle_deg += self.velocity_deg_s * dt
            qa = math.degrees(self.s.knee_accel_sd) ** 2
            p00 = self.p00 + dt * (2 * self.p01 + dt * self.p11) + qa * dt**3 / 3
            p01 = self.p01 + dt * self.p11 + qa * dt**2 / 2
            p11 = self.p11 + qa * dt
            self.p00, self.p01, self.p11 = p00, p01, p11
        if reading_deg is None or not math.isfinite(reading_deg):
            return
        if not self.started:
            self.angle_deg, self.velocity_deg_s, self.started = reading_deg, 0.0, True
            self.p00, self.p01, self.p11 = self.s.knee_noise_deg**2, 0.0, 100.0
            return
        r = self.s.knee_noise_deg**2
        s = self.p00 + r
        k0, k1 = self.p00 / s, self.p01 / s
        innovation = reading_deg - self.angle_deg
        self.angle_deg += k0 * innovation
        self.velocity_deg_s += k1 * innovation
        self.p00, self.p01, self.p11 = (
            (1 - k0) * self.p00,
            (1 - k0) * self.p01,
            self.p11 - k1 * self.p01,
        )

    def predicted_deg(self) -> float:
        """The angle now: the filtered angle carried through the latency."""
        return self.angle_deg + self.velocity_deg_s * self.s.knee_delay_s


@dataclass(frozen=True)
class EmgCalibration:
    """What the calibration day gives the EMG estimate: the PTP–force fit
    and the M-wave PTP per recruited fraction where both were normalised."""

    fit: PtpForceFit
    ptp_per_recruited_mv: float


class EmgForceEstimate:
    def __init__(self, model: MuscleModel, calibration: EmgCalibration) -> None:
        self.model = model
        self.cal = calibration
        self._recent: deque[float] = deque(maxlen=SMOOTH_PULSES)

    def estimate(self, ptp_mv: float | None, current_ma: float) -> float | None:
        """Force (N) from this pulse's M-wave at ``current_ma``; None when
        there is too little recruitment to read or too few pulses yet."""
        r = self.model.recruitment.fraction(current_ma)
        if ptp_mv is None or not math.isfinite(ptp_mv) or r < 0.05 or ptp_mv <= 0:
            return None
        self._recent.append(ptp_mv / r)
        if len(self._recent) < SMOOTH_PULSES:
            return None
        per = sorted(self._recent)[SMOOTH_PULSES // 2]
        ratio, _sd = self.cal.fit.force_ratio(max(per / self.cal.ptp_per_recruited_mv, 1e-3))
        return self.model.recruitment.force_n(current_ma, min(ratio, 1.0))
