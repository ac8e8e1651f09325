"""Operating-system priority for the processes that stand for real time: the
host loop and the virtual stimulator (which stands in for hardware with a CPU
of its own). Best effort: each step says what it got, none is required."""

from __future__ import annotations

import gc
import os


def fifo(priority: int) -> str:
    """SCHED_FIFO at ``priority`` for the calling thread (and the threads it
    creates from now on); the reason if not permitted."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO {priority}"
    except (AttributeError, OSError, PermissionError) as exc:
        return f"no SCHED_FIFO ({exc.__class__.__name__})"


def nice(level: int) -> str:
    try:
        os.setpriority(os.PRIO_PROCESS, 0, level)
        return f"nice {level}"
    except (AttributeError, OSError, PermissionError) as exc:
        return f"no nice {level} ({exc.__class__.__name__})"


def realtime_or_nice(priority: int, level: int) -> list[str]:
    got = fifo(priority)
    return [got] if got.startswith("SCHED_FIFO") else [got, nice(level)]


def collect_before_threads() -> None:
    """The process's one full collection, while no other thread runs, and
    what survives it (the imports, the configuration) frozen out of every
    later one. A collection is one C call holding the GIL for its whole walk
    of the heap: with numba, llvmlite and SQLAlchemy loaded it took 153 ms
    (control/realtime.py), every thread stopped, a device silent and a
    heartbeat late for that long. Later automatic collections walk only what
    came after."""
    gc.collect()
    gc.freeze()
