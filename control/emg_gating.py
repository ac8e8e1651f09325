"""Artefact-suppressor gating of the EMG, synchronised to the device's own
pulse reports (seed 2.3), and M-wave features per pulse (seed 2.4).

Timing, from a pulse's onset t_k (device clock):

    [t_k, t_k + blank)             blanked: 0.3 ms pulse + ~0.5 ms repolarisation,
                                   1 ms by default (the seed's first monostable)
    [t_k + blank, t_end)           measuring window, t_end = next pulse onset of
                                   *any* channel − guard (the seed: 43 ms at 22 Hz
                                   leaves 1.45 ms before the next pulse)

so the window fits any frequency from 10 to 50 Hz and several channels firing
in sequence. Without a following pulse yet (the last one, or a missed sync
event) the window ends one nominal period after onset.

Residual artefact (≈ 3 mV, decaying in < 3 ms): **exclusion** by default —
features are measured from ``exclude_ms`` (3 ms) after onset, where the tail is
under 1 % and the M-wave (latency ≈ 4 ms) has not begun. The alternative,
``fit``, fits R·exp(−t/τ) to the first samples after the blank and subtracts
it; tests/test_emg_gating.py measures both against the ground truth.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class GatingSettings:
    blank_ms: float = 1.0
    guard_ms: float = 1.45
    exclude_ms: float = 3.0
    residual: Literal["exclude", "fit"] = "exclude"
    fit_span_ms: float = 1.5
    nominal_period_ms: float = 45.45


@dataclass(frozen=True)
class MWave:
    channel: int
    t_s: float
    ptp_mv: float
    latency_ms: float
    duration_ms: float
    area_mv_ms: float
    valid: bool
    reason: str = ""


def invalid(channel: int, t_s: float, reason: str) -> MWave:
    return MWave(channel, t_s, math.nan, math.nan, math.nan, math.nan, False, reason)


def window(t_s: float, next_onset_s: float | None, s: GatingSettings) -> tuple[float, float]:
    start = t_s + s.blank_ms / 1000
    end = (
        next_onset_s - s.guard_ms / 1000
        if next_onset_s is not None
        else t_s + (s.nominal_period_ms - s.guard_ms) / 1000
    )
    return start, end


def features(
    samples: NDArray[np.float64],
    fs_hz: float,
    t0_s: float,
    channel: int,
    pulse_t_s: float,
    next_onset_s: float | None,
    s: GatingSettings,
) -> MWave:
    """Features of one pulse's M-wave from a signal starting at t0_s.

    Runs once per pulse inside the host loop (6 channels at 50 Hz), so it
    works on index arithmetic and scalars where the old vector form built a
    time axis and a mask per pulse; a sample's time is the same expression,
    ``(i / fs_hz + t0_s) - pulse_t_s``, so the same samples are kept."""
    start, end = window(pulse_t_s, next_onset_s, s)
    i_blank = math.ceil((start - t0_s) * fs_hz - 1e-9)
    i_end = math.floor((end - t0_s) * fs_hz + 1e-9)
    if i_blank < 0 or i_end > samples.shape[0] or i_end - i_blank < 10:
        return invalid(channel, pulse_t_s, "window outside the signal")
    seg = np.asarray(samples[i_blank:i_end], dtype=float)
    if not np.isfinite(seg).all():
        return invalid(channel, pulse_t_s, "non-finite samples in the window")

    def t_rel(i: int) -> float:
        return (i_blank + i) / fs_hz + t0_s - pulse_t_s

    keep_from_s = s.blank_ms / 1000 if s.residual == "fit" else s.exclude_ms / 1000
    if s.residual == "fit":
        seg = seg - _fitted_tail(seg, fs_hz, s)
    first_kept = _first_at_or_after(t_rel, keep_from_s, seg.shape[0])
    seg = seg[first_kept:]
    if seg.shape[0] < 10:
        return invalid(channel, pulse_t_s, "window too short after exclusion")
    hi, lo = int(seg.argmax()), int(seg.argmin())
    top, bottom = float(seg[hi]), float(seg[lo])
    thresh = 0.2 * max(abs(top), abs(bottom))
    magnitude = np.abs(seg)
    above = magnitude > thresh
    if thresh > 0.0:  # the largest magnitude is above a fifth of itself
        first, last = int(above.argmax()), seg.shape[0] - 1 - int(above[::-1].argmax())
    else:  # a flat zero window: nothing is above the threshold
        first, last = min(hi, lo), max(hi, lo)
    t_first_s, t_last_s = t_rel(first_kept + first), t_rel(first_kept + last)
    return MWave(
        channel,
        pulse_t_s,
        top - bottom,
        t_first_s * 1000,
        (t_last_s - t_first_s) * 1000,
        float(magnitude[first : last + 1].sum()) / fs_hz * 1000,
        True,
    )


def _first_at_or_after(t_rel: Callable[[int], float], t_s: float, n: int) -> int:
    """The first index whose time is at least ``t_s`` (times rise with the
    index): a guess from the arithmetic, then corrected against the exact
    expression, so a sample on the boundary is judged as the mask judged it."""
    step_s = t_rel(1) - t_rel(0) if n > 1 else 1.0
    i = max(0, min(n, math.floor((t_s - t_rel(0)) / step_s) - 1))
    while i < n and t_rel(i) < t_s:
        i += 1
    while i > 0 and t_rel(i - 1) >= t_s:
        i -= 1
    return i


def _fitted_tail(seg: NDArray[np.float64], fs_hz: float, s: GatingSettings) -> NDArray[np.float64]:
    """R·exp(−(t − t_blank)/τ) fitted by log-linear least squares on the first
    fit_span_ms after the blank, where the M-wave has not started.

    Per pulse in the loop (6 channels at 50 Hz), so the samples' equal spacing
    does the work: with every head sample positive (the usual residual) the
    slope is one dot product with weights that depend only on the head's
    length, and the tail is exp of a line over a cached index."""
    n = max(3, int(s.fit_span_ms / 1000 * fs_hz))
    head = seg[:n]
    pos = head > 1e-3
    kept = int(np.count_nonzero(pos))
    if kept < 3:
        return np.zeros_like(seg)
    if kept == head.shape[0]:
        weights, centre = _slope_weights(kept)
        y = np.log(head)
        slope_per_sample = float(weights @ y)
        # The line through (centre, mean y), moved to the first sample.
        intercept = float(y.sum()) / kept - slope_per_sample * centre
    else:
        idx = np.flatnonzero(pos).astype(float)
        slope_per_sample, intercept = _line_fit(idx, np.log(head[pos]))
    if slope_per_sample >= 0:
        return np.zeros_like(seg)
    # In sample indices from the segment's first: the samples are equally
    # spaced, so the fit and the tail need no time axis.
    return np.asarray(np.exp(intercept + slope_per_sample * _index(seg.shape[0])), dtype=float)


@functools.lru_cache(maxsize=64)
def _slope_weights(n: int) -> tuple[NDArray[np.float64], float]:
    """Weights whose dot product with y is the least-squares slope over the
    indices 0..n-1 (per index), and the indices' mean."""
    i = np.arange(n, dtype=float)
    d = i - i.mean()
    weights = d / float((d * d).sum())
    weights.setflags(write=False)  # shared by every call
    return weights, float(i.mean())


