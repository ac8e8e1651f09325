"""The README's test command, run again and again beside a CPU-busy process:
the condition a clinic laptop or a busy CI runner gives the suite.

    python bench/suite_under_load.py [--runs 5] [--burners 1] [-- PYTEST ARGS]

Each run is ``python -m tests`` (both phases) with ``FES_NO_RERUNS=1``, so
that no failure hides behind a rerun, not even in the modules of
``tests/realtime_modules.py``. The burners
are plain busy loops at normal priority, one per ``--burners``, started before
the first run and ended after the last.

Prints one row per run (wall time, passed, failed, reruns, exit status) and a
final line; exits 1 if any run failed or reran."""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BURN = "while True:\n    pass\n"
# How long a stopped suite has to tear its tests down before it is killed.
STOP_GRACE_S = 30.0
SUMMARY = re.compile(r"(\d+) (passed|failed|rerun|error|errors)\b")
FINAL = re.compile(r"^(\d+ \w+(, )?)+.* in [\d.]+s\b")


@dataclass(frozen=True)
class Run:
    wall_s: float
    passed: int
    failed: int
    reruns: int
    status: int


def counts(output: str) -> tuple[int, int, int]:
    """Passed, failed (and errors) and reruns, summed over both phases'
    final lines."""
    passed = failed = reruns = 0
    for line in output.splitlines():
        # A phase's last line: "== 3 failed, 1238 passed ... in 714.20s ==",
        # or without the rules under -q.
        text = line.strip("= ")
        if not FINAL.match(text):
            continue
        for number, word in SUMMARY.findall(line):
            if word == "passed":
                passed += int(number)
            elif word == "rerun":
                reruns += int(number)
            else:
                failed += int(number)
    return passed, failed, reruns


def one_run(index: int, args: list[str], log_dir: Path) -> Run:
    start = time.monotonic()
    # Its own process group: stopped, the bench ends the whole suite (its
    # phases, workers, devices), not only the command it started.
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests", "-q", *args],
        cwd=ROOT,
        env=os.environ | {"FES_NO_RERUNS": "1"},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        stdout, stderr = proc.communicate()
    except BaseException:
        # Ctrl-C first, as at a terminal: pytest tears its fixtures down, so
        # the consoles and devices the tests started (in sessions of their
        # own, outside this group) are ended too; then whatever is left.
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        raise
    wall_s = time.monotonic() - start
    output = stdout + stderr
    (log_dir / f"run-{index}.log").write_text(output)
    return Run(wall_s, *counts(output), proc.returncode)


def _stop_on_sigterm() -> None:
    """SIGTERM ends the bench as Ctrl-C does: the suite and the burners too."""

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--burners", type=int, default=1)
    parser.add_argument("--logs", type=Path, default=Path("/tmp/fes-suite-under-load"))
    parser.add_argument("pytest_args", nargs="*")
    opts = parser.parse_args(argv)
    opts.logs.mkdir(parents=True, exist_ok=True)
    _stop_on_sigterm()
    burners = [subprocess.Popen([sys.executable, "-c", BURN]) for _ in range(opts.burners)]
    runs: list[Run] = []
    try:
        print("| run | wall (s) | passed | failed | reruns | exit |")
        print("|---|---|---|---|---|---|")
        for i in range(1, opts.runs + 1):
            r = one_run(i, opts.pytest_args, opts.logs)
            runs.append(r)
            print(f"| {i} | {r.wall_s:.0f} | {r.passed} | {r.failed} | {r.reruns} | {r.status} |")
            sys.stdout.flush()
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
        return 130
    finally:
        for b in burners:
            b.kill()
            b.wait()
    bad = [r for r in runs if r.status != 0 or r.failed or r.reruns]
    print(
        f"{len(runs)} runs beside {opts.burners} busy process(es): "
        f"{sum(r.failed for r in runs)} failures, {sum(r.reruns for r in runs)} reruns, "
        f"max wall {max(r.wall_s for r in runs):.0f} s; logs in {opts.logs}"
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
