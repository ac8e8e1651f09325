"""A standing patient's leg, as the standing knee (sim/plant/knee.py) and
the standing physiology (sim/standing_physiology.py) take it: body mass
and the walker's share, the knee's geometry, inertia, passive moments and
buckle angle, the landing leg's load transfer after a swing, and the
behaviour's rates and strengths for the population's median patient
(configs/plant/leg.yaml; docs/plant.md)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from hal.config_loader import FrozenModel, load_model
from sim.plant.params import PLANT_DIR

GRAVITY = 9.81
# Keys of the flexion reflex and the hip of the old leg model, retired with
# it (issue 26 item 2: nothing read them): an older leg file that has them
# still loads, and they are dropped.
RETIRED_KEYS = frozenset(
    {
        "reflex_gain",
        "reflex_clearance_m",
        "reflex_min_clearance_m",
        "habituation_per_swing",
        "habituation_recovery_s",
        "hip_moment_arm_m",
        "trunk_offset_m",
    }
)


class LegParams(FrozenModel):
    # 2 adds the standing physiology (issue 26); a version-1 file loads with
    # its defaults.
    schema_version: Literal[1, 2]
    kind: Literal["leg_parameters"]
    body_mass_kg: float = Field(gt=20, le=200)
    walker_share: float = Field(ge=0, lt=1)
    shank_length_m: float = Field(gt=0.2, le=0.7)
    quad_moment_arm_m: float = Field(gt=0.01, le=0.1)
    posture_offset_deg: float = Field(ge=0, le=30)
    knee_inertia_kg_m2: float = Field(gt=0)
    knee_damping_nm_s_per_rad: float = Field(ge=0)
    extension_stop_nm_per_rad: float = Field(gt=0)
    extension_stop_damping_nm_s_per_rad: float = Field(150.0, ge=0)
    # Standing knee dynamics (sim/plant/knee.py, issue 15); defaults keep
    # older leg files valid.
    extension_stop_deg: float = Field(0.0, ge=-15, le=0)
    knee_stiffness_nm_per_rad: float = Field(5.0, ge=0, le=200)
    knee_neutral_deg: float = Field(0.0, ge=-15, le=90)
    buckle_angle_deg: float = Field(gt=0, le=90)
    # After a swing the landing leg takes its half over this (the device's
    # standing model, sim/standing_model.py).
    load_transfer_s: float = Field(0.4, ge=0, le=3)
    # Standing physiology (sim/standing_physiology.py, issue 26 item 4): the
    # population's median patient; each virtual patient scales the rates and
    # strengths by his own factors (sim/population.py). 0 turns one off.
    c_posture_per_min: float = Field(0.5, ge=0, le=10)
    c_posture_hold_s: float = Field(20.0, gt=0, le=600)
    c_posture_offset_deg: float = Field(3.0, ge=0, le=15)
    posture_switch_s: float = Field(1.5, ge=0, le=10)
    arm_max_share: float = Field(0.8, ge=0, le=0.95)
    arm_delay_ms: float = Field(200.0, ge=0, le=1000)
    arm_deadband_deg: float = Field(0.5, ge=0, le=30)
    arm_full_deg: float = Field(3.0, gt=0, le=30)
    arm_per_deg_s: float = Field(0.05, ge=0, le=1)
    arm_tau_s: float = Field(0.1, ge=0, le=2)
    arm_endurance_s: float = Field(30.0, gt=0, le=3600)
    arm_recovery_s: float = Field(60.0, gt=0, le=3600)
    load_ramp_min_s: float = Field(0.3, ge=0, le=5)
    load_ramp_max_s: float = Field(1.0, ge=0, le=5)
    spasms_per_min: float = Field(0.1, ge=0, le=10)
    spasm_min_s: float = Field(0.5, gt=0, le=30)
    spasm_max_s: float = Field(3.0, gt=0, le=30)
    spasm_force_n: float = Field(100.0, ge=0, le=1000)

    @model_validator(mode="before")
    @classmethod
    def _drop_retired(cls, data: Any) -> Any:
        if isinstance(data, dict):
            return {k: v for k, v in data.items() if k not in RETIRED_KEYS}
        return data

    @model_validator(mode="after")
    def _ordered(self) -> LegParams:
        if self.load_ramp_max_s < self.load_ramp_min_s:
            raise ValueError("load_ramp_max_s must be >= load_ramp_min_s")
        if self.spasm_max_s < self.spasm_min_s:
            raise ValueError("spasm_max_s must be >= spasm_min_s")
        if self.arm_full_deg <= self.arm_deadband_deg:
            raise ValueError("arm_full_deg must be > arm_deadband_deg")
        return self


def load_leg(path: str | None = None) -> LegParams:
    return load_model(LegParams, path or PLANT_DIR / "leg.yaml")
