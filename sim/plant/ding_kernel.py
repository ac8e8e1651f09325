"""Ding et al. 2003 force-fatigue model, integrated piecewise between pulses.

    dCN/dt = (1/τc) Σ Ri exp(−(t − ti)/τc) − CN/τc
    Ri     = 1 + (R0 − 1) exp(−(ti − ti−1)/τc),  R1 = 1,  R0 = Km + 1.04
    dF/dt  = λ A · CN/(Km + CN) − F / (τ1 + τ2 · CN/(Km + CN))
    dA/dt  = −(A − A_rest)/τfat + αA F
    dKm/dt = −(Km − Km_rest)/τfat + αKm F
    dτ1/dt = −(τ1 − τ1_rest)/τfat + ατ1 F

The pulse sum E(t) = Σ Ri exp(−(t − ti)/τc) decays as one exponential between
pulses and jumps by Ri at each, so E and CN have a closed form on every
inter-pulse interval: CN(tk + Δ) = (CNk + Ek·Δ/τc)·exp(−Δ/τc). F and the
fatigue states are integrated with RK4 on sub-steps of that interval, never
across a pulse. λ is 1 without intensity mapping, else Hmed 2018's
λ = ar(tanh(bs(I − Is)) + cr) of the latest pulse (clipped at 0).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

E, CN, F, A, KM, TAU1, LAM, T_LAST, T = range(9)
N_STATE = 9
(
    P_TAUC,
    P_AREST,
    P_TAU1REST,
    P_TAU2,
    P_KMREST,
    P_R0OFF,
    P_TAUFAT,
    P_ALPHA_A,
    P_ALPHA_TAU1,
    P_ALPHA_KM,
    P_FATIGUE_ON,
) = range(11)
N_PARAM = 11
OBS_NAMES = ("force_n", "cn", "a_n_per_s", "km", "tau1_s", "lambda")
N_OBS = 6


@njit(cache=True)
def _rhs(
    cn: float, f: float, a: float, km: float, tau1: float, lam: float, p: NDArray[np.float64]
) -> tuple[float, float, float, float]:
    x = cn / (km + cn)
    df = lam * a * x - f / (tau1 + p[P_TAU2] * x)
    if p[P_FATIGUE_ON] == 1.0:
        da = -(a - p[P_AREST]) / p[P_TAUFAT] + p[P_ALPHA_A] * f
        dkm = -(km - p[P_KMREST]) / p[P_TAUFAT] + p[P_ALPHA_KM] * f
        dtau1 = -(tau1 - p[P_TAU1REST]) / p[P_TAUFAT] + p[P_ALPHA_TAU1] * f
    else:
        da = dkm = dtau1 = 0.0
    return df, da, dkm, dtau1


@njit(cache=True)
def _cn_at(e0: float, cn0: float, dt: float, tauc: float) -> float:
    return (cn0 + e0 * dt / tauc) * math.exp(-dt / tauc)


@njit(cache=True)
def _advance(s: NDArray[np.float64], t_next: float, h_max: float, p: NDArray[np.float64]) -> None:
    """From s[T] to t_next with no pulse in between."""
    span = t_next - s[T]
    if span <= 0.0:
        return
    tauc = p[P_TAUC]
    n = math.ceil(span / h_max - 1e-9)
    if n < 1:
        n = 1
    h = span / n
    e0, cn0 = s[E], s[CN]
    f, a, km, tau1, lam = s[F], s[A], s[KM], s[TAU1], s[LAM]
    for i in range(n):
        d0 = i * h
        c1 = _cn_at(e0, cn0, d0, tauc)
        c2 = _cn_at(e0, cn0, d0 + 0.5 * h, tauc)
        c4 = _cn_at(e0, cn0, d0 + h, tauc)
        k1 = _rhs(c1, f, a, km, tau1, lam, p)
        k2 = _rhs(
            c2,
            f + 0.5 * h * k1[0],
            a + 0.5 * h * k1[1],
            km + 0.5 * h * k1[2],
            tau1 + 0.5 * h * k1[3],
            lam,
            p,
        )
        k3 = _rhs(
            c2,
            f + 0.5 * h * k2[0],
            a + 0.5 * h * k2[1],
            km + 0.5 * h * k2[2],
            tau1 + 0.5 * h * k2[3],
            lam,
            p,
        )
        k4 = _rhs(c4, f + h * k3[0], a + h * k3[1], km + h * k3[2], tau1 + h * k3[3], lam, p)
        f += h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        a += h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        km += h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        tau1 += h / 6.0 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
    s[CN] = _cn_at(e0, cn0, span, tauc)
    s[E] = e0 * math.exp(-span / tauc)
    s[F], s[A], s[KM], s[TAU1] = f, a, km, tau1
    s[T] = t_next


@njit(cache=True)
def integrate(
    s: NDArray[np.float64],
    p: NDArray[np.float64],
    pulse_t: NDArray[np.float64],
    pulse_lam: NDArray[np.float64],
    out_t: NDArray[np.float64],
    out: NDArray[np.float64],
    h_max: float,
) -> None:
    i = 0
    n_pulses = pulse_t.shape[0]
    for j in range(out_t.shape[0]):
        t_target = out_t[j]
        while True:
            while i < n_pulses and pulse_t[i] <= s[T]:
                if s[T_LAST] < -1e8:
                    r = 1.0
                else:
                    r = 1.0 + (s[KM] + p[P_R0OFF] - 1.0) * math.exp(
                        -(pulse_t[i] - s[T_LAST]) / p[P_TAUC]
                    )
                s[E] += r
                s[LAM] = pulse_lam[i]
                s[T_LAST] = pulse_t[i]
                i += 1
            if s[T] >= t_target:
                break
            t_next = t_target
            if i < n_pulses and pulse_t[i] < t_next:
                t_next = pulse_t[i]
            _advance(s, t_next, h_max, p)
        out[j, 0] = s[F]
        out[j, 1] = s[CN]
        out[j, 2] = s[A]
        out[j, 3] = s[KM]
        out[j, 4] = s[TAU1]
        out[j, 5] = s[LAM]
