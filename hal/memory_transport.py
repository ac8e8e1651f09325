"""Two ends of a frame transport in memory: what one end sends, the other
receives, in order, without a thread, a port or a process between them.

For simulated-time drivers and tests: a single-threaded driver sends on one
end and reads the other with ``recv(0)`` (never blocks); a HostLink's
receiver thread may wait on its end with a timeout like on any transport."""

from __future__ import annotations

import threading
from collections import deque

from hal.counters import LinkCounters
from hal.transport import Frame

# The most frames one end holds unread: a reader that stopped must not grow
# the other's memory without bound (a full queue drops, like a full CAN
# mailbox, and counts it).
MAX_QUEUED_FRAMES = 10_000


class MemoryTransport:
    """One end of a pair (``memory_pair``)."""

    def __init__(self, description: str, counters: LinkCounters | None = None) -> None:
        self.description = description
        self.counters = counters or LinkCounters()
        self._inbox: deque[Frame] = deque()
        self._ready = threading.Condition()
        self._peer: MemoryTransport | None = None
        self._closed = False

    def send(self, frame_id: int, data: bytes) -> None:
        peer = self._peer
        if self._closed or peer is None or peer._closed:
            # As a serial port that went away: the link counts a tx error.
            raise OSError(f"{self.description}: the other end is closed")
        if peer._deliver((frame_id, bytes(data))):
            self.counters.bump("frames_tx")
        else:
            self.counters.bump("tx_dropped")

    def _deliver(self, frame: Frame) -> bool:
        with self._ready:
            if len(self._inbox) >= MAX_QUEUED_FRAMES:
                return False
            self._inbox.append(frame)
            self._ready.notify()
        return True

    def recv(self, timeout_s: float) -> Frame | None:
        with self._ready:
            if not self._inbox and timeout_s > 0 and not self._closed:
                self._ready.wait(timeout_s)
            return self._inbox.popleft() if self._inbox else None

    def pending(self) -> int:
        """Frames sent to this end and not read yet."""
        with self._ready:
            return len(self._inbox)

    def wire_bits(self, payload_len: int) -> int:
        # No wire, no bits to wait for: the latency floor is 0.
        return 0

    def close(self) -> None:
        with self._ready:
            self._closed = True
            self._ready.notify_all()


def memory_pair(
    host_description: str = "memory-host", device_description: str = "memory-device"
) -> tuple[MemoryTransport, MemoryTransport]:
    """Two connected ends: (the host's, the device's)."""
    host, device = MemoryTransport(host_description), MemoryTransport(device_description)
    host._peer, device._peer = device, host
    return host, device
