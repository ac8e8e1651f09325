"""The Giat/Mizrahi plant's right-hand side and integrator, compiled with
numba (the speed target is >= 1000x real time for six muscles).

Mechanics: the 5-element model of eqs 3.2-3.6 with the muscle-mass term of
eq 3.10 dropped (M·l̈ ≈ 0). With M ≈ 0.3 kg against the tendon stiffness the
mass-spring mode sits above 90 Hz, outside anything a 10-50 Hz train excites,
and keeping it makes the system stiff (sub-0.2 ms steps). Without it, the
force balance Ft(lt)/cos α = Fp(lm) + kd·l̇m + Fa(lm, l̇m) fixes l̇m, solved by
Newton on the monotonic force-velocity curve: the classic massless Hill
musculotendon ODE. tests/test_plant_giat.py checks the mass-spring version
(solve_ivp, Radau) stays within 3 % of this one in isometric contraction.

Metabolism (docs/plant.md, "Metabolic fatigue and recovery"): the muscle is
N_POOL motor-unit pools in recruitment order, each with its own Pi (fast
descriptor) and pH (slow descriptor). Their time scales are seconds to tens of
minutes, so they are advanced on a fixed grid of ``P_DT_MET`` (0.1 s, from
t = 0, whatever the output times) from the dose each pool received over the
step: the integral of the per-fibre energy demand (cross-bridges + SR calcium
pump) and of the muscle's force (intramuscular pressure against perfusion),
both accumulated as ODE states by the fast integrator.

Integration: RK4 with breakpoints at every pulse onset, the end of every
action-potential window (u is a 5 ms rectangle per pulse, eq 3.18), every
metabolic grid time and every output time, so no step straddles a
discontinuity of the input.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

N_POOL = 8
# ---- state vector: the RK4 part first
CA, Y1, LM, FAC, EINT, UINT = range(6)
N_ODE = 6
REC, U_END, T, PHI_EFF, K_MET, E_MARK, U_MARK, PERF = range(6, 14)
MEAN_PH, MEAN_PI, MEAN_H2PO4, MEAN_CAP = range(14, 18)  # pool means, kept by summarise()
PH0 = 18
PI0 = PH0 + N_POOL
DOSE0 = PI0 + N_POOL
STORE0 = DOSE0 + N_POOL  # per pool: the slow energy store (1 fresh), issue 26
ECC0 = STORE0 + N_POOL  # per pool: lost share of SR Ca release (0 fresh), issue 26
ECC_EFF = ECC0 + N_POOL  # that of the fibres the latest pulse recruits
N_STATE = ECC_EFF + 1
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
    P_PH_DEN,
    P_PI_DEN,
    P_H_DEN,
    P_W_CA,
    P_KAPPA,
    P_OXIDATIVE,
    P_DT_MET,
    P_E_REF,
    P_STORE_TAU,
    P_STORE_REC_TAU,
    P_STORE_FLOOR,
    P_LFF_MAX,
    P_LFF_RATE,
    P_LFF_REC_TAU,
) = range(77)
N_PARAM = 77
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
    O_CAPACITY,
    O_PERF,
) = range(16)
N_OBS = 16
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
    "capacity",
    "perfusion",
)
PK_PI = 6.75
GRAVITY = 9.81
# One Newton step from the linearised solution: isometric velocities are
# small, and tests/test_plant_giat.py bounds the error against solve_ivp.
NEWTON_ITERATIONS = 1
DESCRIPTOR_PH, DESCRIPTOR_PI, DESCRIPTOR_H2PO4, DESCRIPTOR_PI_PH = 0.0, 1.0, 2.0, 3.0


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
def force_relation(x: float, d6: float, d7: float) -> float:
    """f_X(X) / d5 (eq 3.8)."""
    return 1.0 - math.exp(d6 * (x - d7))


@njit(cache=True)
def h2po4(ph: float, pi: float) -> float:
    return float(pi / (1.0 + 10.0 ** (ph - PK_PI)))


@njit(cache=True)
def fatigue_factor(ph: float, pi: float, p: NDArray[np.float64]) -> float:
    """Eq 3.9 for the selected descriptor, normalised to its rest value; the
    default ``pi_ph`` is the product of the Pi and the pH factors."""
    d = p[P_DESCRIPTOR]
    if d == DESCRIPTOR_PH:
        f = force_relation(ph, p[P_PH_D6], p[P_PH_D7]) / p[P_PH_DEN]
    elif d == DESCRIPTOR_PI:
        f = force_relation(pi, p[P_PI_D6], p[P_PI_D7]) / p[P_PI_DEN]
    elif d == DESCRIPTOR_H2PO4:
        f = force_relation(h2po4(ph, pi), p[P_H_D6], p[P_H_D7]) / p[P_H_DEN]
    else:
        fph = force_relation(ph, p[P_PH_D6], p[P_PH_D7]) / p[P_PH_DEN]
        fpi = force_relation(pi, p[P_PI_D6], p[P_PI_D7]) / p[P_PI_DEN]
        f = (fph if fph > 0.0 else 0.0) * (fpi if fpi > 0.0 else 0.0)
    return f if f > 0.0 else 0.0


@njit(cache=True)
def pool_factor(s: NDArray[np.float64], j: int, p: NDArray[np.float64]) -> float:
    """Force capacity of pool j: the metabolic factor (eq 3.9) times what
    the slow store leaves, floor + (1 - floor)·store."""
    store = p[P_STORE_FLOOR] + (1.0 - p[P_STORE_FLOOR]) * s[STORE0 + j]
    return float(fatigue_factor(s[PH0 + j], s[PI0 + j], p) * store)


@njit(cache=True)
def pool_share(r: float, j: int) -> float:
    """How much of pool j a recruited fraction r recruits: pools are equal
    slices of eq 2.1's recruited fraction, lowest threshold first, so the
    shares sum to N_POOL·r and fresh force is eq 2.1 exactly."""
    q = N_POOL * r - j
    if q <= 0.0:
        return 0.0
    return q if q < 1.0 else 1.0


@njit(cache=True)
def update_phi_eff(s: NDArray[np.float64], p: NDArray[np.float64]) -> None:
    """Force capacity of the fibres the latest pulse recruits (their mean
    fatigue factor); with nothing recruited, that of the next pool to come."""
    if p[P_FATIGUE_ON] != 1.0:
        s[PHI_EFF] = 1.0
        s[ECC_EFF] = 0.0
        return
    r = s[REC]
    total = 0.0
    ecc = 0.0
    weight = 0.0
    for j in range(N_POOL):
        q = pool_share(r, j)
        if q > 0.0:
            total += q * pool_factor(s, j, p)
            ecc += q * s[ECC0 + j]
            weight += q
    if weight > 0.0:
        s[PHI_EFF] = total / weight
        s[ECC_EFF] = ecc / weight
    else:
        s[PHI_EFF] = pool_factor(s, 0, p)
        s[ECC_EFF] = s[ECC0]


@njit(cache=True)
def flush_dose(s: NDArray[np.float64]) -> None:
    """Hand the energy demand accumulated since the last flush to the pools
    recruited during that time (recruitment changes only at pulses)."""
    de = s[EINT] - s[E_MARK]
    if de != 0.0:
        r = s[REC]
        for j in range(N_POOL):
            s[DOSE0 + j] += pool_share(r, j) * de
    s[E_MARK] = s[EINT]


@njit(cache=True)
def metabolic_rates(
    ph: float, pi: float, rho: float, perf: float, p: NDArray[np.float64]
) -> tuple[float, float]:
    """dpH/dt, dPi/dt of one pool. Production follows the pool's dose ρ (1: a
    fully activated fibre), on the stimulation curves of eq 3.7; clearance
    follows perfusion on the recovery curves. Pi (PCr breakdown) follows the
    whole dose; H+ only the part the oxidative supply cannot meet, which needs
    perfusion (glycolysis above the critical power)."""
    glyco = rho - p[P_OXIDATIVE] * perf
    if glyco < 0.0:
        glyco = 0.0
    dph = glyco * tanh_slope(ph, p[P_PHF1], p[P_PHF2], p[P_PHF4]) + perf * tanh_slope(
        ph, p[P_PHR1], p[P_PHR2], p[P_PHR4]
    )
    dpi = rho * tanh_slope(pi, p[P_PIF1], p[P_PIF2], p[P_PIF4]) + perf * tanh_slope(
        pi, p[P_PIR1], p[P_PIR2], p[P_PIR4]
    )
    return dph, dpi


@njit(cache=True)
def metabolic_step(s: NDArray[np.float64], p: NDArray[np.float64]) -> None:
    """Advance every pool over one grid step of P_DT_MET (midpoint rule, dose
    and perfusion held at their means over the step)."""
    dt = p[P_DT_MET]
    flush_dose(s)
    u_mean = (s[UINT] - s[U_MARK]) / dt
    s[U_MARK] = s[UINT]
    perf = 1.0 - u_mean / p[P_KAPPA]
    perf = 0.0 if perf < 0.0 else (1.0 if perf > 1.0 else perf)
    s[PERF] = perf
    for j in range(N_POOL):
        rho = s[DOSE0 + j] / dt
        s[DOSE0 + j] = 0.0
        ph, pi = s[PH0 + j], s[PI0 + j]
        k_ph, k_pi = metabolic_rates(ph, pi, rho, perf, p)
        k_ph, k_pi = metabolic_rates(ph + 0.5 * dt * k_ph, pi + 0.5 * dt * k_pi, rho, perf, p)
        s[PH0 + j] = ph + dt * k_ph
        s[PI0 + j] = pi + dt * k_pi
        # The slow store: used with the dose over P_STORE_TAU (at dose 1),
        # refilled over P_STORE_REC_TAU; linear, so stepped exactly.
        k_use = rho / p[P_STORE_TAU]
        k_back = 1.0 / p[P_STORE_REC_TAU]
        g_inf = k_back / (k_use + k_back)
        s[STORE0 + j] = g_inf + (s[STORE0 + j] - g_inf) * math.exp(-dt * (k_use + k_back))
        # Low-frequency fatigue: the share of SR Ca release lost grows with
        # the dose towards P_LFF_MAX and heals over hours (linear, exact).
        k_hit = p[P_LFF_RATE] * rho
        k_heal = 1.0 / p[P_LFF_REC_TAU]
        e_inf = k_hit * p[P_LFF_MAX] / (k_hit + k_heal)
        s[ECC0 + j] = e_inf + (s[ECC0 + j] - e_inf) * math.exp(-dt * (k_hit + k_heal))
    update_phi_eff(s, p)
    summarise(s, p)


@njit(cache=True)
def summarise(s: NDArray[np.float64], p: NDArray[np.float64]) -> None:
    """What 31P MRS under a surface coil sees: means over the whole muscle
    (they change only at metabolic steps, so observe() reads them here)."""
    ph = 0.0
    pi = 0.0
    hp = 0.0
    cap = 0.0
    for j in range(N_POOL):
        ph += s[PH0 + j]
        pi += s[PI0 + j]
        hp += h2po4(s[PH0 + j], s[PI0 + j])
        cap += pool_factor(s, j, p) if p[P_FATIGUE_ON] == 1.0 else 1.0
    s[MEAN_PH] = ph / N_POOL
    s[MEAN_PI] = pi / N_POOL
    s[MEAN_H2PO4] = hp / N_POOL
    s[MEAN_CAP] = cap / N_POOL


@njit(cache=True)
def deliver_pulse(s: NDArray[np.float64], p: NDArray[np.float64], rec: float, t: float) -> None:
    flush_dose(s)
    s[REC] = rec
    s[U_END] = t + p[P_AP]
    update_phi_eff(s, p)


@njit(cache=True)
def facilitation(memory: float, rec: float, p: NDArray[np.float64]) -> float:
    """Seed Fig 2.10: units still active while others are derecruited give
    more force (stretched by the unloaded passive elements of the silenced
    units): a gain on the active force growing with how far the recruited
    fraction has fallen below its recent level. Zero under steady
    stimulation and on the way up."""
    drop = memory - rec
    if drop <= 0.0:
        return 1.0
    # Per active unit: the derecruited fraction relative to what is still on
    # (+0.2 keeps it finite, and smooth, as recruitment runs out).
    return float(1.0 + p[P_FAC_GAIN] * drop / (rec + 0.2))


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
    ca, y1, lm, fac = s[CA], s[Y1], s[LM], s[FAC]
    rec = s[REC]
    pump = p[P_VM] * ca / (ca + p[P_KM])
    # Eq 3.19's release, less what low-frequency fatigue has taken from the
    # recruited fibres: a smaller Ca transient costs a 20 Hz tetanus more
    # force than a 50 Hz one, whose troponin stays nearer saturation.
    out[CA] = p[P_R0] * (1.0 - s[ECC_EFF]) * (1.0 - ca / p[P_CAS]) * u - pump
    out[Y1] = (1.0 - y1) * ca / p[P_TATC] - y1 / p[P_TDTC]
    a = y1 * y1
    drive = a * rec if p[P_MODEL_B] == 1.0 else a
    # Recruitment memory for derecruitment facilitation: follows a rise of
    # the recruited fraction at once (0.1 s), forgets over P_FAC_TAU.
    out[FAC] = (rec - fac) / (0.1 if rec > fac else p[P_FAC_TAU])
    # Energy demand of a recruited fibre: cross-bridges (∝ a) and the SR
    # pump (∝ its rate), relative to the seed's 3-minute test (P_E_REF).
    out[EINT] = ((1.0 - p[P_W_CA]) * a + p[P_W_CA] * pump / p[P_VM]) / p[P_E_REF]
    phi = s[PHI_EFF]
    out[UINT] = drive * phi
    fiso = p[P_FZ] * force_length(lm, p) * phi * drive * facilitation(fac, rec, p)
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
    fat = s[PHI_EFF]
    fiso = p[P_FZ] * force_length(lm, p) * fat * drive * facilitation(s[FAC], s[REC], p)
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
    out[O_PH] = s[MEAN_PH]
    out[O_PI] = s[MEAN_PI]
    out[O_H2PO4] = s[MEAN_H2PO4]
    out[O_FAC] = facilitation(s[FAC], s[REC], p) - 1.0
    out[O_REC] = s[REC]
    out[O_CAPACITY] = s[MEAN_CAP]
    out[O_PERF] = s[PERF]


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
    metabolism = p[P_FATIGUE_ON] == 1.0
    dt_met = p[P_DT_MET]
    for j in range(out_t.shape[0]):
        t_target = out_t[j]
        while True:
            t_met = s[K_MET] * dt_met
            if metabolism and s[T] >= t_met:
                metabolic_step(s, p)
                s[K_MET] += 1.0
                t_met = s[K_MET] * dt_met
            # Deliver every pulse due now.
            while i < n_pulses and pulse_t[i] <= s[T]:
                deliver_pulse(s, p, pulse_rec[i], pulse_t[i])
                i += 1
            if s[T] >= t_target:
                break
            active = s[T] < s[U_END]
            t_next = t_target
            if i < n_pulses and pulse_t[i] < t_next:
                t_next = pulse_t[i]
            if active and s[U_END] < t_next:
                t_next = s[U_END]
            if metabolism and t_met < t_next:
                t_next = t_met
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
