"""Plant parameters, loaded from ``configs/plant/*.yaml`` (frozen, validated).
Where a value is the seed's, the YAML says so; where we chose it, the YAML
says why. docs/plant.md derives the corrected Table 3.1."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field

from hal.config_loader import FrozenModel, load_model
from hal.configs import CONFIGS_DIR

PLANT_DIR = CONFIGS_DIR / "plant"


class Recruitment(FrozenModel):
    threshold_ma: float = Field(ge=0, le=400)
    slope_per_ma: float = Field(gt=0, le=1)
    midpoint_ma: float = Field(ge=0, le=400)
    chronaxie_us: float = Field(gt=0, le=2000)
    reference_width_us: float = Field(ge=100, le=300)


class Facilitation(FrozenModel):
    gain: float = Field(ge=0, le=1)
    tau_s: float = Field(gt=0, le=60)


class Activation(FrozenModel):
    model: Literal["A", "B"]
    ap_duration_s: float = Field(gt=0, le=0.02)
    r0_per_s: float = Field(gt=0)
    ca_sat: float = Field(gt=0)
    vm_per_s: float = Field(gt=0)
    km: float = Field(gt=0)
    t_atc_s: float = Field(gt=0)
    t_dtc_s: float = Field(gt=0)


class Musculotendon(FrozenModel):
    force_per_area_n_per_cm2: float = Field(gt=0, le=100)
    pcsa_cm2: float = Field(gt=0, le=200)
    optimal_fibre_length_m: float = Field(gt=0, le=0.5)
    passive_slack_fibre_length_m: float = Field(gt=0, le=0.5)
    pennation_deg: float = Field(ge=0, lt=60)
    tendon_slack_length_m: float = Field(gt=0, le=1)
    tendon_toe_force_n: float = Field(gt=0)
    tendon_toe_strain: float = Field(gt=0, le=0.2)
    tendon_stiffness_n_per_m: float = Field(gt=0)
    passive_ap_n: float = Field(ge=0)
    passive_kpe_per_m: float = Field(gt=0)
    damping_n_s_per_m: float = Field(gt=0)
    vmax_m_per_s: float = Field(gt=0)
    fl_b: tuple[float, float, float]
    fv_c: tuple[float, float, float]
    c_lmt: dict[int, float] = Field(min_length=2)
    knee_angle_deg: float = Field(ge=0, le=90)

    @property
    def max_force_n(self) -> float:
        return self.force_per_area_n_per_cm2 * self.pcsa_cm2

    @property
    def cos_alpha(self) -> float:
        return math.cos(math.radians(self.pennation_deg))

    def tendon_toe(self) -> tuple[float, float, float]:
        """(A_t, k_te, l_tc) of eq 3.2 such that the exponential toe meets the
        linear part at the toe strain with equal force and slope."""
        dl = self.tendon_toe_strain * self.tendon_slack_length_m
        f_c, k_t = self.tendon_toe_force_n, self.tendon_stiffness_n_per_m
        # k_te·E/(E − 1) = k_t/F_c with E = exp(k_te·dl): solve by fixed point.
        k_te = k_t / f_c
        for _ in range(200):
            k_te = (k_t / f_c) * (1.0 - math.exp(-k_te * dl))
        a_t = f_c / (math.exp(k_te * dl) - 1.0)
        return a_t, k_te, self.tendon_slack_length_m + dl

    def musculotendon_length_m(self, knee_angle_deg: float) -> float:
        """In-vivo length from Table 3.1's C_lmt (slack length / in-vivo length),
        interpolated linearly between the tabulated knee angles."""
        angles = sorted(self.c_lmt)
        c = float(_interp(knee_angle_deg, angles, [self.c_lmt[a] for a in angles]))
        slack = self.tendon_slack_length_m + self.passive_slack_fibre_length_m * self.cos_alpha
        return slack / c


def _interp(x: float, xs: list[int], ys: list[float]) -> float:
    if x <= xs[0]:
        return ys[0]
    for (x0, y0), (x1, y1) in zip(
        zip(xs, ys, strict=True), zip(xs[1:], ys[1:], strict=True), strict=False
    ):
        if x <= x1:
            return y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    return ys[-1]


class Curve(FrozenModel):
    k1: float
    k2: float = Field(gt=0)
    k3: float
    k4: float


class ForceFn(FrozenModel):
    d5: float
    d6: float
    d7: float


class Descriptor(FrozenModel):
    rest: float
    fatigue: Curve
    recovery: Curve
    force: ForceFn


class SlowFatigue(FrozenModel):
    """The slow store (issue 26): what keeps force falling past the
    metabolic plateau (docs/plant.md, "Slow fatigue")."""

    depletion_tau_s: float = Field(gt=0)  # at dose 1 (a fully recruited fibre at 30 Hz)
    recovery_tau_s: float = Field(gt=0)
    floor: float = Field(ge=0, le=1)  # force factor of an empty store


class LowFrequencyFatigue(FrozenModel):
    """Long-lasting low-frequency force loss (issue 26): a lost share of SR
    Ca release (docs/plant.md, "Low-frequency fatigue")."""

    max_release_loss: float = Field(ge=0, lt=1)
    rate_per_s: float = Field(gt=0)  # at dose 1
    recovery_tau_s: float = Field(gt=0)


class Metabolic(FrozenModel):
    descriptor: Literal["pi_ph", "ph", "pi", "h2po4"]
    activation_cost_share: float = Field(ge=0, le=1)
    occlusion_force_fraction: float = Field(gt=0, le=1)
    oxidative_capacity: float = Field(ge=0, le=1)
    update_s: float = Field(gt=0, le=0.5)
    reference_frequency_hz: float = Field(ge=10, le=100)
    ph: Descriptor
    pi: Descriptor
    h2po4_force: ForceFn
    slow: SlowFatigue
    low_frequency: LowFrequencyFatigue
    printed_table_3_1: dict[str, float]


class KneeRig(FrozenModel):
    r3_m: float = Field(gt=0)
    r4_m: float = Field(gt=0)
    r5_m: float = Field(gt=0)
    shank_mass_kg: float = Field(gt=0)
    passive_torque_nm: float


class GiatMizrahiParams(FrozenModel):
    schema_version: Literal[1]
    kind: Literal["plant_parameters"]
    model: Literal["giat-mizrahi"]
    recruitment: Recruitment
    facilitation: Facilitation
    activation: Activation
    musculotendon: Musculotendon
    metabolic: Metabolic
    knee_rig: KneeRig


class DingParams(FrozenModel):
    schema_version: Literal[1]
    kind: Literal["plant_parameters"]
    model: Literal["ding2003"]
    tau_c_s: float = Field(gt=0)
    a_rest_n_per_s: float = Field(gt=0)
    tau1_rest_s: float = Field(gt=0)
    tau2_s: float = Field(gt=0)
    km_rest: float = Field(gt=0)
    r0_offset: float = Field(ge=0)
    tau_fat_s: float = Field(gt=0)
    alpha_a_per_s2: float
    alpha_tau1_per_n: float
    alpha_km_per_s_n: float
    intensity_ar: float
    intensity_bs_per_ma: float
    intensity_is_ma: float
    intensity_cr: float


def load_giat(path: str | None = None) -> GiatMizrahiParams:
    return load_model(GiatMizrahiParams, path or PLANT_DIR / "giat-mizrahi.yaml")


def load_ding(path: str | None = None) -> DingParams:
    return load_model(DingParams, path or PLANT_DIR / "ding2003.yaml")
