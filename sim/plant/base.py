"""The interface every muscle plant offers.

Two ways to drive it, which give the same numbers for the same pulses and
output times (tests/test_plant_apis.py):

* real time (the virtual stimulator, the bench): ``deliver(t_s, current_ma,
  pulse_width_us)`` for each pulse, ``advance_to(t_s)`` to move on and read the
  observables;
* batch (the scenario runner): ``simulate(pulses, t_out_s)`` for a whole run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray


@dataclass
class PulseTrain:
    """Pulse times with, per pulse, the current (NaN: full activation, no
    intensity mapping) and pulse width."""

    t_s: NDArray[np.float64]
    current_ma: NDArray[np.float64]
    pulse_width_us: NDArray[np.float64]

    @classmethod
    def empty(cls) -> PulseTrain:
        z = np.zeros(0)
        return cls(z, z.copy(), z.copy())

    @classmethod
    def full_activation(cls, t_s: NDArray[np.float64] | list[float]) -> PulseTrain:
        t = np.asarray(t_s, dtype=float)
        return cls(t, np.full(t.shape, np.nan), np.full(t.shape, 300.0))

    @classmethod
    def train(
        cls,
        start_s: float,
        duration_s: float,
        frequency_hz: float,
        current_ma: float,
        pulse_width_us: float,
        on_s: float | None = None,
        off_s: float | None = None,
    ) -> PulseTrain:
        """A regular train, optionally bursts of on_s separated by off_s."""
        period = 1.0 / frequency_hz
        t = start_s + np.arange(0.0, duration_s - 1e-12, period)
        if on_s is not None and off_s:
            phase = np.mod(t - start_s, on_s + off_s)
            t = t[phase < on_s - 1e-12]
        return cls(t, np.full(t.shape, float(current_ma)), np.full(t.shape, float(pulse_width_us)))

    def merged(self, other: PulseTrain) -> PulseTrain:
        t = np.concatenate([self.t_s, other.t_s])
        order = np.argsort(t, kind="stable")
        return PulseTrain(
            t[order],
            np.concatenate([self.current_ma, other.current_ma])[order],
            np.concatenate([self.pulse_width_us, other.pulse_width_us])[order],
        )


@dataclass
class PlantResult:
    t_s: NDArray[np.float64]
    observables: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    @property
    def force_n(self) -> NDArray[np.float64]:
        return self.observables["force_n"]


class MusclePlant(Protocol):
    observable_names: tuple[str, ...]

    @property
    def t_s(self) -> float: ...

    def deliver(
        self, t_s: float, current_ma: float | None = None, pulse_width_us: float = 300.0
    ) -> None: ...

    def advance_to(self, t_s: float) -> dict[str, float]: ...

    def simulate(self, pulses: PulseTrain, t_out_s: NDArray[np.float64]) -> PlantResult: ...
