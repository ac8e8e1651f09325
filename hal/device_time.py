"""Unwrap the device's 32-bit microsecond timestamps (they wrap every 71.6 min)."""

from __future__ import annotations

WRAP = 1 << 32
HALF = WRAP // 2


class DeviceTimeUnwrapper:
    """Each raw stamp is placed at the signed shortest distance from the latest
    one seen, so a wrap moves forward and a reordered (older) stamp stays older."""

    def __init__(self) -> None:
        self._latest: int | None = None

    def unwrap(self, raw_us: int) -> int:
        if self._latest is None:
            self._latest = raw_us
            return raw_us
        delta = (raw_us - self._latest + HALF) % WRAP - HALF
        value = self._latest + delta
        if value > self._latest:
            self._latest = value
        return value
