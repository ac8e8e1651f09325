"""Patient calibration fits: the recruitment curve from a ramp (seed 2.2:
30 → 220 mA in 6 s up and 6 s down), the fatigue model from a sustained
contraction, and (control.ptp_force) the PTP–force relation.

Each fit either returns parameters with 95 % confidence intervals (from
curve_fit's covariance) or raises ``CalibrationError`` saying why the data
cannot support it — a flat ramp, a noisy one, a fit that does not converge,
parameters outside what a muscle can have — so the caller keeps the old
profile."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from control.errors import ControlError
from control.muscle_model import FatigueModel, RecruitmentCurve

Z95 = 1.96
MIN_R2 = 0.95
DEFAULT_TAU_RECOVERY_S = 300.0


class CalibrationError(ControlError, ValueError):
    """The data cannot support this fit; keep the previous calibration."""


@dataclass(frozen=True)
class RecruitmentFit:
    curve: RecruitmentCurve
    ci95: dict[str, float]  # half-widths
    r2: float
    n: int


@dataclass(frozen=True)
class FatigueFit:
    model: FatigueModel
    ci95: dict[str, float]
    r2: float
    test_recruited: float


def ramp_schedule(
    ceiling_ma: float,
    frequency_hz: float,
    start_ma: float = 30.0,
    peak_ma: float = 220.0,
    up_s: float = 6.0,
    down_s: float = 6.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pulse times and currents of the ramp, the peak bounded by the ceiling."""
    peak = min(peak_ma, ceiling_ma)
    if peak <= start_ma:
        raise CalibrationError(
            f"ceiling {ceiling_ma:g} mA is at or below the ramp start {start_ma:g} mA"
        )
    t = np.arange(0.0, up_s + down_s, 1.0 / frequency_hz)
    current = np.where(
        t < up_s,
        start_ma + (peak - start_ma) * t / up_s,
        peak - (peak - start_ma) * (t - up_s) / down_s,
    )
    return t, current


