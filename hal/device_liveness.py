"""Whether the device is alive, from its periodic status: alive from its
first status on, lost (counted, recorded, the link listeners told) once its
last one is older than the device timeout."""

from __future__ import annotations

from hal.catalog import Decoded
from hal.counters import Count, LinkCounters
from hal.link_clock import NsClock, wait_until_on
from hal.link_listeners import LinkListeners


class DeviceLiveness:
    def __init__(
        self,
        device_timeout_s: float,
        clock: NsClock,
        counters: LinkCounters,
        listeners: LinkListeners,
    ) -> None:
        self._timeout_ns = int(device_timeout_s * 1e9)
        self._clock = clock
        self._counters = counters
        self._listeners = listeners
        self._last_status_ns: int | None = None
        self.device_alive = False
        self.last_status: Decoded | None = None
        self.lost_events: list[int] = []  # when the device was lost (monotonic ns)

    def on_status(self, msg: Decoded, now_ns: int) -> None:
        """A DeviceStatus the receiver accepted at ``now_ns``."""
        self._last_status_ns = now_ns
        self.last_status = msg
        if not self.device_alive:
            self._set_alive(True, now_ns)

    def check(self, now_ns: int) -> None:
        """Lost once the last status is older than the device timeout."""
        last = self._last_status_ns
        if self.device_alive and (last is None or now_ns - last > self._timeout_ns):
            self._set_alive(False, now_ns)

    def wait_alive(self, timeout_s: float) -> bool:
        return wait_until_on(lambda: self.device_alive, timeout_s, self._clock, 0.005)

    def _set_alive(self, alive: bool, now_ns: int) -> None:
        self.device_alive = alive
        if not alive:
            self.lost_events.append(now_ns)
            self._counters.bump(Count.DEVICE_LOST)
        self._listeners.tell_link(alive)
