"""The Ding et al. 2003 plant behind MusclePlant."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sim.plant import ding_kernel as K
from sim.plant.base import PlantResult, PulseTrain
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


class DingPlant:
    observable_names = K.OBS_NAMES

    def __init__(
        self, params: DingParams | None = None, fatigue: bool = True, intensity_mapping: bool = True
    ) -> None:
        self.params = params or load_ding()
        self.intensity_mapping = intensity_mapping
        self.p = pack(self.params, fatigue)
        self.state = np.zeros(K.N_STATE)
        self.state[K.A] = self.params.a_rest_n_per_s
        self.state[K.KM] = self.params.km_rest
        self.state[K.TAU1] = self.params.tau1_rest_s
        self.state[K.LAM] = 1.0
        self.state[K.T_LAST] = -1e9
        self._pending: list[tuple[float, float]] = []

    @property
    def t_s(self) -> float:
        return float(self.state[K.T])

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

    def deliver(
        self, t_s: float, current_ma: float | None = None, pulse_width_us: float = 300.0
    ) -> None:
        if t_s < self.t_s:
            raise ValueError(f"pulse at {t_s} s is before the plant's time {self.t_s} s")
        c = np.array([np.nan if current_ma is None else current_ma])
        self._pending.append((t_s, float(self.intensity_factor(c)[0])))

    def advance_to(self, t_s: float) -> dict[str, float]:
        pending = sorted(p for p in self._pending if p[0] <= t_s)
        self._pending = [p for p in self._pending if p[0] > t_s]
        out = np.zeros((1, K.N_OBS))
        K.integrate(
            self.state,
            self.p,
            np.array([p[0] for p in pending], dtype=float),
            np.array([p[1] for p in pending], dtype=float),
            np.array([t_s]),
            out,
            H_MAX_S,
        )
        return dict(zip(self.observable_names, (float(v) for v in out[0]), strict=True))

    def simulate(self, pulses: PulseTrain, t_out_s: NDArray[np.float64]) -> PlantResult:
        t_out = np.asarray(t_out_s, dtype=float)
        out = np.zeros((t_out.shape[0], K.N_OBS))
        K.integrate(
            self.state,
            self.p,
            np.asarray(pulses.t_s, dtype=float),
            self.intensity_factor(pulses.current_ma),
            t_out,
            out,
            H_MAX_S,
        )
        return PlantResult(t_out, {n: out[:, i] for i, n in enumerate(self.observable_names)})
