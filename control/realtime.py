"""Real time in CPython for the loop process (blueprint, "Real time in
CPython"): what is tried, in what order, and what it costs when it is not
permitted. Nothing here is required; each failure is reported in words.

* ``prepare_process`` before any thread starts (threads inherit the policy
  of the thread that creates them): SCHED_FIFO or a higher nice level,
  mlockall, and a shorter GIL switch interval so a thread that holds the GIL
  gives it back to the loop within 0.5 ms instead of 5 ms. Not
  SCHED_RESET_ON_FORK: Linux applies it to new threads too (clone), which
  left every thread but the main one at normal priority (measured: the link's
  threads starved behind a browser). The loop process starts no child
  process, so nothing else inherits it.
* ``helper_thread`` for the process's other threads (IPC encoding and
  writing, the command reader): real time too, at a lower priority than the
  loop. Not lower than real time: a normal-priority thread holding the GIL,
  preempted by a browser or a busy neighbour, would keep the loop waiting for
  the GIL for as long as the OS leaves it off the CPU (priority inversion;
  measured: 65 ms with two console tabs). As real-time threads they give the
  GIL back within the switch interval.
* ``GcPolicy``: the set-up objects frozen out of the collector, automatic
  collection off while the loop runs, and generation 0 collected in the idle
  time after a tick (never during one), so garbage cannot pile up through a
  day-long session and never costs a tick.
* No full collection once the link's threads run. A collection is one C call
  that holds the GIL for as long as it walks the heap: with numba, llvmlite
  and SQLAlchemy loaded, ``gc.collect()`` at the loop's start took 153 ms on
  an idle machine (every thread of the process stopped: the heartbeat, the
  receiver, the embedded virtual device), and past the device's 250 ms
  heartbeat timeout under load, so ``fes demo`` began with "the link was lost
  while seated" (stop 35). The full collection is ``prepare_process``'s,
  before any thread starts; the loop's start collects the young generations
  only (bounded by the collector's thresholds) and freezes the rest; its end
  does not unfreeze (that would hand the next automatic collection the whole
  heap while the session is still open for the sit-down).
* ``real_time_session`` for a session run inside a process that lives on
  after it (``fes demo`` and ``fes bench`` draw their plots after the walk;
  a test worker runs the next test): ``prepare_process`` on the way in, the
  calling thread's policy, nice level, memory lock and the GIL switch
  interval put back on the way out. Without it the thread that ran the
  session stayed at SCHED_FIFO 20 for the rest of the process: the demo's
  plotting, and (stop 43, seen sampling every thread's policy from /proc
  during the suite beside a busy process) a pytest worker that ran CPU-bound
  tests for minutes at real-time priority, a core taken from every normal
  process, the kernel's tty flush worker included."""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hal.os_priority import collect_before_threads, realtime_or_nice

logger = logging.getLogger(__name__)

FIFO_PRIORITY = 20
HELPER_PRIORITY = 18  # above the virtual device (15): no inversion through the GIL
SWITCH_INTERVAL_S = 0.0005
YOUNG_GENERATIONS = 1  # gc.collect(1): generations 0 and 1, never the whole heap
GC_EVERY_TICKS = 50  # gen 0 once a second at 50 Hz
GC_IDLE_NEEDED_NS = 3_000_000  # only with this much time left before the next tick


def prepare_process(nice: int = -10) -> list[str]:
    notes = realtime_or_nice(FIFO_PRIORITY, nice)
    try:
        notes.append("mlockall" if _libc().mlockall(3) == 0 else "no mlockall")  # CURRENT|FUTURE
    except OSError:
        notes.append("no mlockall")
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    notes.append(f"GIL switch {SWITCH_INTERVAL_S * 1000:g} ms")
    collect_before_threads()
    return notes


