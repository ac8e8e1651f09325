"""Every benchmark of the project, one after another (never side by side: each
measures time on a 2-core machine), and one markdown table: each figure, its
target, and the reference it is compared with in the same run.

    python bench/run_all.py [--quick] [--only NAME,NAME...]

--quick shortens each benchmark (fewer samples) for a smoke run; the README's
table comes from a full run. --only runs the named benchmarks (their file
names without ``.py``) in the table's order: the real-time figures of issue
27 (link_latency,plant_speed,walker_latency,gating_cost) in one run take
about 4 minutes, where the whole table, with its soaks (20 demos, 20
take-overs), takes over an hour."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from tests.__main__ import phase_env  # noqa: E402  (the suite's bytecode cache rule)

Row = list[str]
Figure = tuple[str, str, str, str]  # figure, value, target, reference


def table(text: str) -> list[Row]:
    rows = []
    for line in text.splitlines():
        if line.startswith("|") and not line.startswith("|---"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows[1:] if rows else []  # without the header


def floor_target(row: Row) -> str:
    """Issue 27's target for the 1 Mbaud pty: its wire floor + 0.3 ms (a pty
    at 115200 has no baud rate of its own, so its floor is not its bound)."""
    if row[0].startswith("serial pty 1000000"):
        return f"<= {float(row[4]) + 0.3:.2f} ms (floor + 0.3)"
    return "—"


def link_latency(rows: list[Row]) -> list[Figure]:
    return [
        (f"command round trip p99, {r[0]}", f"{r[2]} ms", floor_target(r), f"wire floor {r[4]} ms")
        for r in rows
    ] + [
        (
            f"host pause -> fallback seen, {rows[1][0]}",
            f"{rows[1][5]} ms",
            "timeout + loop",
            "device timeout 100 ms",
        )
    ]


def plant_speed(rows: list[Row]) -> list[Figure]:
    return [
        (f"plant speed, {r[0]} ({r[1]} muscles)", r[2], r[3],
         f"solve_ivp {r[4]}, max diff {r[5]}")
        for r in rows
    ]  # fmt: skip


def walker_latency(rows: list[Row]) -> list[Figure]:
    out: list[Figure] = []
    base = rows[0]
    for r in rows:
        out.append((f"walker input -> device p50/p99/max, {r[0]}", f"{r[2]} ms", f"p99 {r[3]} ms",
                    f"no neighbour: {base[2]} ms"))  # fmt: skip
        out.append((f"loop lateness p50/p99/max, {r[0]}", f"{r[4]} ms", f"p99 {r[5]} ms",
                    f"no neighbour: {base[4]} ms"))  # fmt: skip
    return out


def wakeup_floor(rows: list[Row]) -> list[Figure]:
    return [
        (f"1 ms sleep, late p50/p99/max, {r[0]}, {r[1]}", f"{r[3]} ms", "the floor", r[4])
        for r in rows
    ]


def gating_cost(rows: list[Row]) -> list[Figure]:
    base = rows[0]
    return [
        (f"EMG gating per pulse, {r[0]} (6 ch, 50 Hz, 10 kHz)",
         f"p50 {r[2]} / p99 {r[3]} ms (CPU p99 {r[6]} ms)", r[7], f"exclusion p99 {base[3]} ms")
        for r in rows
    ]  # fmt: skip


def controller_cost(rows: list[Row]) -> list[Figure]:
    ref = rows[-1]
    return [
        (f"{r[0]} per tick (6 ch)", f"p50 {r[1]} / p99 {r[2]} ms", r[4],
         f"supervisor check p99 {ref[2]} ms")
        for r in rows[:-1]
    ]  # fmt: skip


def loop_timing(rows: list[Row]) -> list[Figure]:
    out: list[Figure] = []
    for r in rows:
        out.append((f"loop lateness p50/p99/max, {r[0]} (1 % frames lost)", f"{r[2]} ms",
                    "p99 <= 0.1, max <= 2 ms", r[7]))  # fmt: skip
        out.append((f"tick duration p50/p99/max, {r[0]}", f"{r[3]} ms", "p99 <= 2 ms", ""))
        out.append((f"heartbeat interval p99/max, {r[0]}", f"{r[5]} ms", "max <= 125 ms",
                    f"longest gap at the device {r[6]} ms"))  # fmt: skip
    return out


def demo_repeat(rows: list[Row]) -> list[Figure]:
    r = rows[0]
    return [("fes demo beside a CPU-busy process", f"{r[1]} complete", r[3], f"{r[2]} s a run")]


def console_load(rows: list[Row]) -> list[Figure]:
    ref = rows[0]
    return [
        (f"loop lateness with the console, {r[0]}", f"p99 {r[3]} / max {r[4]} ms", r[5],
         f"no page: p99 {ref[3]} ms")
        for r in rows[1:]
    ]  # fmt: skip


def console_stop(rows: list[Row]) -> list[Figure]:
    ref = rows[0]
    return [
        (f"console STOP -> device confirmed on the page, {r[0]}", f"max {r[5]} ms", r[9],
         f"loop running: max {ref[5]} ms; stop input max {r[7]} ms; {r[1]} confirmed")
        for r in rows[1:]
    ]  # fmt: skip


def evaluation_population(rows: list[Row]) -> list[Figure]:
    """The issue 15 targets table and the speed table of the evaluation bench."""
    out: list[Figure] = [
        (f"standing evaluation: {r[0]}", r[1], r[2], f"met: {r[3]}")
        for r in rows
        if r[0].startswith(("ratio ffb", "RMS error ffb"))
    ]
    speed = [r for r in rows if len(r) == 6 and r[1] in ("1", "2") and " x " in r[0]]
    two = next(r for r in speed if r[1] == "2")
    one = next(r for r in speed if r[1] == "1")
    out.append((f"evaluation speed {two[0]}, 2 workers", f"{two[2]} s", "<= 60 s",
                f"1 worker: {one[2]} s"))  # fmt: skip
    return out


def battery_runtime(rows: list[Row]) -> list[Figure]:
    return [
        (f"battery run time, {r[0]}", r[2], r[3] if r[3] != "—" else "—", f"pack {r[1]}")
        for r in rows
    ]


def local_exhaustive(rows: list[Row]) -> list[Figure]:
    return [
        (f"local-mode exhaustive check, {r[0]}, {r[1]}",
         f"{r[4]} states, {r[5]} transitions, depth {r[2]}",
         "closure or depth 12", f"closed: {r[3]}, {r[7]} s")
        for r in rows
    ]  # fmt: skip


def auth_cost(rows: list[Row]) -> list[Figure]:
    """bench/auth_cost.py: the round trip with tags beside the v2 baseline
    (its last table; the bus-load table before it has other columns)."""
    rows = [r for r in rows if len(r) == 6 and r[1].startswith(("no ", "yes"))]
    out: list[Figure] = []
    for plain, tagged in zip(rows[0::2], rows[1::2], strict=False):
        without = f"without: {plain[2]} / {plain[3]} ms; wire +{tagged[4]} ms at line rate"
        out.append((f"command round trip p50/p99 with tags, {tagged[0]}",
                    f"{tagged[2]} / {tagged[3]} ms", "—", without))  # fmt: skip
    return out


def link_flood(rows: list[Row]) -> list[Figure]:
    base = rows[0]
    return [
        (f"stance pulse gap / interval error p50/p99/max under a flood, {r[0]}",
         f"{r[4]} ms / {r[3]} ms", r[5], f"no flood: {base[4]} ms; {r[8]} frames dropped")
        for r in rows[1:]
    ]  # fmt: skip


def takeover_repeat(rows: list[Row]) -> list[Figure]:
    r = rows[0]  # the documented outcome; any other outcome is a row after it
    stall = "take-over after a 3 s host stall"
    return [
        (f"{stall} (--cut-at 12 --cut-for 3)", f"{r[1]} {r[0]}", r[5],
         f"presses dropped {r[2]} a run, seated {r[3]} s after the cut, {r[4]} s a run")
    ] + [(f"{stall}: {o[0]}", o[1], o[5], "") for o in rows[1:]]  # fmt: skip


def store_shipping(rows: list[Row]) -> list[Figure]:
    out: list[Figure] = []
    for r in rows:
        out.append((f"store shipping, {r[0]}", f"{r[1]} records/s", "—", "the journal: SQLite"))
        out.append((f"ship one demo-sized session ({r[2]} records), {r[0]}", f"{r[3]} s", "—", ""))
        out.append((f"progress view, 12 weeks x 3 sessions, {r[0]}", f"{r[4]} ms", "—", ""))
    return out


def store_lateness(rows: list[Row]) -> list[Figure]:
    return [
        (f"demo loop lateness p99 (median / worst), {r[0]}", f"{r[3]} ms", "same as no store",
         f"{r[1]} finished ok")
        for r in rows
    ]  # fmt: skip


def startup_cpu(rows: list[Row]) -> list[Figure]:
    return [(f"{r[0]}, CPU median", f"{r[1]} s", r[3], f"max {r[2]} s") for r in rows]


BENCHMARKS: list[tuple[str, list[str], list[str], Callable[[list[Row]], list[Figure]]]] = [
    ("link_latency.py", [], ["--n", "100", "--trials", "2"], link_latency),
    ("plant_speed.py", [], ["--seconds", "30", "--reference-s", "10"], plant_speed),
    ("wakeup_floor.py", [], ["--seconds", "3"], wakeup_floor),
    ("walker_latency.py", [], ["--events", "200"], walker_latency),
    ("gating_cost.py", [], ["--seconds", "5"], gating_cost),
    ("controller_cost.py", [], ["--seconds", "20"], controller_cost),
    ("console_load.py", [], ["--seconds", "10"], console_load),
    ("console_stop.py", [], ["--n", "5"], console_stop),
    ("loop_timing.py", [], ["--seconds", "8"], loop_timing),
    ("link_flood.py", [], ["--seconds", "1.5"], link_flood),
    ("auth_cost.py", [], ["--n", "100"], auth_cost),
    ("demo_repeat.py", [], ["--runs", "2"], demo_repeat),
    (
        "evaluation_population.py",
        ["--only", "headline,speed", "--no-figures"],
        ["--only", "headline,speed", "--quick"],
        evaluation_population,
    ),
    ("battery_runtime.py", [], [], battery_runtime),
    ("local_exhaustive.py", [], ["--depth", "5", "--full-depth", "3"], local_exhaustive),
    ("takeover_repeat.py", [], ["--runs", "2"], takeover_repeat),
    ("store_shipping.py", [], ["--quick"], store_shipping),
    ("store_lateness.py", [], ["--runs", "1"], store_lateness),
    ("startup_cpu.py", [], ["--runs", "2"], startup_cpu),
]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--only", help="comma-separated benchmark names (default: all)")
    args = parser.parse_args()
    known = [script.removesuffix(".py") for script, *_ in BENCHMARKS]
    only = known if args.only is None else [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = sorted(set(only) - set(known))
    if unknown or not only:
        asked = ", ".join(unknown) or "an empty list"
        parser.error(f"--only: {asked} is not a benchmark; known: {', '.join(known)}")
    # Bytecode cached (outside the tree) where the environment would compile
    # every module from source in every process: the start-up figures
    # (startup_cpu.py) are of a cached start, as a user's second run is.
    env = phase_env(dict(os.environ))
    figures: list[Figure] = []
    failed = []
    for script, full, quick, parse in BENCHMARKS:
        if script.removesuffix(".py") not in only:
            continue
        t0 = time.monotonic()
        proc = subprocess.run(
            [sys.executable, str(ROOT / "bench" / script), *(quick if args.quick else full)],
            capture_output=True, text=True, cwd=ROOT, env=env,
        )  # fmt: skip
        took = time.monotonic() - t0
        print(f"{script}: {took:.0f} s, exit {proc.returncode}", file=sys.stderr, flush=True)
        try:
            figures += parse(table(proc.stdout))
        except (IndexError, ValueError) as exc:
            failed.append(f"{script}: could not read its table ({exc}); exit {proc.returncode}")
            continue
        if proc.returncode != 0:
            tail = proc.stderr.strip().splitlines()[-1:] or [""]
            failed.append(f"{script}: exit {proc.returncode} after its table: {tail[0]}")
    print("| figure | value | target | reference (same run) |")
    print("|---|---|---|---|")
    for fig, value, target, ref in figures:
        print(f"| {fig} | {value} | {target} | {ref} |")
    for f in failed:
        print(f"\n{f}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
