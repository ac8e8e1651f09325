"""Where the suite's CPU goes: the README's test command (or any command)
run while every process on the machine is sampled from /proc, then the CPU
seconds summed by kind of process (a device, a host loop, a console, a
pytest worker, ...).

    python bench/suite_cpu.py [--every-s 0.1] [-- COMMAND ...]

Without a command it runs ``python -m tests`` (both phases). Why (issue 27):
the suite's first phase keeps both cores busy most of the time, so what
shortens it is less CPU, and this says whose. Stop 37's first run of it:
1071 CPU-s in the first phase, of which the virtual devices' processes
about 450 (72 started by the tests, each 4.4 CPU-s on average: 1 s to
start, the rest idling at their 1 kHz tick), the pytest workers 290, the
host loops and consoles about 110 each; an idle device then spent 19 % of
a core on input looks. Stop 38's run with a device loop that idled (one
wake-up per 10 ms when disarmed and quiet; reverted at the end of stop 38,
docs/realtime.md): 869 CPU-s for both phases, the
devices 224 (120 processes, 1.9 CPU-s each, now mostly their start), the
pytest workers 296, the host loops 101, other fes commands 91, the
consoles 56; both cores were no longer busy throughout (1.4 cores on
average), so what is left is as much waiting as CPU.

A process is seen from its first sample to its last, so one that lives
less than ``--every-s`` may be missed and each loses up to that much of
its end: the table is a lower bound, close for the long-lived kinds. Only
the command's own processes count (found by their parents; one whose
parent was never sampled is left out). A process started through
``stimulator.runtime.lifetime`` is counted under what it execs (its
command line when last seen)."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import threading
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TICKS_S = os.sysconf("SC_CLK_TCK")
# The command-line words that name a kind, looked for in this order.
KINDS = (
    ("device", re.compile(r"sim\.device_main|commands\.cli device|stimulator device")),
    ("host loop", re.compile(r"runtime\.loop_main")),
    ("console", re.compile(r"commands\.cli console")),
    ("console keeper", re.compile(r"console\.device_process")),
    ("bench plant", re.compile(r"sim\.bench_plant")),
    ("pytest worker", re.compile(r"exec\(eval\(sys\.stdin")),
    ("pytest", re.compile(r"-m pytest|-m tests\b")),
    ("other fes command", re.compile(r"commands\.cli \w+|-m stimulator\b")),
    ("browser", re.compile(r"chrom|playwright")),
    ("postgres", re.compile(r"postgres")),
)


@dataclass
class Seen:
    command: str
    cpu_s: float
    parent: int


def kind_of(command: str) -> str:
    for name, pattern in KINDS:
        if pattern.search(command):
            return name
    return "other"


def sample(seen: dict[tuple[int, int], Seen]) -> None:
    """One look at every process: its CPU so far and its command line."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            fields = stat[stat.rindex(")") + 2 :].split()
            key = (int(entry), int(fields[19]))  # pid and start time: pids are reused
            cpu_s = (int(fields[11]) + int(fields[12])) / TICKS_S
            raw = Path(f"/proc/{entry}/cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue  # gone between the listing and the read
        command = raw.replace(b"\0", b" ").decode(errors="replace").strip()
        if not command:
            continue  # a kernel thread
        got = seen.get(key)
        if got is None:
            seen[key] = Seen(command, cpu_s, int(fields[1]))
        else:
            got.cpu_s, got.command = cpu_s, command  # an exec changes the command line


def descendants(seen: dict[tuple[int, int], Seen], root: int) -> dict[tuple[int, int], Seen]:
    """The processes started (directly or not) by ``root``, as far as the
    samples saw their parents: not a neighbour's on the same machine."""
    ours = {root}
    grew = True
    while grew:
        grew = False
        for (pid, _start), process in seen.items():
            if pid not in ours and process.parent in ours:
                ours.add(pid)
                grew = True
    return {key: p for key, p in seen.items() if key[0] in ours}


def table(seen: dict[tuple[int, int], Seen]) -> list[str]:
    by_kind: dict[str, list[float]] = defaultdict(list)
    for process in seen.values():
        by_kind[kind_of(process.command)].append(process.cpu_s)
    total = sum(sum(v) for v in by_kind.values())
    rows = ["| kind | processes | CPU s | share | CPU s each |", "|---|---|---|---|---|"]
    for name, values in sorted(by_kind.items(), key=lambda kv: -sum(kv[1])):
        cpu = sum(values)
        rows.append(
            f"| {name} | {len(values)} | {cpu:.0f} | {cpu / total:.0%} | {cpu / len(values):.2f} |"
        )
    rows.append(f"| all | {len(seen)} | {total:.0f} | | |")
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--every-s", type=float, default=0.1, help="seconds between samples")
    parser.add_argument("command", nargs="*", help="the command (default: python -m tests)")
    args = parser.parse_args()
    command = args.command or [sys.executable, "-m", "tests"]
    seen: dict[tuple[int, int], Seen] = {}
    sample(seen)
    before = set(seen)  # what ran already is not the command's
    done = threading.Event()

    def sampler() -> None:
        while not done.wait(args.every_s):
            sample(seen)

    thread = threading.Thread(target=sampler, daemon=True)
    thread.start()
    started = time.monotonic()
    child = subprocess.Popen(command, cwd=ROOT)
    try:
        status = child.wait()
    except KeyboardInterrupt:
        status = child.wait()
    done.set()
    thread.join()
    sample(seen)
    ours = descendants({k: v for k, v in seen.items() if k not in before}, child.pid)
    wall_s = time.monotonic() - started
    print(f"\n{' '.join(command)}: exit {status}, {wall_s:.0f} s wall\n")
    print("\n".join(table(ours)))
    return status


if __name__ == "__main__":
    sys.exit(main())
