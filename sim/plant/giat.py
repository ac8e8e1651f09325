"""The Giat/Mizrahi quadriceps plant (seed chapter 3) behind MusclePlant."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from sim.plant import giat_kernel as K
from sim.plant.base import PlantResult, PulseDrivenPlant, PulseTrain
from sim.plant.params import GiatMizrahiParams, load_giat
from sim.plant.recruitment import effective_intensity_ma, recruited_fraction

DESCRIPTORS = {
    "ph": K.DESCRIPTOR_PH,
    "pi": K.DESCRIPTOR_PI,
    "h2po4": K.DESCRIPTOR_H2PO4,
    "pi_ph": K.DESCRIPTOR_PI_PH,
}
H_ACTIVE_S = 0.005
H_IDLE_S = 0.005


def pack(
    params: GiatMizrahiParams, fatigue: bool = True, knee_angle_deg: float | None = None
) -> NDArray[np.float64]:
    p = np.zeros(K.N_PARAM)
    act, mt, met, rig = params.activation, params.musculotendon, params.metabolic, params.knee_rig
    p[K.P_R0], p[K.P_CAS], p[K.P_VM], p[K.P_KM] = act.r0_per_s, act.ca_sat, act.vm_per_s, act.km
    p[K.P_TATC], p[K.P_TDTC], p[K.P_AP] = act.t_atc_s, act.t_dtc_s, act.ap_duration_s
    p[K.P_MODEL_B] = 1.0 if act.model == "B" else 0.0
    p[K.P_FAC_GAIN], p[K.P_FAC_TAU] = params.facilitation.gain, params.facilitation.tau_s
    angle = mt.knee_angle_deg if knee_angle_deg is None else knee_angle_deg
    p[K.P_FZ], p[K.P_LZ] = mt.max_force_n, mt.optimal_fibre_length_m
    p[K.P_LM0], p[K.P_COSA] = mt.passive_slack_fibre_length_m, mt.cos_alpha
    p[K.P_LMT] = mt.musculotendon_length_m(angle)
    a_t, k_te, l_tc = mt.tendon_toe()
    p[K.P_LT0], p[K.P_AT], p[K.P_KTE], p[K.P_LTC] = mt.tendon_slack_length_m, a_t, k_te, l_tc
    p[K.P_FC], p[K.P_KT] = mt.tendon_toe_force_n, mt.tendon_stiffness_n_per_m
    p[K.P_AP_PASSIVE], p[K.P_KPE], p[K.P_KD] = (
        mt.passive_ap_n,
        mt.passive_kpe_per_m,
        mt.damping_n_s_per_m,
    )
    p[K.P_VMAX] = mt.vmax_m_per_s
    p[K.P_B1], p[K.P_B2], p[K.P_B3] = mt.fl_b
    p[K.P_C1], p[K.P_C2], p[K.P_C3] = mt.fv_c
    ph, pi = met.ph, met.pi
    p[K.P_PHF1], p[K.P_PHF2], p[K.P_PHF4] = ph.fatigue.k1, ph.fatigue.k2, ph.fatigue.k4
    p[K.P_PHR1], p[K.P_PHR2], p[K.P_PHR4] = ph.recovery.k1, ph.recovery.k2, ph.recovery.k4
    p[K.P_PH_D5], p[K.P_PH_D6], p[K.P_PH_D7], p[K.P_PH0] = (
        ph.force.d5,
        ph.force.d6,
        ph.force.d7,
        ph.rest,
    )
    p[K.P_PIF1], p[K.P_PIF2], p[K.P_PIF4] = pi.fatigue.k1, pi.fatigue.k2, pi.fatigue.k4
    p[K.P_PIR1], p[K.P_PIR2], p[K.P_PIR4] = pi.recovery.k1, pi.recovery.k2, pi.recovery.k4
    p[K.P_PI_D5], p[K.P_PI_D6], p[K.P_PI_D7], p[K.P_PI0] = (
        pi.force.d5,
        pi.force.d6,
        pi.force.d7,
        pi.rest,
    )
    h = met.h2po4_force
    p[K.P_H_D5], p[K.P_H_D6], p[K.P_H_D7] = h.d5, h.d6, h.d7
    p[K.P_DESCRIPTOR] = DESCRIPTORS[met.descriptor]
    p[K.P_FATIGUE_ON] = 1.0 if fatigue else 0.0
    p[K.P_R3], p[K.P_R4], p[K.P_R5] = rig.r3_m, rig.r4_m, rig.r5_m
    p[K.P_SHANK_KG], p[K.P_MEC] = rig.shank_mass_kg, rig.passive_torque_nm
    p[K.P_COSQ] = math.cos(math.radians(angle))
    p[K.P_PH_DEN] = K.force_relation(ph.rest, ph.force.d6, ph.force.d7)
    p[K.P_PI_DEN] = K.force_relation(pi.rest, pi.force.d6, pi.force.d7)
    p[K.P_H_DEN] = K.force_relation(K.h2po4(ph.rest, pi.rest), h.d6, h.d7)
    p[K.P_W_CA] = met.activation_cost_share
    p[K.P_KAPPA] = met.occlusion_force_fraction
    p[K.P_OXIDATIVE] = met.oxidative_capacity
    p[K.P_DT_MET] = met.update_s
    p[K.P_STORE_TAU] = met.slow.depletion_tau_s
    p[K.P_STORE_REC_TAU] = met.slow.recovery_tau_s
    p[K.P_STORE_FLOOR] = met.slow.floor
    p[K.P_LFF_MAX] = met.low_frequency.max_release_loss
    p[K.P_LFF_RATE] = met.low_frequency.rate_per_s
    p[K.P_LFF_REC_TAU] = met.low_frequency.recovery_tau_s
    p[K.P_E_REF] = 1.0
    p[K.P_E_REF] = reference_demand(p.copy(), met.reference_frequency_hz)
    p[K.P_FT_REST] = K.tendon_force(p[K.P_LMT] - rest_fibre_length(p) * p[K.P_COSA], p)
    return p


_DEMAND_CACHE: dict[tuple[float, ...], float] = {}


def reference_demand(p: NDArray[np.float64], frequency_hz: float) -> float:
    """Energy demand per second of a fully recruited fibre in a fused train
    at ``frequency_hz`` (the seed's 3-minute test): the dose that follows
    eq 3.7 exactly. Depends only on the activation constants."""
    key = (*p[K.P_R0 : K.P_MODEL_B + 1], p[K.P_W_CA], frequency_hz)
    if key not in _DEMAND_CACHE:
        q = p.copy()
        q[K.P_FATIGUE_ON] = 0.0
        q[K.P_E_REF] = 1.0
        s = np.zeros(K.N_STATE)
        s[K.LM] = rest_fibre_length(q)
        s[K.U_END] = -1.0
        s[K.PHI_EFF] = 1.0
        pulses = np.arange(0.0, 3.0, 1.0 / frequency_hz)
        out = np.zeros((1, K.N_OBS))
        marks = []
        for part, t_end in ((pulses[pulses <= 1.0], 1.0), (pulses[pulses > 1.0], 3.0)):
            rec = np.ones(part.size)
            K.integrate(s, q, part, rec, np.array([t_end]), out, H_ACTIVE_S, H_IDLE_S)
            marks.append(s[K.EINT])
        _DEMAND_CACHE[key] = float((marks[1] - marks[0]) / 2.0)
    return _DEMAND_CACHE[key]


def rest_fibre_length(p: NDArray[np.float64]) -> float:
    """Fibre length at passive equilibrium Ft(lmt − lm cos α) = Fp(lm)·cos α."""

    def balance(lm: float) -> float:
        ft = K.tendon_force(p[K.P_LMT] - lm * p[K.P_COSA], p)
        return float(K.passive_force(lm, p) * p[K.P_COSA] - ft)

    return bisect_root(balance, 1e-4, p[K.P_LMT] / p[K.P_COSA] - 1e-6)


def bisect_root(f: Callable[[float], float], lo: float, hi: float) -> float:
    """The root of ``f`` in [lo, hi] (a sign change there), halved down to
    adjacent floats. Not scipy's brentq: importing scipy.optimize cost every
    device process with muscles 0.2 s of CPU before it could answer, for 6
    calls of about 60 halvings each."""
    f_lo = f(lo)
    if f_lo == 0.0:
        return lo
    if (f_lo < 0.0) == (f(hi) < 0.0):
        raise ValueError(f"no sign change of the balance in [{lo}, {hi}]")
    while True:
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            return mid
        f_mid = f(mid)
        if f_mid == 0.0:
            return mid
        if (f_mid < 0.0) == (f_lo < 0.0):
            lo, f_lo = mid, f_mid
        else:
            hi = mid


class GiatMizrahiPlant(PulseDrivenPlant):
    observable_names = K.OBS_NAMES
    time_index = K.T

    def __init__(
        self,
        params: GiatMizrahiParams | None = None,
        fatigue: bool = True,
        knee_angle_deg: float | None = None,
    ) -> None:
        super().__init__()
        self.params = params or load_giat()
        self.p = pack(self.params, fatigue, knee_angle_deg)
        self.state = np.zeros(K.N_STATE)
        self.state[K.LM] = rest_fibre_length(self.p)
        self.state[K.PH0 : K.PH0 + K.N_POOL] = self.params.metabolic.ph.rest
        self.state[K.PI0 : K.PI0 + K.N_POOL] = self.params.metabolic.pi.rest
        self.state[K.STORE0 : K.STORE0 + K.N_POOL] = 1.0
        self.state[K.U_END] = -1.0
        self.state[K.PHI_EFF] = 1.0
        self.state[K.PERF] = 1.0
        self.state[K.K_MET] = 1.0
        K.summarise(self.state, self.p)

    def recruitment(
        self, current_ma: NDArray[np.float64], pulse_width_us: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Per pulse: NaN current means full activation (no intensity mapping)."""
        rc = self.params.recruitment
        x = effective_intensity_ma(
            np.nan_to_num(current_ma, nan=0.0),
            pulse_width_us,
            rc.chronaxie_us,
            rc.reference_width_us,
        )
        r = recruited_fraction(x, rc.slope_per_ma, rc.midpoint_ma, rc.threshold_ma)
        return np.where(np.isnan(current_ma), 1.0, r)

    def pulse_inputs(
        self, current_ma: NDArray[np.float64], pulse_width_us: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        return self.recruitment(current_ma, pulse_width_us)

    def _integrate(
        self,
        pulse_t: NDArray[np.float64],
        pulse_in: NDArray[np.float64],
        out_t: NDArray[np.float64],
        out: NDArray[np.float64],
    ) -> None:
        K.integrate(self.state, self.p, pulse_t, pulse_in, out_t, out, H_ACTIVE_S, H_IDLE_S)


def simulate_many(
    plants: list[GiatMizrahiPlant], trains: list[PulseTrain], t_out_s: NDArray[np.float64]
) -> list[PlantResult]:
    """Batch-run several plants on one output grid, in parallel; the same
    numbers as each plant's own ``simulate``."""
    t_out = np.asarray(t_out_s, dtype=float)
    states = np.stack([p.state for p in plants])
    params = np.stack([p.p for p in plants])
    recs = [
        p.recruitment(tr.current_ma, tr.pulse_width_us)
        for p, tr in zip(plants, trains, strict=True)
    ]
    offsets = np.zeros(len(plants) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([tr.t_s.size for tr in trains])
    out = np.zeros((len(plants), t_out.shape[0], K.N_OBS))
    K.integrate_many(
        states,
        params,
        np.concatenate([tr.t_s for tr in trains]).astype(float),
        np.concatenate(recs).astype(float) if recs else np.zeros(0),
        offsets,
        t_out,
        out,
        H_ACTIVE_S,
        H_IDLE_S,
    )
    results = []
    for i, plant in enumerate(plants):
        plant.state[:] = states[i]
        results.append(
            PlantResult(t_out, {n: out[i, :, j] for j, n in enumerate(plant.observable_names)})
        )
    return results
