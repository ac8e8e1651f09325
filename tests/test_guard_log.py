"""A listener guard's failures are seen (logged with the traceback), and a
flood of them logs a bounded number (hal.guard_log)."""

from __future__ import annotations

import logging

import pytest

from hal.guard_log import GuardLog
from tests.sim_clock import SimClock

log = logging.getLogger("tests.guard")


def fail_under(guard: GuardLog, context: str = "") -> None:
    try:
        raise ZeroDivisionError("a listener's bug")
    except Exception:
        guard.failed(context)


def test_a_guarded_failure_is_logged_with_its_traceback(caplog: pytest.LogCaptureFixture) -> None:
    guard = GuardLog(log, "a pulse listener")
    with caplog.at_level(logging.ERROR, logger="tests.guard"):
        fail_under(guard, "pulse 3")
    [record] = caplog.records
    assert "a pulse listener failed (pulse 3)" in record.getMessage()
    assert isinstance(record.exc_info, tuple) and record.exc_info[0] is ZeroDivisionError
    assert guard.failures == 1


def test_a_flood_logs_one_traceback_per_interval_and_counts_the_rest(
    caplog: pytest.LogCaptureFixture,
) -> None:
    clock = SimClock()
    guard = GuardLog(log, "a pulse listener", interval_s=10.0, clock_s=clock.seconds)
    with caplog.at_level(logging.ERROR, logger="tests.guard"):
        for _ in range(5000):  # 50 Hz for 100 s, failing each time
            fail_under(guard)
            clock.advance_s(0.02)
    assert guard.failures == 5000
    assert 10 <= len(caplog.records) <= 11
    assert all(r.exc_info is not None for r in caplog.records)
    # The next traceback says how many were not shown.
    assert "not shown since the last" in caplog.records[1].getMessage()
    assert guard.suppressed < 500


def test_a_guard_log_copies_and_pickles_with_a_lock_of_its_own() -> None:
    """The exhaustive device checkers copy a firmware with its guards."""
    import copy
    import pickle

    guard = GuardLog(logging.getLogger("tests.guard"), "a guard")
    try:
        raise ValueError("boom")
    except ValueError:
        guard.failed()
    for twin in (copy.deepcopy(guard), pickle.loads(pickle.dumps(guard))):
        assert twin.failures == 1 and twin.what == "a guard"
        try:
            raise ValueError("again")
        except ValueError:
            twin.failed()
        assert twin.failures == 2 and guard.failures == 1
