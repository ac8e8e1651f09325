"""Alignment of an EMG source that is not stamped with the device clock (an
amplifier with its own ADC clock and its own connection to the host), so the
device's pulse reports can gate it.

The amplifier's suppressor is triggered by the stimulator's sync line, so each
pulse shows in its signal as the start of a run of exact zeros (the blank).
Pairs (blank onset in source time, PulseSync time on the device clock) give a
least-squares line t_dev = offset + ratio · t_src over the latest pairs, which
follows an offset and a rate difference (drift) of the two clocks.

A regular pulse train is ambiguous modulo its period: the first pairs need a
coarse offset better than a third of the period (the host's arrival times of
both streams give a few ms). After that the fit tracks on its own, also past
the period: 100 ppm over 3 minutes is 18 ms.

Use: feed pulses (device time) and blocks (source time); gate in *source*
time — ``to_source`` maps each pulse — so the blocks stay contiguous, and map
feature times back with ``to_device``. Counted: ``pairs``, ``outliers``
(onsets too far from any pulse), ``unmatched_onsets`` (no pulse came)."""

from __future__ import annotations

import math
from collections import Counter, deque

import numpy as np
from numpy.typing import NDArray

MIN_BLANK_S = 0.0006
LOCK_PAIRS = 10
MATCH_LOCKED_S = 0.001
PENDING_S = 1.0


class ClockAligner:
    def __init__(
        self,
        sample_rate_hz: float,
        coarse_offset_s: float,
        period_s: float,
        window_pairs: int = 200,
    ) -> None:
        self.fs = float(sample_rate_hz)
        self.offset_s = coarse_offset_s
        self.ratio = 1.0
        self.period_s = period_s
        self.counters: Counter[str] = Counter()
        self._pairs: deque[tuple[float, float]] = deque(maxlen=window_pairs)
        self._pulses: deque[float] = deque(maxlen=2000)
        self._pending: deque[float] = deque()
        self._min_run = max(2, round(MIN_BLANK_S * self.fs))
        self._run = 0
        self._run_start_s = 0.0
        self._next_t_s: float | None = None

    @property
    def locked(self) -> bool:
        return len(self._pairs) >= LOCK_PAIRS

    def to_device(self, t_src_s: float) -> float:
        return self.offset_s + self.ratio * t_src_s

    def to_source(self, t_dev_s: float) -> float:
        return (t_dev_s - self.offset_s) / self.ratio

    def add_pulse(self, t_dev_s: float) -> None:
        self._pulses.append(t_dev_s)
        self._match_pending()

    def add_block(self, t0_src_s: float, samples: NDArray[np.float64]) -> None:
        """Find blank onsets (source time) in a block; blocks must come in order."""
        if self._next_t_s is not None and abs(t0_src_s - self._next_t_s) > 1.5 / self.fs:
            self._run = 0  # a gap: a run cannot continue across it
        zero = np.asarray(samples) == 0.0
        for k, z in enumerate(zero):
            if z:
                if self._run == 0:
                    self._run_start_s = t0_src_s + k / self.fs
                self._run += 1
                if self._run == self._min_run:
                    self._pending.append(self._run_start_s)
            else:
                self._run = 0
        self._next_t_s = t0_src_s + zero.size / self.fs
        self._match_pending()

    def _match_pending(self) -> None:
        if not self._pulses:
            return
        pulses = np.fromiter(self._pulses, float)
        tolerance = MATCH_LOCKED_S if self.locked else self.period_s / 3
        keep: deque[float] = deque()
        while self._pending:
            onset = self._pending.popleft()
            predicted = self.to_device(onset)
            k = int(np.searchsorted(pulses, predicted))
            near = [pulses[j] for j in (k - 1, k) if 0 <= j < pulses.size]
            best = min(near, key=lambda p: abs(p - predicted))
            if abs(best - predicted) <= tolerance:
                self._add_pair(onset, best)
            elif predicted > pulses[-1]:
                if predicted - pulses[-1] > PENDING_S:
                    self.counters["unmatched_onsets"] += 1
                else:
                    keep.append(onset)  # its pulse report may still come
            else:
                self.counters["outliers"] += 1
        self._pending = keep

    def _add_pair(self, onset_src_s: float, pulse_dev_s: float) -> None:
        self._pairs.append((onset_src_s, pulse_dev_s))
        self.counters["pairs"] += 1
        if len(self._pairs) < 2:
            self.offset_s = pulse_dev_s - self.ratio * onset_src_s
            return
        src, dev = (np.array(c) for c in zip(*self._pairs, strict=True))
        span = src[-1] - src[0]
        if span < 5 * self.period_s:
            # Too short a baseline for a rate: offset only.
            self.offset_s = float(np.median(dev - self.ratio * src))
            return
        # Centred fit: the slope does not leak into the offset's rounding.
        sc, dc = float(src.mean()), float(dev.mean())
        ratio = float(np.sum((src - sc) * (dev - dc)) / np.sum((src - sc) ** 2))
        if math.isfinite(ratio) and abs(ratio - 1.0) < 0.01:
            self.ratio = ratio
        self.offset_s = dc - self.ratio * sc