@dataclass(frozen=True)
class ThreadPolicy:
    """What ``prepare_process`` changes, as it was before."""

    policy: int | None
    priority: int
    nice: int | None
    switch_interval_s: float
    locked_kb: int | None

    @staticmethod
    def now() -> ThreadPolicy:
        policy: int | None = None
        priority = 0
        nice: int | None = None
        with contextlib.suppress(AttributeError, OSError):
            policy = os.sched_getscheduler(0)
            priority = os.sched_getparam(0).sched_priority
        with contextlib.suppress(AttributeError, OSError):
            nice = os.getpriority(os.PRIO_PROCESS, 0)
        return ThreadPolicy(policy, priority, nice, sys.getswitchinterval(), locked_kb())

    def restore(self) -> list[str]:
        """Put it back; what could not be, in words (nothing is raised: this
        runs on the way out of a session, a patient already seated)."""
        problems: list[str] = []
        if self.policy is not None:
            try:
                os.sched_setscheduler(0, self.policy, os.sched_param(self.priority))
            except (AttributeError, OSError) as exc:
                problems.append(f"scheduling policy not restored ({exc.__class__.__name__})")
        if self.nice is not None:
            try:
                os.setpriority(os.PRIO_PROCESS, 0, self.nice)
            except (AttributeError, OSError) as exc:
                # Back to a lower nice level needs the privilege that set it.
                problems.append(f"nice {self.nice} not restored ({exc.__class__.__name__})")
        sys.setswitchinterval(self.switch_interval_s)
        if self.locked_kb == 0 and (locked_kb() or 0) > 0:
            try:
                _libc().munlockall()
            except OSError as exc:
                problems.append(f"memory still locked ({exc.__class__.__name__})")
        return problems


def _libc() -> Any:
    """The C library, for mlockall and munlockall (OSError where none)."""
    import ctypes

    return ctypes.CDLL("libc.so.6", use_errno=True)


def locked_kb() -> int | None:
    """This process's locked memory (VmLck), None where /proc does not say."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmLck:"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


@contextlib.contextmanager
def real_time_session(nice: int = -10) -> Iterator[list[str]]:
    """``prepare_process`` for the session inside the ``with``, undone when
    it ends (module docstring); yields what ``prepare_process`` got."""
    before = ThreadPolicy.now()
    try:
        yield prepare_process(nice)
    finally:
        for problem in before.restore():
            logger.warning("after the session: %s", problem)


def helper_thread(name: str, target: Callable[[], object]) -> threading.Thread:
    """A thread below the loop: real time at HELPER_PRIORITY if its creator
    is real time, else as its creator."""

    def run() -> None:
        with contextlib.suppress(AttributeError, OSError, PermissionError):
            if os.sched_getscheduler(0) == os.SCHED_FIFO:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(HELPER_PRIORITY))
        target()

    return threading.Thread(target=run, name=name, daemon=True)


def where_other_threads_are() -> str:
    """Every other thread's name and innermost frame, for the record of a late
    or slow tick: a thread that has just given the GIL back is still next to
    the call that held it (what made the loop wait)."""
    me = threading.get_ident()
    names = {t.ident: t.name for t in threading.enumerate()}
    where = []
    for ident, frame in sys._current_frames().items():
        if ident != me:
            code = frame.f_code
            where.append(f"{names.get(ident, ident)}: {code.co_filename.rsplit('/', 1)[-1]}"
                         f":{frame.f_lineno} {code.co_name}")  # fmt: skip
    return "; ".join(sorted(where))


class GcPolicy:
    def __init__(self) -> None:
        self.collections = 0
        self._ticks = 0
        self._was_enabled = gc.isenabled()

    def start(self) -> None:
        # The young generations only: the link's threads are running
        # (module docstring). What is older stays, frozen.
        gc.collect(YOUNG_GENERATIONS)
        gc.freeze()  # set-up objects never scanned again
        gc.disable()

    def idle(self, ns_left: int) -> None:
        """After a tick, with ``ns_left`` before the next deadline."""
        self._ticks += 1
        if self._ticks >= GC_EVERY_TICKS and ns_left >= GC_IDLE_NEEDED_NS:
            self._ticks = 0
            t0 = time.perf_counter_ns()
            gc.collect(0)
            self.collections += 1
            self.last_ns = time.perf_counter_ns() - t0
            self.max_ns = max(self.max_ns, self.last_ns)

    def stop(self) -> None:
        # Frozen objects stay frozen (module docstring).
        if self._was_enabled:
            gc.enable()

    last_ns: int = 0
    max_ns: int = 0
