"""The device's pulse reports on their way into the loop: the link's receive
thread hands each one over (``on_pulse``, one atomic append), the loop's
thread takes what arrived for the EMG gating (``drain``) and later looks up
the current of the pulse an M-wave answered (``current_ma``): an M-wave is
read against its own pulse's current, not the present one."""

from __future__ import annotations

from collections import deque
from typing import Any

__all__ = ["PULSES_KEPT", "PulseLedger"]

PULSES_KEPT = 200  # per channel, 10 s at 20 Hz: far more than an M-wave's delay
ARRIVALS_KEPT = 10_000


class PulseLedger:
    def __init__(self) -> None:
        self._arrived: deque[tuple[int, float, float]] = deque(maxlen=ARRIVALS_KEPT)
        # Per channel, (device time, current) of the latest pulses.
        self._kept: dict[int, deque[tuple[float, float]]] = {}

    def on_pulse(self, ev: Any) -> None:
        """Any thread: a pulse report (channel, device_time_us, current_ma)."""
        self._arrived.append((ev.channel, ev.device_time_us / 1e6, float(ev.current_ma)))

    def drain(self) -> list[tuple[int, float]]:
        """The loop's thread: (channel, device time in s) of each pulse that
        arrived since the last drain, oldest first; their currents are kept."""
        out = []
        while self._arrived:
            channel, t_s, current_ma = self._arrived.popleft()
            kept = self._kept.setdefault(channel, deque(maxlen=PULSES_KEPT))
            kept.append((t_s, current_ma))
            out.append((channel, t_s))
        return out

    def current_ma(self, channel: int, t_s: float) -> float | None:
        """The current of ``channel``'s pulse at device time ``t_s`` (None:
        not among the pulses kept)."""
        for at, current in reversed(self._kept.get(channel, ())):
            if abs(at - t_s) < 1e-4:
                return current
            if at < t_s:
                break
        return None
