"""Counters of every way a frame can go wrong, kept by each end of the link."""

from __future__ import annotations

import threading
from collections import Counter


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

    def rejected(self) -> int:
        """Frames received but never acted on, whatever the reason."""
        skip = {
            "frames_rx",
            "frames_tx",
            "retries",
            "nacks",
            "ack_timeouts",
            "garbage_bytes",
            "tx_dropped",
            "acks_rx",
            "commands_applied",
        }
        with self._lock:
            return sum(v for k, v in self._counts.items() if k not in skip)
