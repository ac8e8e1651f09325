"""Bench-only stage marks along the real-time paths (a walker press to the
device's applied command, a command to its ack), for bench/latency_trace.py.

Off unless the process starts with ``FES_LATENCY_TRACE`` naming a directory:
then every ``mark`` keeps (stage, detail, CLOCK_MONOTONIC ns, the calling
thread's CPU ns, its name) in memory, and the process writes them to
``<dir>/<pid>.jsonl`` when it exits. Off, a mark is one global read: the
hot paths keep their cost. Both processes of a bench (device and host) stamp
the same CLOCK_MONOTONIC, so their marks line up in one timeline.

The marks say where the time goes, independent of the machine's load: the
wall gap between two marks on different threads is a hand-off (a wake-up),
the CPU gap between two marks on one thread is that stage's own work."""

from __future__ import annotations

import atexit
import json
import os
import threading
import time
from pathlib import Path

ENV = "FES_LATENCY_TRACE"

Mark = tuple[str, int, int, int, str]

_marks: list[Mark] | None = None
_directory: Path | None = None


def mark(stage: str, detail: int = 0) -> None:
    """Stamp ``stage`` (``detail``: a frame id, a channel) when tracing is on."""
    if _marks is not None:
        _marks.append(
            (
                stage,
                detail,
                time.monotonic_ns(),
                time.thread_time_ns(),
                threading.current_thread().name,
            )
        )


def _dump(directory: Path, marks: list[Mark]) -> None:
    with open(directory / f"{os.getpid()}.jsonl", "a") as out:
        for stage, detail, t_ns, cpu_ns, thread in marks:
            out.write(
                json.dumps(
                    {
                        "stage": stage,
                        "detail": detail,
                        "t_ns": t_ns,
                        "cpu_ns": cpu_ns,
                        "thread": thread,
                    }
                )
                + "\n"
            )


def start(directory: str | os.PathLike[str]) -> None:
    """Trace from now on, written to ``directory`` by ``stop`` or at exit
    (what the env var does)."""
    global _marks, _directory
    if _marks is not None:
        return
    _directory = Path(directory)
    _directory.mkdir(parents=True, exist_ok=True)
    _marks = []


def stop() -> None:
    """Write what was marked and stop tracing (a no-op when off)."""
    global _marks
    marks, _marks = _marks, None
    if marks is not None and _directory is not None:
        _dump(_directory, marks)


def load(directory: str | os.PathLike[str]) -> list[dict[str, object]]:
    """Every process's marks in ``directory``, in time order."""
    rows: list[dict[str, object]] = []
    for file in sorted(Path(directory).glob("*.jsonl")):
        pid = int(file.stem)
        for line in file.read_text().splitlines():
            if line.strip():
                rows.append({**json.loads(line), "pid": pid})
    rows.sort(key=lambda r: int(r["t_ns"]))  # type: ignore[call-overload]
    return rows


if os.environ.get(ENV):
    start(os.environ[ENV])
    atexit.register(stop)
