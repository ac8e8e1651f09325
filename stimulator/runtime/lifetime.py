"""Child processes end with their parent.

The console's host loop and virtual device run in sessions of their own (a
Ctrl-C typed at the console is the console's to handle: it sits the patient
down first), so a terminal's signals do not reach them. What keeps them from
outliving a console that dies is the parent-death signal: on Linux a child
started through :func:`child_argv` asks the kernel (``prctl(PR_SET_PDEATHSIG)``)
for SIGTERM when its parent goes, whatever the cause (``kill -9`` included),
and acts on it as on a Ctrl-C: the host loop sits a standing patient down,
then leaves.

    python -m stimulator.runtime.lifetime PARENT_PID -- PROGRAM ARGS...

sets the death signal, checks that PARENT_PID is still its parent (a parent
that died before the signal was armed would never send it), then execs
PROGRAM: the death signal survives exec. The kernel sends it when the
*thread* that forked the child ends, so :func:`spawn` forks from one
long-lived thread, never from a worker thread that may end first.

Elsewhere than Linux :func:`child_argv` returns the command unchanged and the
host loop falls back on its stdin closing (the console gone: it carries on
until the patient is seated, then leaves)."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import queue
import signal
import subprocess
import sys
import threading
from concurrent.futures import Future
from typing import Any

from hal.process_exit import exit_with

PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> bool:
    """Ask for ``sig`` when the parent ends (Linux); False where there is no such thing."""
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    return bool(libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0)


def child_argv(argv: list[str]) -> list[str]:
    """``argv`` wrapped so that the child dies with this process (Linux)."""
    if not sys.platform.startswith("linux"):
        return list(argv)
    return [sys.executable, "-m", "stimulator.runtime.lifetime", str(os.getpid()), "--", *argv]


class _Spawner:
    """Forks every child from one thread that lives as long as the process."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue[tuple[Future[subprocess.Popen[Any]], Any, Any]] = (
            queue.SimpleQueue()
        )
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    def _run(self) -> None:
        while True:
            future, args, kwargs = self._jobs.get()
            try:
                future.set_result(subprocess.Popen(*args, **kwargs))
            except BaseException as exc:  # handed back to the caller's thread
                future.set_exception(exc)

    def popen(self, *args: Any, **kwargs: Any) -> subprocess.Popen[Any]:
        with self._lock:
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="child-spawner", daemon=True)
                self._thread.start()
        future: Future[subprocess.Popen[Any]] = Future()
        self._jobs.put((future, args, kwargs))
        return future.result()


_SPAWNER = _Spawner()


def spawn(argv: list[str], **popen_kwargs: Any) -> subprocess.Popen[Any]:
    """``subprocess.Popen(child_argv(argv), ...)`` from the long-lived spawner thread."""
    return _SPAWNER.popen(child_argv(argv), **popen_kwargs)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 3 or args[1] != "--" or not args[0].isdigit():
        print(
            "usage: python -m stimulator.runtime.lifetime PARENT_PID -- PROGRAM ARGS...",
            file=sys.stderr,
        )
        return 2
    parent, command = int(args[0]), args[2:]
    die_with_parent(signal.SIGTERM)
    if os.getppid() != parent:
        return 128 + signal.SIGTERM  # the parent is already gone: nothing to serve
    os.execvp(command[0], command)
    return 127  # not reached: exec replaces this process


if __name__ == "__main__":
    exit_with(main())
