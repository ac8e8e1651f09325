"""The console's fatigue warning (issue 29, item 8: a quadriceps force that
fell 430 → 150 N in two minutes gave none).

The rule, in one place (docs/console.md says it in words): while the patient
stands, a quadriceps whose force falls by more than ``FALL_FRACTION`` of its
highest value in the last ``WINDOW_S`` seconds, with its commanded current
not lowered meanwhile (by more than ``CURRENT_SLACK_FRACTION``), is tiring:
the console warns once and proposes sitting down. Forces under ``MIN_PEAK_N``
are not a stance worth judging; a warned channel is not warned again within
the window. Leaving the stance (sitting down, a stop) clears the history, so
the sit-down's own fall is never taken for fatigue."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

FALL_FRACTION = 0.40  # a fall of more than 40 % of the window's peak ...
WINDOW_S = 120.0  # ... within 2 min
CURRENT_SLACK_FRACTION = 0.05  # the current lowered by the clinician is no fatigue
MIN_PEAK_N = 50.0


@dataclass(frozen=True)
class FatigueWarning:
    channel: int
    role: str
    peak_n: float
    now_n: float
    over_s: float

    @property
    def fall_pct(self) -> float:
        return 100.0 * (1.0 - self.now_n / self.peak_n)

    def words(self) -> str:
        name = self.role.replace("_", " ")
        return (
            f"fatigue: {name} (ch {self.channel}) force fell {self.peak_n:.0f} → "
            f"{self.now_n:.0f} N (−{self.fall_pct:.0f} %) in {self.over_s / 60:.1f} min at the "
            "same current: propose sitting down"
        )


@dataclass
class _Sample:
    t_s: float
    force_n: float
    current_ma: float


@dataclass
class FatigueWatch:
    """``roles``: channel → muscle role; only quadriceps are watched."""

    roles: dict[int, str]
    _history: dict[int, deque[_Sample]] = field(default_factory=dict)
    _warned_s: dict[int, float] = field(default_factory=dict)

    def observe(
        self,
        t_s: float,
        standing: bool,
        force_n: dict[int, float],
        commanded_ma: dict[int, float],
    ) -> list[FatigueWarning]:
        """One sample (``t_s``: any monotonic clock); the warnings it raises."""
        if not standing:
            self._history.clear()
            return []
        out = []
        for ch, role in self.roles.items():
            if not role.startswith("quad") or ch not in force_n:
                continue
            hist = self._history.setdefault(ch, deque())
            hist.append(_Sample(t_s, float(force_n[ch]), float(commanded_ma.get(ch, 0.0))))
            while hist and hist[0].t_s < t_s - WINDOW_S:
                hist.popleft()
            warning = self._judge(ch, role, hist, t_s)
            if warning is not None:
                self._warned_s[ch] = t_s
                out.append(warning)
        return out

    def _judge(self, ch: int, role: str, hist: deque[_Sample], t_s: float) -> FatigueWarning | None:
        warned = self._warned_s.get(ch)
        if warned is not None and t_s - warned < WINDOW_S:
            return None
        now = hist[-1]
        peak = max(hist, key=lambda s: s.force_n)
        if peak.force_n < MIN_PEAK_N or now.force_n >= (1.0 - FALL_FRACTION) * peak.force_n:
            return None
        if now.current_ma < (1.0 - CURRENT_SLACK_FRACTION) * peak.current_ma:
            return None  # the current was lowered: the force follows it
        return FatigueWarning(ch, role, peak.force_n, now.force_n, now.t_s - peak.t_s)
