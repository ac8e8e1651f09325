"""Waiting with a bound: one monotonic deadline instead of a hand-written
``time.monotonic() + timeout`` loop in every module that waits."""

from __future__ import annotations

import time
from collections.abc import Callable

Clock = Callable[[], float]


class Deadline:
    """A moment ``timeout_s`` from now on the monotonic clock (or on
    ``clock``, seconds: a simulated one in deterministic tests)."""

    def __init__(self, timeout_s: float, clock: Clock | None = None) -> None:
        # Looked up at each call, not bound as a default: tests replace the
        # module's ``time`` with a fake one.
        self._clock = clock or time.monotonic
        self.end_s = self._clock() + timeout_s

    def remaining_s(self) -> float:
        """Seconds left, 0 once expired (never negative: a ready timeout)."""
        return max(0.0, self.end_s - self._clock())

    @property
    def expired(self) -> bool:
        return self._clock() >= self.end_s


def wait_until(predicate: Callable[[], bool], timeout_s: float, poll_s: float) -> bool:
    """Check ``predicate`` every ``poll_s`` until it holds or ``timeout_s``
    has passed; the answer is its last check (made after the deadline too,
    so a condition met during the final sleep is not reported as missed)."""
    deadline = Deadline(timeout_s)
    while not deadline.expired:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()
