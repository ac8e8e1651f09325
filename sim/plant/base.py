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
    @property
    def observable_names(self) -> tuple[str, ...]: ...

    @property
    def t_s(self) -> float: ...

    def deliver(
        self, t_s: float, current_ma: float | None = None, pulse_width_us: float = 300.0
    ) -> None: ...

    def advance_to(self, t_s: float) -> dict[str, float]: ...

    def simulate(self, pulses: PulseTrain, t_out_s: NDArray[np.float64]) -> PlantResult: ...


class PulseDrivenPlant:
    """The real-time and batch APIs over one compiled integrator. A subclass
    says what each pulse means to its model (``pulse_inputs``: one number per
    pulse) and how to run its kernel (``_integrate``)."""

    observable_names: tuple[str, ...] = ()
    state: NDArray[np.float64]
    time_index: int

    def __init__(self) -> None:
        self._pending: list[tuple[float, float]] = []

    @property
    def t_s(self) -> float:
        return float(self.state[self.time_index])

    def pulse_inputs(
        self, current_ma: NDArray[np.float64], pulse_width_us: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        raise NotImplementedError

    def _integrate(
        self,
        pulse_t: NDArray[np.float64],
        pulse_in: NDArray[np.float64],
        out_t: NDArray[np.float64],
        out: NDArray[np.float64],
    ) -> None:
        raise NotImplementedError

    def deliver(
        self, t_s: float, current_ma: float | None = None, pulse_width_us: float = 300.0
    ) -> None:
        if t_s < self.t_s:
            raise ValueError(f"pulse at {t_s} s is before the plant's time {self.t_s} s")
        value = self.pulse_inputs(
            np.array([np.nan if current_ma is None else current_ma]), np.array([pulse_width_us])
        )
        self._pending.append((t_s, float(value[0])))

    def advance_to(self, t_s: float) -> dict[str, float]:
        due = sorted(p for p in self._pending if p[0] <= t_s)
        self._pending = [p for p in self._pending if p[0] > t_s]
        out = np.zeros((1, len(self.observable_names)))
        self._integrate(
            np.array([p[0] for p in due], dtype=float),
            np.array([p[1] for p in due], dtype=float),
            np.array([t_s]),
            out,
        )
        return dict(zip(self.observable_names, (float(v) for v in out[0]), strict=True))

    def simulate(self, pulses: PulseTrain, t_out_s: NDArray[np.float64]) -> PlantResult:
        t_out = np.asarray(t_out_s, dtype=float)
        out = np.zeros((t_out.shape[0], len(self.observable_names)))
        self._integrate(
            np.asarray(pulses.t_s, dtype=float),
            self.pulse_inputs(pulses.current_ma, pulses.pulse_width_us),
            t_out,
            out,
        )
        return PlantResult(t_out, {n: out[:, i] for i, n in enumerate(self.observable_names)})
