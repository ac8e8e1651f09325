"""The host loop's record of itself: how late each tick woke and how long it
took (``LoopStats``, with the worst ticks and where the other threads were
then), and what each tick commanded against what the device reported
(``TimelineRow``)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

from control.realtime import where_other_threads_are

__all__ = ["LoopStats", "TimelineRow"]


@dataclass
class LoopStats:
    """Lateness (wake-up after the deadline) and duration of the latest ticks
    (bounded: 5 minutes at 50 Hz); the percentiles describe that window."""

    lateness_ns: deque[int] = field(default_factory=lambda: deque(maxlen=15_000))
    tick_ns: deque[int] = field(default_factory=lambda: deque(maxlen=15_000))
    ticks: int = 0
    overruns: int = 0  # ticks that ended past the next deadline
    commands: int = 0
    command_errors: int = 0
    gc_collections: int = 0
    gc_max_ns: int = 0  # the longest idle-time collection
    # The worst wake-ups and ticks past NOTE_NS: (ms, tick, where the other
    # threads were), the bench's clue to what held the loop up.
    worst_late: list[tuple[float, int, str]] = field(default_factory=list)
    worst_ticks: list[tuple[float, int, str]] = field(default_factory=list)

    NOTE_NS = 1_000_000
    NOTES_KEPT = 5

    def note(self, worst: list[tuple[float, int, str]], ns: int) -> None:
        """Keep ``ns`` among the worst if it is one of them (at most NOTES_KEPT)."""
        if len(worst) >= self.NOTES_KEPT and ns / 1e6 <= worst[-1][0]:
            return
        worst.append((round(ns / 1e6, 3), self.ticks, where_other_threads_are()))
        worst.sort(key=lambda w: -w[0])
        del worst[self.NOTES_KEPT :]

    def worst(self) -> dict[str, list[dict[str, Any]]]:
        def rows(worst: list[tuple[float, int, str]]) -> list[dict[str, Any]]:
            return [{"ms": ms, "tick": tick, "other_threads": where} for ms, tick, where in worst]

        return {"late": rows(self.worst_late), "slow": rows(self.worst_ticks)}

    def summary(self) -> dict[str, float]:
        def q(values: deque[int], p: float) -> float:
            ordered = sorted(values) or [0]
            return ordered[min(len(ordered) - 1, int(p * len(ordered)))] / 1e6

        return {
            "ticks": self.ticks,
            "lateness_p50_ms": q(self.lateness_ns, 0.5),
            "lateness_p99_ms": q(self.lateness_ns, 0.99),
            "lateness_max_ms": q(self.lateness_ns, 1.0),
            "tick_p50_ms": q(self.tick_ns, 0.5),
            "tick_p99_ms": q(self.tick_ns, 0.99),
            "tick_max_ms": q(self.tick_ns, 1.0),
            "overruns": self.overruns,
            "commands": self.commands,
            "command_errors": self.command_errors,
            "gc_collections": self.gc_collections,
            "gc_max_ms": self.gc_max_ns / 1e6,
        }


@dataclass
class TimelineRow:
    t_s: float
    state: str
    commanded_ma: dict[int, float]
    reported_ma: dict[int, float]
