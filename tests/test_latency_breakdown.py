"""The latency trace (hal/latency_trace.py) and its breakdown
(stimulator/benches/latency_breakdown.py) on made-up marks: each occurrence
followed step by step, stage walls and one-thread CPU, hand-offs apart, an
occurrence that never reached its end left out."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from hal import latency_trace
from hal.catalog import load_catalog
from stimulator.benches.latency_breakdown import Step, breakdown, follow

CATALOG = load_catalog()
ACK = CATALOG.frame_id("CommandAck")
STATUS = CATALOG.frame_id("DeviceStatus")

PATH = (Step("a"), Step("rx", ("CommandAck",)), Step("done"))


def row(
    stage: str, t_us: int, cpu_us: int, thread: str, detail: int = 0, pid: int = 1
) -> dict[str, object]:
    return {
        "stage": stage,
        "detail": detail,
        "t_ns": t_us * 1000,
        "cpu_ns": cpu_us * 1000,
        "thread": thread,
        "pid": pid,
    }


def t_ns(r: Mapping[str, object]) -> int:
    value = r["t_ns"]
    assert isinstance(value, int)
    return value


def test_each_occurrence_is_followed_to_the_first_matching_mark_of_each_step() -> None:
    rows = [
        row("a", 0, 0, "main"),
        row("rx", 100, 0, "rx", STATUS),  # another frame: not this step
        row("rx", 300, 50, "rx", ACK),
        row("done", 500, 80, "rx"),
        row("a", 1000, 0, "main"),
        row("rx", 1200, 90, "rx", ACK),
        row("done", 1600, 170, "rx"),
        row("a", 2000, 0, "main"),  # never acked: left out
    ]
    chains, started = follow(rows, PATH, {"CommandAck": ACK})
    assert started == 3
    assert [[t_ns(r) // 1000 for r in c] for c in chains] == [[0, 300, 500], [1000, 1200, 1600]]
    result = breakdown(rows, PATH)
    assert (result.traced, result.started) == (2, 3)
    first, second = result.stages
    assert first.handoff and first.cpu_p50_ms is None
    assert first.wall_max_ms == 0.3
    assert not second.handoff
    assert (second.wall_p50_ms, second.wall_max_ms) == (0.4, 0.4)
    assert second.cpu_p50_ms == 0.08
    assert result.total_max_ms == 0.6
    # Only the one-thread stage's CPU counts: 30 and 80 us.
    assert (result.cpu_path_p50_ms, result.cpu_path_p99_ms) == (0.08, 0.08)


def test_marks_are_kept_only_while_tracing_and_read_back_in_time_order(tmp_path: Path) -> None:
    latency_trace.mark("before")  # off: nothing kept
    latency_trace.start(tmp_path)
    latency_trace.mark("one", 7)
    latency_trace.mark("two")
    latency_trace.stop()
    latency_trace.mark("after")
    rows = latency_trace.load(tmp_path)
    assert [(r["stage"], r["detail"]) for r in rows] == [("one", 7), ("two", 0)]
    assert t_ns(rows[0]) <= t_ns(rows[1])


# A stage: (wall us, CPU us of the thread when it is a one-thread stage,
# None for a hand-off), CPU never above the wall.
_STAGE = st.integers(0, 5000).flatmap(
    lambda wall: st.tuples(st.just(wall), st.one_of(st.none(), st.integers(0, wall)))
)


@given(st.lists(st.lists(_STAGE, min_size=3, max_size=3), min_size=1, max_size=40))
def test_the_cpu_on_the_path_never_exceeds_the_total_at_any_percentile(
    occurrences: list[list[tuple[int, int | None]]],
) -> None:
    """What makes it a bound: every occurrence's total is at least its CPU
    on the path, so the p50 and the p99 are too."""
    path = (Step("a"), Step("b"), Step("c"), Step("d"))
    rows: list[dict[str, object]] = []
    t_us = 0
    for stages in occurrences:
        cpu_us = {"x": 0, "y": 0}
        thread = "x"
        rows.append(row("a", t_us, cpu_us[thread], thread))
        for name, (wall, cpu) in zip("bcd", stages, strict=True):
            if cpu is None:
                thread = "y" if thread == "x" else "x"
            else:
                cpu_us[thread] += cpu
            t_us += wall
            rows.append(row(name, t_us, cpu_us[thread], thread))
        t_us += 100_000  # the next occurrence well after this one's window
    result = breakdown(rows, path)
    assert result.traced == len(occurrences)
    assert result.total_p50_ms >= result.cpu_path_p50_ms
    assert result.total_p99_ms >= result.cpu_path_p99_ms
