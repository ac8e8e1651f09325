"""Recruitment (seed eq 2.1): F = a·tanh(b(x − c)) + d, normalised to the
maximal force, with a threshold below which nothing is recruited.

The seed fits eq 2.1 per subject with ``a`` and ``d`` as "translation of axes".
We pin them: d makes the force zero at the threshold x_th (the seed's ~30 mA),
a makes it one at saturation (x → ∞), so only the recruitment coefficients b,
c and the threshold are per-subject parameters:

    r(x) = (tanh(b(x − c)) − tanh(b(x_th − c))) / (1 − tanh(b(x_th − c))),  x ≥ x_th

Pulse width enters through the charge: the effective intensity is scaled by
the Lapicque strength–duration relation I_th(w) = I_rh·(1 + w_c/w), i.e.
x = I · (w/(w + w_c)) / (w_ref/(w_ref + w_c)), with the chronaxie w_c of motor
nerves (100–700 µs; 250 µs chosen) and w_ref the width the curve was measured
at (300 µs), so x = I at the reference width.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def effective_intensity_ma(
    current_ma: ArrayLike, pulse_width_us: ArrayLike, chronaxie_us: float, reference_width_us: float
) -> NDArray[np.float64]:
    w = np.asarray(pulse_width_us, dtype=float)
    scale = (w / (w + chronaxie_us)) / (reference_width_us / (reference_width_us + chronaxie_us))
    effective: NDArray[np.float64] = np.asarray(current_ma, dtype=np.float64) * scale
    return effective


def recruited_fraction(
    x_ma: ArrayLike, slope_per_ma: float, midpoint_ma: float, threshold_ma: float
) -> NDArray[np.float64]:
    x = np.asarray(x_ma, dtype=float)
    base = np.tanh(slope_per_ma * (threshold_ma - midpoint_ma))
    r = (np.tanh(slope_per_ma * (x - midpoint_ma)) - base) / (1.0 - base)
    return np.clip(np.where(x > threshold_ma, r, 0.0), 0.0, 1.0)


def eq21_coefficients(
    slope_per_ma: float, midpoint_ma: float, threshold_ma: float
) -> tuple[float, float, float, float]:
    """(a, b, c, d) of eq 2.1 in the seed's own form, for reports and fits."""
    base = np.tanh(slope_per_ma * (threshold_ma - midpoint_ma))
    a = 1.0 / (1.0 - base)
    return float(a), slope_per_ma, midpoint_ma, float(-a * base)
