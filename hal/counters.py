"""Counters of every way a frame can go wrong, kept by each end of the link."""

from __future__ import annotations

import threading
from collections import Counter

# What flowed, not what went wrong.
TRAFFIC = frozenset(
    {
        "frames_rx",
        "frames_tx",
        "packets_rx",
        "packets_tx",
        "acks_rx",
        "commands_applied",
        "retries",
        "nacks",
        "ack_timeouts",
        "garbage_bytes",
        "tx_dropped",
    }
)
# Link events that are not about a received frame.
LINK_EVENTS = frozenset(
    {
        "device_lost",
        "sessions_lost",
        "lost_frames",
        "tx_errors",
        "rx_errors",
        "close_errors",
        "listener_errors",
        "command_listener_errors",
        "heartbeats_withheld",
        "watchdog_withheld",
        "inits",
        "mode_probe_failures",
        "stimulation_errors",
        # device loop iterations that left input waiting in the OS buffer
        # (their link budget spent: sim.device_runner); frames dropped over
        # the budget are rejections (``rx_over_budget``)
        "rx_backlog_ticks",
    }
)


class LinkCounters:
    """Thread-safe named counters. Names are the ``kind`` of each FrameError
    plus the link-level events (``frames_rx``, ``duplicates``, ``retries``...)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()

    def bump(self, kind: str, n: int = 1) -> None:
        with self._lock:
            self._counts[kind] += n

    def __getitem__(self, kind: str) -> int:
        with self._lock:
            return self._counts[kind]

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def rejected_frames(self) -> int:
        """Frames (or bytes of would-be frames) received but never acted on,
        whatever the reason: every counter that is neither traffic nor a
        link event."""
        with self._lock:
            return sum(
                v for k, v in self._counts.items() if k not in TRAFFIC and k not in LINK_EVENTS
            )

    def link_events(self) -> int:
        """Things that went wrong on the link that are not a received frame
        (the device lost, a send or receive that raised, a withheld heartbeat)."""
        with self._lock:
            return sum(v for k, v in self._counts.items() if k in LINK_EVENTS)