@functools.lru_cache(maxsize=64)
def _index(n: int) -> NDArray[np.float64]:
    i = np.arange(n, dtype=float)
    i.setflags(write=False)  # shared by every call
    return i


def _line_fit(x: NDArray[np.float64], y: NDArray[np.float64]) -> tuple[float, float]:
    """Least-squares slope and intercept, the closed form of
    ``np.polyfit(x, y, 1)`` from four sums (``x`` here is a few sample
    indices, so the sums cancel nothing; ``ndarray.mean`` costs several
    microseconds a call, four times a pulse)."""
    n = float(x.shape[0])
    sx, sy = float(x.sum()), float(y.sum())
    sxx, sxy = float(x @ x), float(x @ y)
    slope = (n * sxy - sx * sy) / (n * sxx - sx * sx)
    return slope, (sy - slope * sx) / n


class FatigueMonitor:
    """Running normalised PTP and a fatigue index per channel.

    The reference is the median PTP of the first stable pulses — pulses
    ``skip`` .. ``skip + n_ref`` of a bout — so the early post-tetanic rise
    (seed 2.4: normalised values above one) shows as PTP_norm > 1 instead of
    being folded into the reference. fatigue index = 1 − median of the last
    ``smooth`` normalised values, clipped at 0."""

    def __init__(self, skip: int = 3, n_ref: int = 10, smooth: int = 11) -> None:
        self.skip, self.n_ref = skip, n_ref
        self._seen: dict[int, int] = {}
        self._ref_values: dict[int, list[float]] = {}
        self.reference: dict[int, float] = {}
        self._recent: dict[int, deque[float]] = {}
        self.smooth = smooth

    def update(self, wave: MWave) -> tuple[float, float] | None:
        """(normalised PTP, fatigue index) once the reference exists."""
        if not wave.valid:
            return None
        ch = wave.channel
        k = self._seen.get(ch, 0)
        self._seen[ch] = k + 1
        if ch not in self.reference:
            if k >= self.skip:
                self._ref_values.setdefault(ch, []).append(wave.ptp_mv)
                if len(self._ref_values[ch]) == self.n_ref:
                    self.reference[ch] = _median(self._ref_values[ch])
            return None
        norm = wave.ptp_mv / self.reference[ch]
        recent = self._recent.setdefault(ch, deque(maxlen=self.smooth))
        recent.append(norm)
        return norm, max(0.0, 1.0 - _median(recent))


def _median(values: Iterable[float]) -> float:
    """np.median's value for a handful of floats, without building an array
    per pulse (a tenth of its cost at these sizes)."""
    ordered = sorted(values)
    n = len(ordered)
    mid = n // 2
    return ordered[mid] if n % 2 else (ordered[mid - 1] + ordered[mid]) / 2
