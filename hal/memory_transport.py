"""Two ends of a frame transport in memory: what one end sends, the other
receives, in order, without a thread, a port or a process between them.

For simulated-time drivers and tests: a single-threaded driver sends on one
end and reads the other with ``recv(0)`` (never blocks); a HostLink's
receiver thread may wait on its end with a timeout like on any transport.

A bus (``MemoryBus``) is one device end and any number of host ends, like
a CAN bus: what the device sends reaches every open host end, what a host
sends reaches the device, and a host that closes its end leaves the bus
(a second host, a host that went away and a new one, on one device)."""

from __future__ import annotations

import threading
from collections import deque

from hal.counters import Count, LinkCounters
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
        self._peers: list[MemoryTransport] = []
        self._closed = False
        # A bus's device end: with no host on the bus its frames go nowhere,
        # as on a CAN bus, instead of failing like a port that went away.
        self._bus_end = False

    @property
    def closed(self) -> bool:
        return self._closed

    def send(self, frame_id: int, data: bytes) -> None:
        peers = [p for p in self._peers if not p._closed]
        if self._closed or not (peers or self._bus_end):
            # As a serial port that went away: the link counts a tx error.
            raise OSError(f"{self.description}: the other end is closed")
        delivered = [p._deliver((frame_id, bytes(data))) for p in peers]
        if all(delivered):
            self.counters.bump(Count.FRAMES_TX)
        else:
            self.counters.bump(Count.TX_DROPPED)

    def _deliver(self, frame: Frame) -> bool:
        with self._ready:
            if len(self._inbox) >= MAX_QUEUED_FRAMES:
                return False
            self._inbox.append(frame)
            self._ready.notify()
        return True

    def recv(self, timeout_s: float) -> Frame | None:
        if timeout_s <= 0 and not self._inbox:
            # A poll of an empty inbox (a simulated clock's every step):
            # nothing to take and nothing to wait for, so no lock (a deque's
            # length is read atomically; a frame delivered meanwhile is the
            # next poll's, as it would be had this poll come first).
            return None
        with self._ready:
            if not self._inbox and timeout_s > 0 and not self._closed:
                self._ready.wait(timeout_s)
            return self._inbox.popleft() if self._inbox else None

    def pending(self) -> int:
        """Frames sent to this end and not read yet (a deque's length is
        read atomically: no lock for a look a simulated clock takes every
        step)."""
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
    host._peers, device._peers = [device], [host]
    return host, device


class MemoryBus:
    """One device end and the host ends attached to it (module docstring)."""

    def __init__(self, device_description: str = "memory-device") -> None:
        self.device = MemoryTransport(device_description)
        self.device._bus_end = True
        self._hosts = 0

    def attach_host(self, description: str | None = None) -> MemoryTransport:
        """A new host end; it leaves the bus when closed."""
        self._hosts += 1
        host = MemoryTransport(description or f"memory-host-{self._hosts}")
        host._peers = [self.device]
        self.device._peers = [p for p in self.device._peers if not p._closed] + [host]
        return host
