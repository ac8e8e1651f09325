"""The virtual stimulator standing an evaluation patient (issue 26, item 2):
the device firmware (``sim.device_runner.DeviceRunner``) whose plant is the
evaluation's standing rig (``sim.bench_muscle.StandingRig``), so the pulses
the device delivers on its own clock are what the rig's quadriceps get,
and the rig's knee and posture model is the device's standing model.

The rig advances one pulse period at a time with both quadriceps' currents
(``StandingRig.pulse``): the device pulses the two channels at their own
sequence offsets inside one period, so each period collects the pulse each
quadriceps got in it (none: 0 mA) and runs when the next period's first
pulse arrives or device time passes its end. A harness hook runs before
each period (the load schedule, when the knees take the weight); what the
rig's sensors read and what truly happened are kept for the host side to
read (the goniometer is the host loop's sensor input) and to score."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from hal.memory_transport import MemoryTransport
from hal.profile import HardwareProfile
from sim.bench_muscle import RigStep, StandingRig
from sim.device_runner import DeviceRunner
from sim.handle_cells import HandleLoadCells
from sim.plant_bank import PlantBank

# A pulse counts for the period it falls in; a period's end this close to a
# pulse is the pulse's period (device microseconds against float seconds).
EDGE_S = 1e-7


@dataclass(frozen=True)
class Period:
    """One pulse period of the rig: when it started, what each quadriceps
    got (left, right) and what came of it."""

    t_s: float
    currents_ma: tuple[float, float]
    step: RigStep


@dataclass
class RigPlants(PlantBank):
    """The ``PlantBank`` interface (pulses in, forces out) over a standing
    rig: ``channels`` are the left and right quadriceps' device channels."""

    rig: StandingRig
    channels: tuple[int, int]
    before_period: Callable[[float], None] = lambda _t_s: None
    periods: list[Period] = field(default_factory=list)
    _start_s: float | None = None
    _pulse_ma: list[float] = field(default_factory=lambda: [0.0, 0.0])

    def __post_init__(self) -> None:
        super().__init__({})

    def force_channels(self) -> list[int]:
        return sorted(self.channels)

    def on_pulse(self, channel: int, t_us: int, current_ma: float, pulse_width_us: float) -> None:
        if channel not in self.channels:
            return
        t_s = t_us / 1e6
        self._catch_up(t_s)
        if self._start_s is None:
            self._start_s = t_s
        leg = self.channels.index(channel)
        self._pulse_ma[leg] = current_ma
        # The device's EMG front end reads the recruited fraction at the
        # pulse (sim.emg_drive.PulseHistory), the rig's own.
        _drive, recruited = self.rig.muscles[leg].inputs(current_ma)
        self.latest.setdefault(channel, {})["recruited_fraction"] = recruited

    def advance(self, now_us: int, force: bool = False) -> None:
        self._catch_up(now_us / 1e6)

    def force_n(self, channel: int) -> float:
        return self.latest.get(channel, {}).get("force_n", 0.0)

    def _catch_up(self, t_s: float) -> None:
        period = self.rig.period_s
        while self._start_s is not None and t_s >= self._start_s + period - EDGE_S:
            start = self._start_s
            currents = (self._pulse_ma[0], self._pulse_ma[1])
            self._pulse_ma = [0.0, 0.0]
            self.before_period(start)
            step = self.rig.pulse(start, currents)
            for channel, truth in zip(self.channels, step.truth, strict=True):
                self.latest.setdefault(channel, {})["force_n"] = truth.force_n
            self.periods.append(Period(start, currents, step))
            self._start_s = start + period

    def take_periods(self) -> list[Period]:
        """The periods run since the last call (the caller keeps what it needs)."""
        out, self.periods = self.periods, []
        return out


class RigStandingModel:
    """The device's standing model is the rig: its knees moved with the
    rig's periods (``RigPlants``), so here only the bench record."""

    def __init__(self, plants: RigPlants) -> None:
        self.plants = plants

    def step(self, now_us: int, phase: str, roles: dict[str, int], upright_ok: bool) -> None:
        return None

    def handle_loads_n(self) -> tuple[float, float]:
        """What the walker's handle load cells stand on: the rig's arms."""
        return self.plants.rig.handle_loads_n()

    def snapshot(self) -> dict[str, float | int]:
        out: dict[str, float | int] = {}
        for side, knee in zip("lr", self.plants.rig.knees, strict=True):
            deg = knee.flexion_deg
            out[f"knee_{side}_deg"] = round(deg, 1) if math.isfinite(deg) else 0.0
            out[f"buckled_{side}"] = int(knee.buckled)
        return out


@dataclass(frozen=True)
class StandingDevice:
    """The device (stepped on the caller's clock) and its rig plants."""

    runner: DeviceRunner
    plants: RigPlants

    def step(self, wait_s: float = 0.0) -> bool:
        return self.runner.step(wait_s)

    def next_pulse_in_s(self) -> float:
        return self.runner.next_pulse_in_s()

    def next_due_in_s(self) -> float:
        return self.runner.next_due_in_s()

    def input_waiting(self) -> bool:
        return self.runner.input_waiting()

    def take_periods(self) -> list[Period]:
        return self.plants.take_periods()


def standing_device(
    rig: StandingRig,
    transport: MemoryTransport,
    hardware: HardwareProfile,
    clock_ns: Callable[[], int],
    channels: tuple[int, int],
    before_period: Callable[[float], None],
    handle_cells: HandleLoadCells | None = None,
) -> StandingDevice:
    """The virtual stimulator on ``transport`` and ``clock_ns`` with the rig
    as its patient (``channels``: its left and right quadriceps);
    ``handle_cells``: load cells in its walker's handles, on the rig's arms."""
    plants = RigPlants(rig, channels, before_period)
    runner = DeviceRunner(transport, hardware, clock_ns=clock_ns, plants=plants)
    runner.standing = RigStandingModel(plants)
    runner.handle_cells = handle_cells
    return StandingDevice(runner, plants)
