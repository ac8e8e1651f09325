"""The Giat/Mizrahi plant's right-hand side and integrator, compiled with
numba (the speed target is >= 1000x real time for six muscles).

Mechanics: the 5-element model of eqs 3.2-3.6 with the muscle-mass term of
eq 3.10 dropped (M·l̈ ≈ 0). With M ≈ 0.3 kg against the tendon stiffness the
mass-spring mode sits above 90 Hz, outside anything a 10-50 Hz train excites,
and keeping it makes the system stiff (sub-0.2 ms steps). Without it, the
force balance Ft(lt)/cos α = Fp(lm) + kd·l̇m + Fa(lm, l̇m) fixes l̇m, solved by
Newton on the monotonic force-velocity curve: the classic massless Hill
musculotendon ODE. tests/test_plant_giat.py checks the mass-spring version
(solve_ivp, Radau) stays within 1 % of this one in isometric contraction.

Integration: RK4 with breakpoints at every pulse onset, the end of every
action-potential window (u is a 5 ms rectangle per pulse, eq 3.18) and every
output time, so no step straddles a discontinuity of the input.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

# ---- state vector
CA, Y1, LM, FAC, PH, PI, REC, U_END, T = range(9)
N_STATE = 9
N_ODE = 6
# ---- parameter vector
(
    P_R0,
    P_CAS,
    P_VM,
    P_KM,
    P_TATC,
    P_TDTC,
    P_AP,
    P_MODEL_B,
    P_FAC_GAIN,
    P_FAC_TAU,
    P_FZ,
    P_LZ,
    P_LM0,
    P_COSA,
    P_LMT,
    P_LT0,
    P_AT,
    P_KTE,
    P_LTC,
    P_FC,
    P_KT,
    P_AP_PASSIVE,
    P_KPE,
    P_KD,
    P_VMAX,
    P_B1,
    P_B2,
    P_B3,
    P_C1,
    P_C2,
    P_C3,
    P_PHF1,
    P_PHF2,
    P_PHF4,
    P_PHR1,
    P_PHR2,
    P_PHR4,
    P_PH_D5,
    P_PH_D6,
    P_PH_D7,
    P_PH0,
    P_PIF1,
    P_PIF2,
    P_PIF4,
    P_PIR1,
    P_PIR2,
    P_PIR4,
    P_PI_D5,
    P_PI_D6,
    P_PI_D7,
    P_PI0,
    P_H_D5,
    P_H_D6,
    P_H_D7,
    P_DESCRIPTOR,
    P_FATIGUE_ON,
    P_R3,
    P_R4,
    P_R5,
    P_SHANK_KG,
    P_MEC,
    P_COSQ,
    P_FT_REST,
    P_FAT_DEN,
) = range(64)
N_PARAM = 64
# ---- observables
(
    O_FORCE,
    O_TENDON,
    O_ANKLE,
    O_ACT,
    O_CA,
    O_Y1,
    O_LM,
    O_VM,
    O_FAT,
    O_PH,
    O_PI,
    O_H2PO4,
    O_FAC,
    O_REC,
) = range(14)
N_OBS = 14
OBS_NAMES = (
    "force_n",
    "tendon_force_n",
    "ankle_force_n",
    "activation",
    "ca",
    "y1",
    "fibre_length_m",
    "fibre_velocity_m_per_s",
    "fatigue_factor",
    "ph",
    "pi_mm",
    "h2po4_mm",
    "facilitation",
    "recruited_fraction",
)
PK_PI = 6.75
GRAVITY = 9.81
# One Newton step from the linearised solution: isometric velocities are
# small, and tests/test_plant_giat.py bounds the error against solve_ivp.
NEWTON_ITERATIONS = 1


@njit(cache=True)
def tendon_force(lt: float, p: NDArray[np.float64]) -> float:
    if lt <= p[P_LT0]:
        return 0.0
    if lt <= p[P_LTC]:
        return float(p[P_AT] * (math.exp(p[P_KTE] * (lt - p[P_LT0])) - 1.0))
    return float(p[P_KT] * (lt - p[P_LTC]) + p[P_FC])


@njit(cache=True)
def passive_force(lm: float, p: NDArray[np.float64]) -> float:
    if lm <= p[P_LM0]:
        return 0.0
    return float(p[P_AP_PASSIVE] * (math.exp(p[P_KPE] * (lm - p[P_LM0])) - 1.0))


@njit(cache=True)
def force_length(lm: float, p: NDArray[np.float64]) -> float:
    x = lm / p[P_LZ]
    arg = p[P_B1] * x * x + p[P_B2] * x + p[P_B3]
    if arg <= 0.0 or arg >= math.pi:
        return 0.0
    return math.sin(arg)


@njit(cache=True)
def force_velocity(x: float, p: NDArray[np.float64]) -> tuple[float, float]:
    """fv and its derivative in x = v/Vmax, clipped to [-1, 2]."""
    if x < -1.0:
        x = -1.0
    elif x > 2.0:
        x = 2.0
    arg = p[P_C1] * x * x * x + p[P_C2] * x * x + p[P_C3] * x
    darg = 3.0 * p[P_C1] * x * x + 2.0 * p[P_C2] * x + p[P_C3]
    fv = 1.0 + math.atan(arg)
    if fv < 0.0:
        fv = 0.0
    return fv, darg / (1.0 + arg * arg)


@njit(cache=True)
def tanh_slope(x: float, k1: float, k2: float, k4: float) -> float:
    z = (x - k4) / k1
    s = 1.0 - z * z
    return k1 * k2 * s if s > 0.0 else 0.0


@njit(cache=True)
def fatigue_numerator(ph: float, pi: float, p: NDArray[np.float64]) -> float:
    """f_X(X) / d5 for the selected descriptor (eq 3.8 and its Pi, H2PO4 forms)."""
    d = p[P_DESCRIPTOR]
    if d == 0.0:
        return 1.0 - math.exp(p[P_PH_D6] * (ph - p[P_PH_D7]))
    if d == 1.0:
        return 1.0 - math.exp(p[P_PI_D6] * (pi - p[P_PI_D7]))
    h = pi / (1.0 + 10.0 ** (ph - PK_PI))
    return 1.0 - math.exp(p[P_H_D6] * (h - p[P_H_D7]))


@njit(cache=True)
def fatigue_factor(ph: float, pi: float, p: NDArray[np.float64]) -> float:
    """Eq 3.9: normalised to the rest value (P_FAT_DEN, computed once)."""
    f = fatigue_numerator(ph, pi, p) / p[P_FAT_DEN]
    return f if f > 0.0 else 0.0


@njit(cache=True)
def fibre_velocity(lm: float, fiso: float, p: NDArray[np.float64]) -> float:
    """Solve Ft/cos α = Fp + kd·v + fiso·fv(v/Vmax) for v (Newton; G' > 0)."""
    ft = tendon_force(p[P_LMT] - lm * p[P_COSA], p)
    target = ft / p[P_COSA] - passive_force(lm, p)
    v = (target - fiso) / (p[P_KD] + fiso * p[P_C3] / p[P_VMAX])
    for _ in range(NEWTON_ITERATIONS):
        fv, dfv = force_velocity(v / p[P_VMAX], p)
        g = p[P_KD] * v + fiso * fv - target
        v -= g / (p[P_KD] + fiso * dfv / p[P_VMAX])
    return float(v)


@njit(cache=True)
def derivatives(
    s: NDArray[np.float64], u: float, p: NDArray[np.float64], out: NDArray[np.float64]
) -> None:
    ca, y1, lm, fac, ph, pi = s[CA], s[Y1], s[LM], s[FAC], s[PH], s[PI]
    rec = s[REC]
    out[CA] = p[P_R0] * (1.0 - ca / p[P_CAS]) * u - p[P_VM] * ca / (ca + p[P_KM])
    out[Y1] = (1.0 - y1) * ca / p[P_TATC] - y1 / p[P_TDTC]
    a = y1 * y1
    drive = a * rec if p[P_MODEL_B] == 1.0 else a
    out[FAC] = (p[P_FAC_GAIN] * drive - fac) / p[P_FAC_TAU]
    if p[P_FATIGUE_ON] == 1.0:
        rho = drive
        out[PH] = rho * tanh_slope(ph, p[P_PHF1], p[P_PHF2], p[P_PHF4]) + (1.0 - rho) * tanh_slope(
            ph, p[P_PHR1], p[P_PHR2], p[P_PHR4]
        )
        out[PI] = rho * tanh_slope(pi, p[P_PIF1], p[P_PIF2], p[P_PIF4]) + (1.0 - rho) * tanh_slope(
            pi, p[P_PIR1], p[P_PIR2], p[P_PIR4]
        )
        fat = fatigue_factor(ph, pi, p)
    else:
        out[PH] = 0.0
        out[PI] = 0.0
        fat = 1.0
    fiso = p[P_FZ] * force_length(lm, p) * fat * drive * (1.0 + fac)
    out[LM] = fibre_velocity(lm, fiso, p)


@njit(cache=True)
def rk4_step(
    s: NDArray[np.float64],
    h: float,
    u: float,
    p: NDArray[np.float64],
    k: NDArray[np.float64],
    tmp: NDArray[np.float64],
) -> None:
    k1, k2, k3, k4 = k[0], k[1], k[2], k[3]
    derivatives(s, u, p, k1)
    tmp[:] = s
    for i in range(N_ODE):
        tmp[i] = s[i] + 0.5 * h * k1[i]
    derivatives(tmp, u, p, k2)
    for i in range(N_ODE):
        tmp[i] = s[i] + 0.5 * h * k2[i]
    derivatives(tmp, u, p, k3)
    for i in range(N_ODE):
        tmp[i] = s[i] + h * k3[i]
    derivatives(tmp, u, p, k4)
    for i in range(N_ODE):
        s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def observe(s: NDArray[np.float64], p: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    lm = s[LM]
    a = s[Y1] * s[Y1]
    drive = a * s[REC] if p[P_MODEL_B] == 1.0 else a
    fat = fatigue_factor(s[PH], s[PI], p) if p[P_FATIGUE_ON] == 1.0 else 1.0
    fiso = p[P_FZ] * force_length(lm, p) * fat * drive * (1.0 + s[FAC])
    ft = tendon_force(p[P_LMT] - lm * p[P_COSA], p)
    out[O_FORCE] = ft - p[P_FT_REST]
    out[O_TENDON] = ft
    # Eq 3.1: the force at the ankle transducer from the patellar tendon force.
    out[O_ANKLE] = (p[P_R3] * ft - p[P_MEC] - p[P_R4] * GRAVITY * p[P_SHANK_KG] * p[P_COSQ]) / p[
        P_R5
    ]
    out[O_ACT] = drive
    out[O_CA] = s[CA]
    out[O_Y1] = s[Y1]
    out[O_LM] = lm
    out[O_VM] = fibre_velocity(lm, fiso, p)
    out[O_FAT] = fat
    out[O_PH] = s[PH]
    out[O_PI] = s[PI]
    out[O_H2PO4] = s[PI] / (1.0 + 10.0 ** (s[PH] - PK_PI))
    out[O_FAC] = s[FAC]
    out[O_REC] = s[REC]


@njit(cache=True)
def integrate(
    s: NDArray[np.float64],
    p: NDArray[np.float64],
    pulse_t: NDArray[np.float64],
    pulse_rec: NDArray[np.float64],
    out_t: NDArray[np.float64],
    out: NDArray[np.float64],
    h_active: float,
    h_idle: float,
) -> None:
    """Advance ``s`` through every pulse and output time (both sorted, none
    before s[T]); out[j] gets the observables at out_t[j]."""
    k = np.empty((4, N_STATE))
    tmp = np.empty(N_STATE)
    i = 0
    n_pulses = pulse_t.shape[0]
    for j in range(out_t.shape[0]):
        t_target = out_t[j]
        while True:
            # Deliver every pulse due now.
            while i < n_pulses and pulse_t[i] <= s[T]:
                s[REC] = pulse_rec[i]
                s[U_END] = pulse_t[i] + p[P_AP]
                i += 1
            if s[T] >= t_target:
                break
            active = s[T] < s[U_END]
            t_next = t_target
            if i < n_pulses and pulse_t[i] < t_next:
                t_next = pulse_t[i]
            if active and s[U_END] < t_next:
                t_next = s[U_END]
            h = t_next - s[T]
            h_max = h_active if active else h_idle
            # RK4 is stable for |h·λ| < 2.78; troponin binding has λ ≈ −(Ca/T_atc
            # + 1/T_dtc), largest at the start of an idle piece (Ca only falls),
            # and during an AP window at most R0·(time left) above its start.
            ca_bound = s[CA] + (p[P_R0] * (s[U_END] - s[T]) if active else 0.0)
            h_stable = 2.0 / (ca_bound / p[P_TATC] + 1.0 / p[P_TDTC])
            if h_max > h_stable:
                h_max = h_stable
            n_sub = math.ceil(h / h_max - 1e-9)
            if n_sub < 1:
                n_sub = 1
            hs = h / n_sub
            u = 0.0
            if active:
                u = s[REC] if p[P_MODEL_B] == 0.0 else 1.0
            for _ in range(n_sub):
                rk4_step(s, hs, u, p, k, tmp)
            s[T] = t_next
        observe(s, p, out[j])


@njit(cache=True, parallel=True)
def integrate_many(
    states: NDArray[np.float64],
    params: NDArray[np.float64],
    pulse_t: NDArray[np.float64],
    pulse_rec: NDArray[np.float64],
    offsets: NDArray[np.int64],
    out_t: NDArray[np.float64],
    out: NDArray[np.float64],
    h_active: float,
    h_idle: float,
) -> None:
    """``integrate`` for several muscles at once, one per core: muscle m's
    pulses are pulse_t[offsets[m]:offsets[m + 1]]."""
    for m in prange(states.shape[0]):
        integrate(
            states[m],
            params[m],
            pulse_t[offsets[m] : offsets[m + 1]],
            pulse_rec[offsets[m] : offsets[m + 1]],
            out_t,
            out[m],
            h_active,
            h_idle,
        )
