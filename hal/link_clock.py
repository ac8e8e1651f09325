"""The host link's clock: a callable returning monotonic nanoseconds,
``time.monotonic_ns`` unless a simulated-time driver or a test injects its
own, and a wait for an event bounded on that clock."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

NsClock = Callable[[], int]
# How often a wait on an injected clock looks at it again: the clock may run
# at any pace against real time (a simulation runs faster), so a wait cannot
# sleep its whole timeout at once.
CLOCK_POLL_S = 0.002


def wait_event(event: threading.Event, timeout_s: float, clock: NsClock) -> bool:
    """``event.wait(timeout_s)`` with the timeout measured on ``clock``."""
    if clock is time.monotonic_ns:
        return event.wait(timeout_s)
    deadline_ns = clock() + int(timeout_s * 1e9)
    while not event.is_set():
        left_ns = deadline_ns - clock()
        if left_ns <= 0:
            return False
        event.wait(min(left_ns / 1e9, CLOCK_POLL_S))
    return True
