"""Swings bounded over time, not one at a time (issue 25, item 2): each leg's
swings over a trailing window, the double stance since the last swing, and
the rules both ends apply with the same numbers (the device from its stored
safety configuration, the host's walker core from the programme's limits).

Without them one leg could chain 1.5 s swings with 21–28 ms of double stance
(98 % of 7 s in swing): every swing was within its own maximum, none of the
stance between them was. Times are integers in µs on the caller's monotonic
clock; the ledger keeps only what the window can still see."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

Side = Literal["l", "r"]


@dataclass(frozen=True)
class SwingBounds:
    """The stored bounds: a swing starts only after ``min_double_stance_us``
    of double stance, and a leg spends at most ``max_share_pct`` % of any
    ``window_us`` in swing (the device ends a swing that reaches it)."""

    min_double_stance_us: int
    window_us: int
    max_share_pct: int

    @property
    def budget_us(self) -> int:
        return self.window_us * self.max_share_pct // 100


@dataclass
class SwingLedger:
    spans: dict[str, list[tuple[int, int]]] = field(default_factory=lambda: {"l": [], "r": []})
    current: tuple[str, int] | None = None  # the side in swing and since when
    last_end_us: int | None = None

    def start(self, side: str, now_us: int) -> None:
        self.end(now_us)
        self.current = (side, now_us)

    def end(self, now_us: int) -> None:
        if self.current is None:
            return
        side, since = self.current
        self.spans.setdefault(side, []).append((since, max(now_us, since)))
        self.current = None
        self.last_end_us = now_us

    def clear(self) -> None:
        """Seated: a new stand starts with a clean window. The last swing's
        end is kept: an e-stop, a reset and a stand-up sent in one burst must
        not make a swing right after the last one."""
        self.spans = {"l": [], "r": []}
        if self.current is not None:
            self.last_end_us = self.current[1]
        self.current = None

    def swing_us(self, side: str, now_us: int, window_us: int) -> int:
        """How long ``side`` was in swing in the window ending now."""
        start = now_us - window_us
        kept = [(a, b) for a, b in self.spans.get(side, []) if b > start]
        self.spans[side] = kept
        total = sum(
            min(b, now_us) - max(a, start) for a, b in kept if min(b, now_us) > max(a, start)
        )
        if self.current is not None and self.current[0] == side:
            total += max(0, now_us - max(self.current[1], start))
        return total

    def refusal(self, side: str, now_us: int, bounds: SwingBounds) -> tuple[str, str] | None:
        """Why a swing of ``side`` may not start now: ("double_stance" or
        "swing_share", a sentence), or None: it may."""
        if self.last_end_us is not None:
            stance_us = now_us - self.last_end_us
            if stance_us < bounds.min_double_stance_us:
                return (
                    "double_stance",
                    f"double stance {stance_us / 1000:.0f} ms since the last swing; "
                    f"at least {bounds.min_double_stance_us / 1000:.0f} ms",
                )
        used = self.swing_us(side, now_us, bounds.window_us)
        if used >= bounds.budget_us:
            return (
                "swing_share",
                f"leg {side} in swing {used / 1000:.0f} ms of the last "
                f"{bounds.window_us / 1000:.0f} ms; at most {bounds.max_share_pct} %",
            )
        return None

    def over_budget(self, now_us: int, bounds: SwingBounds) -> bool:
        """The swing in progress has used its leg's share of the window."""
        if self.current is None:
            return False
        return self.swing_us(self.current[0], now_us, bounds.window_us) >= bounds.budget_us
