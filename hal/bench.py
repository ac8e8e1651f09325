"""An instrumented muscle on the bench: what calibration and the controller
evaluation stimulate and measure. A real rig is a stimulator channel plus a
force transducer (and the EMG); the simulated one (sim.bench_muscle) is found
through the entry-point group ``fes.bench_muscles``, so no host package
imports ``sim/``."""

from __future__ import annotations

from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Protocol

ENTRY_POINT_GROUP = "fes.bench_muscles"


@dataclass(frozen=True)
class BenchReading:
    t_s: float
    force_n: float  # mean since the last read
    ptp_mv: float | None  # M-wave PTP of the last pulse, if the rig has EMG
    knee_flexion_deg: float
    buckled: bool


class BenchMuscle(Protocol):
    """A quadriceps on a standing rig: the knee holds the leg's share of the
    body weight while ``standing`` is set (before that the stand-up is
    assisted and the knee is not loaded)."""

    standing: bool
    load_share: float  # of the weight not on the walker: 0.5 double stance

    def pulse(self, t_s: float, current_ma: float, pulse_width_us: float) -> None: ...

    def read(self, t_s: float) -> BenchReading: ...

    def holding_force_n(self, load_share: float) -> float: ...


def bench_models() -> list[str]:
    return sorted(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))


def open_bench_muscle(model: str, seed: int = 0, **leg: float) -> BenchMuscle:
    """``leg``: overrides of the rig's leg (body_mass_kg, walker_share)."""
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == model:
            muscle: BenchMuscle = ep.load()(seed, **leg)
            return muscle
    raise ValueError(f"unknown bench muscle {model!r}; known: {bench_models()}")
