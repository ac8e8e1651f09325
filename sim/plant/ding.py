"""The Ding et al. 2003 plant behind MusclePlant."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sim.plant import ding_kernel as K
from sim.plant.base import PulseDrivenPlant
from sim.plant.params import DingParams, load_ding

H_MAX_S = 0.001


def pack(params: DingParams, fatigue: bool) -> NDArray[np.float64]:
    p = np.zeros(K.N_PARAM)
    p[K.P_TAUC], p[K.P_AREST], p[K.P_TAU1REST] = (
        params.tau_c_s,
        params.a_rest_n_per_s,
        params.tau1_rest_s,
    )
    p[K.P_TAU2], p[K.P_KMREST], p[K.P_R0OFF] = params.tau2_s, params.km_rest, params.r0_offset
    p[K.P_TAUFAT], p[K.P_ALPHA_A] = params.tau_fat_s, params.alpha_a_per_s2
    p[K.P_ALPHA_TAU1], p[K.P_ALPHA_KM] = params.alpha_tau1_per_n, params.alpha_km_per_s_n
    p[K.P_FATIGUE_ON] = 1.0 if fatigue else 0.0
    return p


class DingPlant(PulseDrivenPlant):
    observable_names = K.OBS_NAMES
    time_index = K.T

    def __init__(
        self, params: DingParams | None = None, fatigue: bool = True, intensity_mapping: bool = True
    ) -> None:
        super().__init__()
        self.params = params or load_ding()
        self.intensity_mapping = intensity_mapping
        self.p = pack(self.params, fatigue)
        self.state = np.zeros(K.N_STATE)
        self.state[K.A] = self.params.a_rest_n_per_s
        self.state[K.KM] = self.params.km_rest
        self.state[K.TAU1] = self.params.tau1_rest_s
        self.state[K.LAM] = 1.0
        self.state[K.T_LAST] = -1e9

    def intensity_factor(self, current_ma: NDArray[np.float64]) -> NDArray[np.float64]:
        """λ per pulse; NaN current (or mapping off) means λ = 1."""
        c = np.asarray(current_ma, dtype=float)
        if not self.intensity_mapping:
            return np.ones_like(c)
        q = self.params
        lam = q.intensity_ar * (
            np.tanh(q.intensity_bs_per_ma * (np.nan_to_num(c) - q.intensity_is_ma)) + q.intensity_cr
        )
        return np.where(np.isnan(c), 1.0, np.maximum(lam, 0.0))

    def pulse_inputs(
        self, current_ma: NDArray[np.float64], pulse_width_us: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        return self.intensity_factor(current_ma)

    def _integrate(
        self,
        pulse_t: NDArray[np.float64],
        pulse_in: NDArray[np.float64],
        out_t: NDArray[np.float64],
        out: NDArray[np.float64],
    ) -> None:
        K.integrate(self.state, self.p, pulse_t, pulse_in, out_t, out, H_MAX_S)
