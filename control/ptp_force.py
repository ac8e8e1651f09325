"""The PTP–force relation y = a·x^b (seed eq 2.2), both normalised to their
initial values, fitted per patient with scipy.optimize.curve_fit, and its
inverse as a force estimate from the M-wave, with an uncertainty from the
fit's covariance (delta method)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from control.errors import ControlError


class FitError(ControlError, ValueError):
    """The data cannot support a fit; the previous relation should be kept."""


@dataclass(frozen=True)
class PtpForceFit:
    a: float
    b: float
    a_sd: float
    b_sd: float
    cov_ab: float
    residual_sd: float
    n: int

    def force_ratio(self, ptp_ratio: float) -> tuple[float, float]:
        """Normalised force from normalised PTP, and its standard deviation."""
        if not ptp_ratio > 0:
            raise ValueError(f"PTP ratio {ptp_ratio} must be positive")
        x = (ptp_ratio / self.a) ** (1.0 / self.b)
        # x = (y/a)^(1/b): partial derivatives for the delta method.
        dx_da = -x / (self.a * self.b)
        dx_db = -x * math.log(ptp_ratio / self.a) / self.b**2
        dx_dy = x / (ptp_ratio * self.b)
        var = (
            dx_da**2 * self.a_sd**2
            + dx_db**2 * self.b_sd**2
            + 2 * dx_da * dx_db * self.cov_ab
            + (dx_dy * self.residual_sd) ** 2
        )
        return float(x), float(math.sqrt(max(var, 0.0)))


def fit_ptp_force(
    force_ratio: ArrayLike, ptp_ratio: ArrayLike, min_points: int = 20
) -> PtpForceFit:
    x = np.asarray(force_ratio, dtype=float)
    y = np.asarray(ptp_ratio, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    x, y = x[ok], y[ok]
    if x.size < min_points:
        raise FitError(f"{x.size} usable points, need {min_points}")
    if np.ptp(x) < 0.2:
        raise FitError(
            f"force varies by only {np.ptp(x):.2f} of its initial value: a fatiguing run is needed"
        )
    # scipy (about half a second of CPU) only for a fit: the loop and
    # every command that merely holds a fit stay without it.
    from scipy.optimize import curve_fit

    try:
        (a, b), cov = curve_fit(
            lambda xx, a, b: a * xx**b, x, y, p0=(1.0, 0.5), bounds=([1e-3, 1e-3], [10.0, 5.0])
        )
    except (RuntimeError, ValueError) as exc:
        raise FitError(f"curve_fit failed: {exc}") from exc
    if not np.all(np.isfinite(cov)):
        raise FitError("the fit's covariance is undefined")
    residual = y - a * x**b
    return PtpForceFit(
        float(a),
        float(b),
        float(math.sqrt(cov[0, 0])),
        float(math.sqrt(cov[1, 1])),
        float(cov[0, 1]),
        float(np.std(residual, ddof=2)),
        int(x.size),
    )
