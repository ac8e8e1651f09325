"""CPU seconds a command spends before it is of use, against the targets of
issue 27: ``fes --help`` (the entry point, loading what the parser needs) and
the host loop process (``python -m stimulator.runtime.loop_main``) from its spawn to
its ``ready`` message, on a virtual device over a pty.

    python bench/startup_cpu.py [--runs 5]

CPU, not wall time: a loaded 2-core machine stretches wall time, but the
work a start-up does is the same. The median of the runs is the figure.
The loop's CPU is read from /proc/PID/stat at its ``ready`` line (Linux)."""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
from pathlib import Path

from stimulator.clients.pairing_store import provision_virtual_devices

HELP_TARGET_S = 0.3
LOOP_READY_TARGET_S = 1.0
CLOCK_TICKS_HZ = os.sysconf("SC_CLK_TCK")


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def help_cpu_s() -> float:
    before = children_cpu_s()
    subprocess.run(
        [sys.executable, "-m", "stimulator", "--help"], capture_output=True, check=True, timeout=60
    )
    return children_cpu_s() - before


def process_cpu_s(pid: int) -> float:
    # Fields 14 and 15 of /proc/PID/stat (utime, stime) in clock ticks; the
    # command name in field 2 may hold spaces, so count from its ')'.
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_HZ


def loop_ready_cpu_s() -> float:
    device = subprocess.Popen(
        [sys.executable, "-m", "sim.device_main", "--serial", "pty"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,  # its counters at exit
        text=True,
    )
    assert device.stdout is not None
    try:
        address = device.stdout.readline().split()[1]
        host = subprocess.Popen(
            [sys.executable, "-m", "stimulator.runtime.loop_main", "--link", address],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        assert host.stdout is not None
        try:
            for line in host.stdout:
                message = json.loads(line)
                if message["type"] == "ready":
                    return process_cpu_s(host.pid)
                if message["type"] in ("error", "done"):
                    raise RuntimeError(f"the loop process did not start: {message}")
            raise RuntimeError(f"the loop process ended before ready (exit {host.wait()})")
        finally:
            host.terminate()  # a seated, unarmed session: it ends at once
            host.wait(timeout=30)
    finally:
        device.terminate()
        device.wait(timeout=30)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    provision_virtual_devices()  # the device this script starts is its own
    helps = [help_cpu_s() for _ in range(args.runs)]
    loops = [loop_ready_cpu_s() for _ in range(args.runs)]
    rows = [
        ("fes --help", helps, HELP_TARGET_S),
        ("loop process spawn -> ready", loops, LOOP_READY_TARGET_S),
    ]
    print("| start-up | CPU median (s) | CPU max (s) | target (s) | met |")
    print("|---|---|---|---|---|")
    met = True
    for name, samples, target in rows:
        median = statistics.median(samples)
        met &= median <= target
        print(f"| {name} | {median:.3f} | {max(samples):.3f} | <= {target} | {median <= target} |")
    if sys.flags.dont_write_bytecode:
        # The children inherit it: a module with no cached .pyc (a fresh
        # checkout's) is compiled from source on every start: 0.13 s of CPU
        # of the loop process's imports on the 2-core machine (0.81 s against
        # 0.68 s, the least of 6), which an installed fes does not spend.
        print(
            "note: PYTHONDONTWRITEBYTECODE is set: modules without a cached .pyc are "
            "compiled on every start (set PYTHONPYCACHEPREFIX and unset it to measure "
            "with cached bytecode)",
            file=sys.stderr,
        )
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
