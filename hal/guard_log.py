"""Rate-limited logging for listener guards: a ``try/except`` around a
callback that counts the failure and carries on.

Counted only, a subscriber's bug goes unseen (an LSL pulse without its
current went unseen through a whole HIL bench run); logged on every call, a
callback that fails on each pulse or tick floods the log and costs the
thread that called it. So each guard logs at most one traceback per
``interval_s``, and the next one says how many it did not show.

    guard = GuardLog(log, "a PulseEvent listener")
    try:
        listener(event)
    except Exception:
        guard.failed()  # inside the except: the traceback is the one logged
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

DEFAULT_INTERVAL_S = 10.0


class GuardLog:
    """One guard's failures: ``failures`` counts them all; a traceback is
    logged for the first, then for at most one each ``interval_s``."""

    def __init__(
        self,
        logger: logging.Logger,
        what: str,
        interval_s: float = DEFAULT_INTERVAL_S,
        clock_s: Callable[[], float] = time.monotonic,
    ) -> None:
        self.logger = logger
        self.what = what
        self.interval_s = interval_s
        self._clock_s = clock_s
        self._lock = threading.Lock()  # guards run on the link's and the loop's threads
        self._last_logged_s: float | None = None
        self.failures = 0
        self.suppressed = 0  # failures not logged since the last traceback

    # Copyable and picklable (the exhaustive device checkers copy a firmware
    # with its guards): the lock is the one field that is not state.
    def __getstate__(self) -> dict[str, object]:
        state = self.__dict__.copy()
        del state["_lock"]
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def failed(self, context: str = "") -> None:
        """Count the exception being handled; log it (with ``context``, if
        given) if this guard has not logged one in ``interval_s``. Call it
        inside the ``except`` block."""
        with self._lock:
            self.failures += 1
            now_s = self._clock_s()
            last = self._last_logged_s
            if last is not None and now_s - last < self.interval_s:
                self.suppressed += 1
                return
            self._last_logged_s = now_s
            hidden, self.suppressed = self.suppressed, 0
            total = self.failures
        where = f" ({context})" if context else ""
        if hidden:
            self.logger.exception(
                "%s failed%s (%d failures so far, %d not shown since the last; carrying on)",
                self.what,
                where,
                total,
                hidden,
            )
        else:
            self.logger.exception("%s failed%s (%d so far; carrying on)", self.what, where, total)
