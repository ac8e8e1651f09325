"""Walking programs (``configs/programs/*.yaml``): the channel sequences and
timings of stand-up, stance, stepping and sit-down, by channel role."""

from __future__ import annotations

from typing import Literal, Self

from pydantic import Field, model_validator

from hal import hardware_limits as hw
from hal.config_loader import FrozenModel, load_model

QuadRole = Literal["quad_l", "quad_r"]
PeronealRole = Literal["peroneal_l", "peroneal_r"]
StandRole = Literal["quad_l", "quad_r", "gluteal_l", "gluteal_r"]


class StandUp(FrozenModel):
    ramp_s: float = Field(gt=0, le=10)
    roles: list[StandRole] = Field(min_length=2)


class Stance(FrozenModel):
    current_ma: dict[StandRole, float]

    @model_validator(mode="after")
    def _quads(self) -> Self:
        for role in ("quad_l", "quad_r"):
            if self.current_ma.get(role, 0.0) <= 0:
                raise ValueError(f"current_ma.{role}: both quadriceps need a stance current")
        for role, value in self.current_ma.items():
            if value not in hw.CURRENT_MA:
                raise ValueError(
                    f"current_ma.{role} = {value:g}: allowed {hw.CURRENT_MA.text('mA')}"
                )
        return self


class Step(FrozenModel):
    swing_s: float = Field(gt=0, le=3)
    peroneal_ma: dict[PeronealRole, float]
    quad_return_ramp_s: float = Field(ge=0, le=2)


class SitDown(FrozenModel):
    ramp_s: float = Field(gt=0, le=10)


class Adjust(FrozenModel):
    step_ma: float = Field(gt=0, le=20)
    repeat_delay_s: float = Field(gt=0, le=5)
    repeat_every_s: float = Field(ge=0.1, le=5)


class Limits(FrozenModel):
    """Stored on the device too (its safety configuration), which enforces
    them whatever the host sends."""

    max_swing_s: float = Field(ge=hw.MAX_SWING_MS.lo / 1000, le=hw.MAX_SWING_MS.hi / 1000)
    max_rise_ma_per_s: float = Field(gt=0, le=2000)
    min_stance_ma: float = Field(ge=hw.CURRENT_MA.lo, le=hw.CURRENT_MA.hi)
    # Falls: the swing leg's quadriceps off and a peroneal channel off at once
    # (4000 mA/s: 160 mA in 40 ms); any other standing channel no faster than
    # its hold level over min_sit_down_s, so no sit-down is quicker.
    max_fall_ma_per_s: float = Field(4000, gt=0, le=hw.FALL_MA_PER_S.hi)
    min_sit_down_s: float = Field(
        2.0, ge=hw.MIN_SIT_DOWN_MS.lo / 1000, le=hw.MIN_SIT_DOWN_MS.hi / 1000
    )
    # Swings over time (hal.swing_ledger): one leg cannot chain swings.
    min_double_stance_s: float = Field(
        0.2, ge=hw.MIN_DOUBLE_STANCE_MS.lo / 1000, le=hw.MIN_DOUBLE_STANCE_MS.hi / 1000
    )
    swing_window_s: float = Field(
        10.0, ge=hw.SWING_WINDOW_MS.lo / 1000, le=hw.SWING_WINDOW_MS.hi / 1000
    )
    max_swing_share_pct: int = Field(60, ge=hw.MAX_SWING_SHARE_PCT.lo, le=hw.MAX_SWING_SHARE_PCT.hi)


class WalkingProgram(FrozenModel):
    schema_version: Literal[1]
    kind: Literal["walking_program"]
    name: str = Field(min_length=1, max_length=64)
    stand_up: StandUp
    stance: Stance
    step: Step
    sit_down: SitDown
    adjust: Adjust
    limits: Limits

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        if self.step.swing_s > self.limits.max_swing_s:
            raise ValueError(
                f"step.swing_s {self.step.swing_s:g} exceeds limits.max_swing_s "
                f"{self.limits.max_swing_s:g}"
            )
        if self.sit_down.ramp_s < self.limits.min_sit_down_s:
            raise ValueError(
                f"sit_down.ramp_s {self.sit_down.ramp_s:g} is shorter than "
                f"limits.min_sit_down_s {self.limits.min_sit_down_s:g}"
            )
        for role in ("quad_l", "quad_r"):
            level = self.stance.current_ma[role]
            if level < self.limits.min_stance_ma:
                raise ValueError(
                    f"stance.current_ma.{role} {level:g} is below "
                    f"limits.min_stance_ma {self.limits.min_stance_ma:g}"
                )
        return self


def load_program(path: str) -> WalkingProgram:
    return load_model(WalkingProgram, path)
