"""Muscles attached to the virtual stimulator's channels: every pulse the
device delivers (on its own clock) goes to that channel's plant through the
real-time API, and the plants advance as device time passes. This is how the
bench closes the loop on the simulated patient."""

from __future__ import annotations

import threading
from collections.abc import Mapping

from sim.plant.base import MusclePlant

ADVANCE_EVERY_US = 10_000


class PlantBank:
    def __init__(self, plants: Mapping[int, MusclePlant]) -> None:
        self.plants = dict(plants)
        self.latest: dict[int, dict[str, float]] = {}
        self._lock = threading.Lock()
        self._last_advance_us = 0
        self.late_pulses = 0
        # numba compiles on first use: do it now, not inside the device loop
        # where a multi-second stall would look like a dead device.
        for plant in self.plants.values():
            plant.advance_to(plant.t_s)

    def force_channels(self) -> list[int]:
        return sorted(self.plants)

    def on_pulse(self, channel: int, t_us: int, current_ma: float, pulse_width_us: float) -> None:
        plant = self.plants.get(channel)
        if plant is None:
            return
        with self._lock:
            t_s = t_us / 1e6
            if t_s < plant.t_s:
                # Never expected (the runner advances plants only to the last
                # tick), but a muscle model must not take the device down.
                self.late_pulses += 1
                t_s = plant.t_s
            plant.deliver(t_s, current_ma, pulse_width_us)

    def advance(self, now_us: int, force: bool = False) -> None:
        if not force and now_us - self._last_advance_us < ADVANCE_EVERY_US:
            return
        self._last_advance_us = now_us
        with self._lock:
            for channel, plant in self.plants.items():
                if now_us / 1e6 > plant.t_s:
                    self.latest[channel] = plant.advance_to(now_us / 1e6)

    def force_n(self, channel: int) -> float:
        with self._lock:
            return self.latest.get(channel, {}).get("force_n", 0.0)
