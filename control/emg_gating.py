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

import math
from collections import deque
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
    """Features of one pulse's M-wave from a signal starting at t0_s."""
    start, end = window(pulse_t_s, next_onset_s, s)
    i_blank = math.ceil((start - t0_s) * fs_hz - 1e-9)
    i_end = math.floor((end - t0_s) * fs_hz + 1e-9)
    if i_blank < 0 or i_end > samples.shape[0] or i_end - i_blank < 10:
        return invalid(channel, pulse_t_s, "window outside the signal")
    seg = samples[i_blank:i_end].astype(float)
    if not np.all(np.isfinite(seg)):
        return invalid(channel, pulse_t_s, "non-finite samples in the window")
    t_rel = (i_blank + np.arange(seg.shape[0])) / fs_hz + t0_s - pulse_t_s
    if s.residual == "fit":
        seg = seg - _fitted_tail(seg, t_rel, fs_hz, s)
        keep = t_rel >= s.blank_ms / 1000
    else:
        keep = t_rel >= s.exclude_ms / 1000
    seg, t_rel = seg[keep], t_rel[keep]
    if seg.shape[0] < 10:
        return invalid(channel, pulse_t_s, "window too short after exclusion")
    hi, lo = int(np.argmax(seg)), int(np.argmin(seg))
    ptp = float(seg[hi] - seg[lo])
    thresh = 0.2 * max(abs(float(seg[hi])), abs(float(seg[lo])))
    above = np.flatnonzero(np.abs(seg) > thresh)
    first, last = (above[0], above[-1]) if above.size else (min(hi, lo), max(hi, lo))
    return MWave(
        channel,
        pulse_t_s,
        ptp,
        float(t_rel[first] * 1000),
        float((t_rel[last] - t_rel[first]) * 1000),
        float(np.sum(np.abs(seg[first : last + 1])) / fs_hz * 1000),
        True,
    )


def _fitted_tail(
    seg: NDArray[np.float64], t_rel: NDArray[np.float64], fs_hz: float, s: GatingSettings
) -> NDArray[np.float64]:
    """R·exp(−(t − t_blank)/τ) fitted by log-linear least squares on the first
    fit_span_ms after the blank, where the M-wave has not started."""
    n = max(3, int(s.fit_span_ms / 1000 * fs_hz))
    head = seg[:n]
    pos = head > 1e-3
    if pos.sum() < 3:
        return np.zeros_like(seg)
    x = t_rel[:n][pos] - s.blank_ms / 1000
    slope, intercept = np.polyfit(x, np.log(head[pos]), 1)
    if slope >= 0:
        return np.zeros_like(seg)
    return np.asarray(np.exp(intercept + slope * (t_rel - s.blank_ms / 1000)), dtype=float)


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
                    self.reference[ch] = float(np.median(self._ref_values[ch]))
            return None
        norm = wave.ptp_mv / self.reference[ch]
        recent = self._recent.setdefault(ch, deque(maxlen=self.smooth))
        recent.append(norm)
        return norm, max(0.0, 1.0 - float(np.median(recent)))
