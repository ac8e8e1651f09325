"""A session run inside a longer-lived process gives the process back as it
found it (control/realtime.py ``real_time_session``): ``fes demo`` and
``fes bench`` draw their plots after the walk, and a test worker runs the
next test, neither at SCHED_FIFO 20 with its memory locked. Stop 43 found a
pytest worker running CPU-bound tests for minutes at real-time priority
after a session in its process had made its thread real time."""

from __future__ import annotations

import os
import sys
import threading

import pytest

from control import realtime
from control.realtime import ThreadPolicy, locked_kb, real_time_session


def test_the_session_is_real_time_inside_and_the_thread_as_before_after() -> None:
    before = ThreadPolicy.now()
    with real_time_session() as notes:
        inside = ThreadPolicy.now()
        assert inside.switch_interval_s == realtime.SWITCH_INTERVAL_S
        if any(n.startswith("SCHED_FIFO") for n in notes):  # permitted here
            assert inside.policy == os.SCHED_FIFO
            assert inside.priority == realtime.FIFO_PRIORITY
        if "mlockall" in notes and before.locked_kb == 0:
            assert (locked_kb() or 0) > 0
    assert ThreadPolicy.now() == before
    assert sys.getswitchinterval() == before.switch_interval_s


def test_a_session_that_raises_still_gives_the_thread_back() -> None:
    before = ThreadPolicy.now()
    with pytest.raises(RuntimeError, match="the link failed"), real_time_session():
        raise RuntimeError("the link failed")
    assert ThreadPolicy.now() == before


def test_threads_started_after_the_session_are_not_real_time() -> None:
    """Threads inherit their creator's policy: one the caller starts after
    the session (a plot's worker, the next test's device) is not real time."""
    before = ThreadPolicy.now().policy
    with real_time_session():
        pass
    seen: list[int] = []
    t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))
    t.start()
    t.join()
    assert seen == [before]


def test_what_cannot_be_restored_is_said_not_raised(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    before = ThreadPolicy.now()

    def refused(*_args: object) -> None:
        raise PermissionError("not permitted")

    with real_time_session():
        # The restore's own call refused (as without the privilege to go
        # back to a lower nice level): the session still ends, in words.
        monkeypatch.setattr(os, "setpriority", refused)
    assert "nice" in caplog.text and "not restored" in caplog.text
    monkeypatch.undo()
    before.restore()
    assert ThreadPolicy.now() == before
