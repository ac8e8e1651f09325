"""Sensors as on a bench or a patient (issue 15): what a controller gets
instead of the plant's state.

* ``force``: a force transducer on the bench (the quadriceps force, mean over
  the control period); noise and bias in % of the sensor's scale (the
  nominal force target), additive;
* ``knee_angle``: a knee goniometer (electrogoniometer or IMU pair); noise
  and bias in % of its scale (the buckle angle: 10 % of 30° is 3° SD),
  additive, or in degrees (``noise_sd_deg``, ``bias_deg``: one or the other
  for each), and a drift (``drift_deg_per_min``: the offset grows linearly
  from the sensor's first reading, as a strap slips or a gyro integrates);
* ``emg``: the M-wave peak-to-peak of each pulse after the gate; noise and
  bias in % of the reading (electrode and gate error scale with the signal);
* ``handle_load``: the vertical force on that leg's side of the walker (a
  load cell in each handle, issue 26); noise and bias in % of its scale
  (the nominal force on one handle), additive;
* ``insole_load``: the vertical load under that leg's foot (a pressure
  insole's total, issue 26: the body weight the leg carries, which the
  handles tell only through the arms' unknown coupling); noise and bias in %
  of its scale (one leg's nominal load), additive;
* ``knee_moment``: the extension moment the knee needs to stay straight now
  (N·m), as inverse statics gives it from a pressure insole's force and
  centre of pressure and a shank IMU's angle: the leg's load on the lever
  between the knee and the load's line, which the posture sets (and nothing
  while the C-posture locks the knee). Noise and bias in % of its scale (the
  set-up's nominal moment), additive; its main error is a per-patient gain
  (``gain_sd_pct``: the lever is a few centimetres, and the centre of
  pressure and the knee's place are each known to about one).

Any sensor may carry ``gain_sd_pct``: a gain error drawn once per sensor
from its own generator (the same for the whole stand), in % of the reading.

Each may lag (``delay_ms``: the reading at t is the value at t − delay,
held between samples) and drop out (given windows, and random ones at a
rate): a dropped reading is ``None``, as a disconnected sensor gives nothing.
Every sensor draws from its own seeded generator."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

SensorKind = Literal["force", "knee_angle", "emg", "handle_load", "insole_load", "knee_moment"]
SENSOR_KINDS: tuple[SensorKind, ...] = (
    "force",
    "knee_angle",
    "emg",
    "handle_load",
    "insole_load",
    "knee_moment",
)


@dataclass(frozen=True)
class SensorSpec:
    kind: SensorKind
    noise_sd_pct: float = 0.0
    bias_pct: float = 0.0
    delay_ms: float = 0.0
    dropouts: tuple[tuple[float, float], ...] = ()  # (t_s, duration_s)
    dropout_rate_per_min: float = 0.0
    dropout_s: float = 1.0
    # The goniometer's in degrees (knee_angle only); None: the pct's.
    noise_sd_deg: float | None = None
    bias_deg: float | None = None
    drift_deg_per_min: float | None = None
    gain_sd_pct: float = 0.0

    def problems(self) -> list[str]:
        """What is wrong with this spec, one sentence each."""
        out = []
        in_deg = {
            "noise_sd_deg": self.noise_sd_deg,
            "bias_deg": self.bias_deg,
            "drift_deg_per_min": self.drift_deg_per_min,
        }
        if self.kind != "knee_angle":
            out += [
                f"{k} is for a knee_angle sensor only" for k, v in in_deg.items() if v is not None
            ]
        if self.noise_sd_deg is not None and self.noise_sd_pct:
            out.append("give noise_sd_pct or noise_sd_deg, not both")
        if self.bias_deg is not None and self.bias_pct:
            out.append("give bias_pct or bias_deg, not both")
        if self.noise_sd_deg is not None and self.noise_sd_deg < 0:
            out.append(f"noise_sd_deg {self.noise_sd_deg:g}: must be >= 0")
        if not 0.0 <= self.gain_sd_pct <= 100.0:
            out.append(f"gain_sd_pct {self.gain_sd_pct:g}: must be 0-100")
        return out


class Sensor:
    def __init__(self, spec: SensorSpec, scale: float, rng: np.random.Generator) -> None:
        if spec.kind not in SENSOR_KINDS:
            raise ValueError(f"sensor kind {spec.kind!r}: allowed {', '.join(SENSOR_KINDS)}")
        wrong = spec.problems()
        if wrong:
            raise ValueError(f"sensor {spec.kind}: " + "; ".join(wrong))
        self.spec = spec
        self.scale = scale
        self.rng = rng
        self._delay_s = spec.delay_ms / 1000.0
        self._queue: deque[tuple[float, float | None]] = deque()
        self._held: float | None = None
        self._multiplicative = spec.kind == "emg"
        # In fractions of the scale, whichever unit the spec gave.
        self._sd = (
            spec.noise_sd_pct / 100.0 if spec.noise_sd_deg is None else spec.noise_sd_deg / scale
        )
        self._bias = spec.bias_pct / 100.0 if spec.bias_deg is None else spec.bias_deg / scale
        self._drift_per_s = (spec.drift_deg_per_min or 0.0) / 60.0 / scale
        self._t0_s: float | None = None  # the first reading: the drift's zero
        self._random_until = -1.0
        self._may_drop = bool(spec.dropouts) or spec.dropout_rate_per_min > 0
        self.dropped = 0
        # Drawn here, once, and only when asked for: a scenario without it
        # keeps every other draw of this generator where it was.
        self.gain = (
            max(0.0, 1.0 + spec.gain_sd_pct / 100.0 * float(rng.standard_normal()))
            if spec.gain_sd_pct > 0
            else 1.0
        )

    def _dropped(self, t_s: float, period_s: float) -> bool:
        if not self._may_drop:
            return False
        for t0, duration in self.spec.dropouts:
            if t0 <= t_s < t0 + duration:
                return True
        if self.spec.dropout_rate_per_min > 0:
            if t_s < self._random_until:
                return True
            if self.rng.random() < self.spec.dropout_rate_per_min / 60.0 * period_s:
                self._random_until = t_s + self.spec.dropout_s
                return True
        return False

    def _measure(self, t_s: float, value: float) -> float:
        value *= self.gain
        noise = self._sd * float(self.rng.standard_normal()) if self._sd > 0 else 0.0
        if self._multiplicative:
            return value * (1.0 + self._bias + noise)
        if self._drift_per_s:
            assert self._t0_s is not None
            return value + self.scale * (
                self._bias + self._drift_per_s * (t_s - self._t0_s) + noise
            )
        return value + self.scale * (self._bias + noise)

    def read(self, t_s: float, value: float | None, period_s: float) -> float | None:
        """The reading at ``t_s`` of a quantity whose true value now is
        ``value`` (None: nothing to measure, e.g. no M-wave without a pulse)."""
        if self._t0_s is None:
            self._t0_s = t_s
        measured = None if value is None else self._measure(t_s, value)
        if self._delay_s > 0:
            self._queue.append((t_s, measured))
            while self._queue and self._queue[0][0] <= t_s - self._delay_s + 1e-12:
                self._held = self._queue.popleft()[1]
            measured = self._held
        if self._dropped(t_s, period_s):
            self.dropped += 1
            return None
        return measured