def _r2(y: NDArray[np.float64], fit: NDArray[np.float64]) -> float:
    ss_res = float(np.sum((y - fit) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else 0.0


def _ci(cov: NDArray[np.float64], names: list[str]) -> dict[str, float]:
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return {n: float(Z95 * s) for n, s in zip(names, sd, strict=True)}


def _fit(
    f: Callable[..., NDArray[np.float64]],
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    p0: list[float],
    bounds: tuple[list[float], list[float]],
    what: str,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    # Imported here: scipy.optimize is about 1 s of CPU, and every console
    # process (which imports this module for its calibration jobs) paid it
    # at start whether or not a calibration ever ran (issue 27).
    from scipy.optimize import curve_fit

    try:
        popt, pcov = curve_fit(f, x, y, p0=p0, bounds=bounds, maxfev=20_000)
    except (RuntimeError, ValueError) as exc:
        raise CalibrationError(f"{what}: the fit did not converge ({exc})") from exc
    if not np.all(np.isfinite(pcov)):
        raise CalibrationError(f"{what}: parameters not identifiable from these data")
    return popt, pcov


def fit_recruitment(current_ma: ArrayLike, force_n: ArrayLike) -> RecruitmentFit:
    """Eq 2.1 (threshold, slope, midpoint) and the saturation force from the
    rising half of a ramp (the falling half is shifted by derecruitment
    hysteresis, seed 2.2)."""
    x = np.asarray(current_ma, dtype=float)
    y = np.asarray(force_n, dtype=float)
    if x.shape != y.shape or x.size < 20:
        raise CalibrationError(f"recruitment: need >= 20 paired samples, got {x.size}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise CalibrationError("recruitment: non-finite samples in the ramp")
    rising = np.concatenate([[True], np.diff(x) > 0])
    x, y = x[rising], y[rising]
    span = float(np.percentile(y, 95) - np.percentile(y, 5))
    if span < max(5.0, 0.1 * float(np.max(np.abs(y)))):
        raise CalibrationError(
            f"recruitment: flat ramp — force varies by {span:.1f} N between "
            f"{x.min():.0f} and {x.max():.0f} mA (electrode placement or contact?)"
        )

    def model(
        i: NDArray[np.float64], th: float, s: float, m: float, fmax: float
    ) -> NDArray[np.float64]:
        base = np.tanh(s * (th - m))
        r = (np.tanh(s * (i - m)) - base) / (1 - base)
        return np.asarray(fmax * np.clip(np.where(i > th, r, 0.0), 0.0, 1.0), dtype=float)

    ymax = float(np.max(y))
    lo, hi = float(x.min()), float(x.max())
    p0 = [lo + 0.1 * (hi - lo), 4.0 / (hi - lo), 0.5 * (lo + hi), 1.2 * ymax]
    bounds = ([0.0, 1e-4, 0.0, 0.5 * ymax], [hi, 1.0, 2 * hi, 5 * ymax])
    popt, pcov = _fit(model, x, y, p0, bounds, "recruitment")
    r2 = _r2(y, model(x, *popt))
    if r2 < MIN_R2:
        raise CalibrationError(
            f"recruitment: noisy ramp — the fit explains R² = {r2:.2f} of the force "
            f"variance (< {MIN_R2}); repeat with the limb fixed"
        )
    th, s, m, fmax = (float(v) for v in popt)
    if th >= m:
        raise CalibrationError(
            f"recruitment: implausible fit, threshold {th:.0f} mA above midpoint {m:.0f} mA"
        )
    return RecruitmentFit(
        RecruitmentCurve(th, s, m, fmax),
        _ci(pcov, ["threshold_ma", "slope_per_ma", "midpoint_ma", "max_force_n"]),
        r2,
        int(x.size),
    )


def fit_fatigue(
    t_s: ArrayLike,
    force_n: ArrayLike,
    recruited: float,
    tau_recovery_s: float = DEFAULT_TAU_RECOVERY_S,
) -> FatigueFit:
    """φ(t) = floor + (1 − floor) exp(−r t / τ) for a sustained contraction at
    constant recruitment r (the model's solution with the fibres all
    stimulated); τ is reported at full recruitment. The recovery constant is
    not identifiable from this test and is passed in (docs/controllers.md)."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(force_n, dtype=float)
    if t.shape != y.shape or t.size < 20:
        raise CalibrationError(f"fatigue: need >= 20 samples, got {t.size}")
    if not 0.05 <= recruited <= 1.0:
        raise CalibrationError(f"fatigue: test recruitment {recruited:.2f} outside 0.05-1")
    f0 = float(np.median(y[: max(3, t.size // 50)]))
    if f0 <= 0:
        raise CalibrationError("fatigue: no force at the start of the test")
    drop = 1.0 - float(np.median(y[-max(3, t.size // 20) :])) / f0
    if drop < 0.1:
        raise CalibrationError(
            f"fatigue: force fell only {100 * drop:.0f} % over {t[-1] - t[0]:.0f} s; "
            "stimulate longer or harder to see the fatigue"
        )

    def model(
        tt: NDArray[np.float64], f_start: float, floor: float, tau: float
    ) -> NDArray[np.float64]:
        decay = np.exp(-recruited * (tt - t[0]) / tau)
        return np.asarray(f_start * (floor + (1 - floor) * decay), dtype=float)

    popt, pcov = _fit(
        model, t, y, [f0, 0.3, 60.0], ([0.5 * f0, 0.0, 1.0], [2 * f0, 0.95, 5000.0]), "fatigue"
    )
    r2 = _r2(y, model(t, *popt))
    if r2 < 0.9:
        raise CalibrationError(f"fatigue: the decay fits poorly (R² = {r2:.2f} < 0.9)")
    _f, floor, tau = (float(v) for v in popt)
    ci = _ci(pcov, ["f_start", "floor", "tau_fatigue_s"])
    del ci["f_start"]
    if not math.isfinite(tau):
        raise CalibrationError("fatigue: time constant not identifiable")
    return FatigueFit(FatigueModel(tau, floor, tau_recovery_s), ci, r2, recruited)
