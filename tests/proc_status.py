"""What /proc says of a running process (Linux): its CPU time and whether it
handles a signal itself. For the tests and benches that signal a command at
a chosen point of its start (tests/test_shutdown.py, bench/early_signal.py)."""

from __future__ import annotations

import os
import signal
from pathlib import Path


def cpu_s(pid: int) -> float:
    """User + system CPU time of a running process (0 if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def catches(pid: int, sig: signal.Signals) -> bool:
    """Whether the process has a handler of its own for ``sig`` (the
    ``SigCgt`` mask of /proc/PID/status)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    for line in status.splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    return False
