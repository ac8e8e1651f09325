"""Where the time of one real-time path goes, from the stage marks of
hal/latency_trace.py (bench/walker_latency.py --trace, bench/link_latency.py
--trace): each occurrence of the path followed mark by mark, and per stage
the wall time and, when both marks are on one thread, that thread's CPU time
(the stage's own work; wall minus CPU is waiting: the GIL, the CPU, a sleep).
A stage whose two marks are on different threads (or processes) is a
hand-off: its wall time is a wake-up, and no CPU time is given.

The paths (``WALKER_PATH``, ``COMMAND_PATH``) are lists of steps, each a mark
name and the frames it may be about (empty: any)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from hal.catalog import load_catalog


@dataclass(frozen=True)
class Step:
    stage: str
    frames: tuple[str, ...] = ()  # catalog message names the mark's detail may be


@dataclass(frozen=True)
class StageStat:
    """One stage (``start`` mark -> ``end`` mark) over every traced occurrence."""

    start: str
    end: str
    handoff: bool  # the two marks on different threads
    wall_p50_ms: float
    wall_p99_ms: float
    wall_max_ms: float
    cpu_p50_ms: float | None
    cpu_p99_ms: float | None


@dataclass(frozen=True)
class Breakdown:
    stages: tuple[StageStat, ...]
    traced: int  # occurrences followed to the end
    started: int  # occurrences of the first step
    total_p50_ms: float
    total_p99_ms: float
    total_max_ms: float
    # Per occurrence, the CPU its one-thread stages took: the stages follow
    # one another and a thread's CPU over a stage is at most its wall time,
    # so each occurrence's total is at least its CPU on the path, and so is
    # every percentile. A latency target below these is out of reach with
    # this code on any scheduler (every hand-off instant); only less work
    # on the path moves it.
    cpu_path_p50_ms: float
    cpu_path_p99_ms: float


# A walker press on the device to the device's applied command: the device
# sends WalkerInput and its tag; the host's receiver reads both, verifies,
# tells the loop; the loop's tick submits; the sender thread seals, tags and
# writes; the device reads the command and its tag and applies it.
WALKER_PATH = (
    Step("dev_press"),
    Step("dev_tx", ("WalkerInput",)),
    Step("h_rx", ("WalkerInput",)),
    Step("h_rx", ("DeviceAuthenticator",)),
    Step("h_accepted", ("WalkerInput",)),
    Step("h_walker"),
    Step("h_tick"),
    Step("h_submit"),
    Step("h_sender"),
    Step("h_command"),
    Step("h_packed"),
    Step("h_sealed"),
    Step("h_written"),
    Step("dev_rx", ("SetChannel", "SetPhase")),
    Step("dev_rx", ("Authenticator",)),
    Step("dev_handled", ("Authenticator",)),
)

# One command to its ack, from the calling thread.
COMMAND_PATH = (
    Step("h_command"),
    Step("h_packed"),
    Step("h_sealed"),
    Step("h_written"),
    Step("dev_rx", ("SetSequence",)),  # bench/link_latency.py's command
    Step("dev_rx", ("Authenticator",)),
    Step("dev_tx", ("CommandAck",)),
    Step("h_rx", ("CommandAck",)),
    Step("h_rx", ("DeviceAuthenticator",)),
    Step("h_accepted", ("CommandAck",)),
    Step("h_ack_matched"),
    Step("h_ack_woke"),
)

# An occurrence not followed to its end within this long is left out (a
# press the host refused, a command that timed out).
WINDOW_NS = 100_000_000


def _label(step: Step) -> str:
    return f"{step.stage}[{'|'.join(step.frames)}]" if step.frames else step.stage


def _pct(values: Sequence[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def follow(
    rows: Sequence[Mapping[str, object]], path: Sequence[Step], ids: Mapping[str, int]
) -> tuple[list[list[Mapping[str, object]]], int]:
    """Each occurrence of ``path`` in ``rows`` (time order): the rows that
    matched its steps, each the first after the previous step's. Also how
    many occurrences started."""
    wanted = [frozenset(ids[f] for f in step.frames) for step in path]
    starts = [i for i, r in enumerate(rows) if r["stage"] == path[0].stage]
    found: list[list[Mapping[str, object]]] = []
    for n, i in enumerate(starts):
        end_i = starts[n + 1] if n + 1 < len(starts) else len(rows)
        t0 = int(rows[i]["t_ns"])  # type: ignore[call-overload]
        chain = [rows[i]]
        j = i + 1
        for step, frames in zip(path[1:], wanted[1:], strict=True):
            while j < end_i and not (
                rows[j]["stage"] == step.stage and (not frames or rows[j]["detail"] in frames)
            ):
                j += 1
            if j >= end_i or int(rows[j]["t_ns"]) - t0 > WINDOW_NS:  # type: ignore[call-overload]
                break
            chain.append(rows[j])
            j += 1
        if len(chain) == len(path):
            found.append(chain)
    return found, len(starts)


def breakdown(rows: Sequence[Mapping[str, object]], path: Sequence[Step]) -> Breakdown:
    catalog = load_catalog()
    names = {f for step in path for f in step.frames}
    ids = {name: catalog.frame_id(name) for name in names}
    chains, started = follow(rows, path, ids)
    stages: list[StageStat] = []
    cpu_paths = [0] * len(chains)
    for k in range(1, len(path)):
        walls = [_ns(c[k], "t_ns") - _ns(c[k - 1], "t_ns") for c in chains]
        same = [
            c[k]["pid"] == c[k - 1]["pid"] and c[k]["thread"] == c[k - 1]["thread"] for c in chains
        ]
        handoff = not any(same)
        cpus = [
            _ns(c[k], "cpu_ns") - _ns(c[k - 1], "cpu_ns")
            for c, s in zip(chains, same, strict=True)
            if s
        ]
        for n, (c, s) in enumerate(zip(chains, same, strict=True)):
            if s:
                cpu_paths[n] += _ns(c[k], "cpu_ns") - _ns(c[k - 1], "cpu_ns")
        stages.append(
            StageStat(
                _label(path[k - 1]),
                _label(path[k]),
                handoff,
                _pct(walls, 0.5) / 1e6 if walls else 0.0,
                _pct(walls, 0.99) / 1e6 if walls else 0.0,
                max(walls, default=0) / 1e6,
                _pct(cpus, 0.5) / 1e6 if cpus else None,
                _pct(cpus, 0.99) / 1e6 if cpus else None,
            )
        )
    totals = [_ns(c[-1], "t_ns") - _ns(c[0], "t_ns") for c in chains] or [0]
    return Breakdown(
        tuple(stages),
        len(chains),
        started,
        _pct(totals, 0.5) / 1e6,
        _pct(totals, 0.99) / 1e6,
        max(totals) / 1e6,
        _pct(cpu_paths or [0], 0.5) / 1e6,
        _pct(cpu_paths or [0], 0.99) / 1e6,
    )


def _ns(row: Mapping[str, object], key: str) -> int:
    value = row[key]
    assert isinstance(value, int)
    return value


def table(result: Breakdown) -> Iterable[str]:
    """The breakdown as markdown rows."""
    yield (
        f"{result.traced} of {result.started} traced end to end; total p50 / p99 / max "
        f"{result.total_p50_ms:.3f} / {result.total_p99_ms:.3f} / {result.total_max_ms:.3f} ms; "
        f"CPU on the path (a lower bound of the total) p50 / p99 "
        f"{result.cpu_path_p50_ms:.3f} / {result.cpu_path_p99_ms:.3f} ms\n"
    )
    yield "| stage | kind | wall p50 / p99 / max ms | CPU p50 / p99 ms |"
    yield "|---|---|---|---|"
    for s in result.stages:
        cpu = "—" if s.cpu_p50_ms is None else f"{s.cpu_p50_ms:.3f} / {s.cpu_p99_ms:.3f}"
        kind = "hand-off" if s.handoff else "one thread"
        yield (
            f"| {s.start} → {s.end} | {kind} | "
            f"{s.wall_p50_ms:.3f} / {s.wall_p99_ms:.3f} / {s.wall_max_ms:.3f} | {cpu} |"
        )
