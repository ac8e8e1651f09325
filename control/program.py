"""Walking programs (``configs/programs/*.yaml``): the channel sequences and
timings of stand-up, stance, stepping and sit-down, by channel role."""

from __future__ import annotations

from typing import Literal, Self

from pydantic import Field, model_validator

from hal import hardware_limits as hw
from hal.config_loader import FrozenModel, load_model
from hal.program_image import Ramp, ramp_text
from hal.walker_core import STAND_ROLES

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
        too_fast = ramp_problems(self)
        if too_fast:
            raise ValueError("; ".join(too_fast))
        return self


def _ms(seconds: float) -> float:
    return round(seconds * 1000) / 1000


def _dma(current_ma: float) -> float:
    return round(current_ma * 10) / 10


def ramp_problems(program: object) -> list[str]:
    """Every ramp from 0 or to 0 in a programme file (any kind: a walking or
    standing programme's stand-up, a sitting exercise's ramps up and down)
    that is faster than its own ``limits`` allow, each naming the field and
    the role: a stand-up that takes a role from 0 to its stance level in
    ``stand_up.ramp_s`` needs level / ramp_s ≤ ``limits.max_rise_ma_per_s``
    (the rise rate the device's safety configuration stores for every
    channel); a standing role with a stance level outside ``stand_up.roles``
    steps to it when the stand-up ends. Judged at the resolution the device
    holds (ms, 0.1 mA, whole mA/s), so a file passes here exactly when its
    image passes ``hal.program_image.problems``' same rule. Duck-typed over
    ``control.training``'s kinds (this module cannot import them)."""
    limits = getattr(program, "limits", None)
    if not isinstance(limits, Limits):
        return []
    rise = float(round(limits.max_rise_ma_per_s))
    fall = float(round(limits.max_fall_ma_per_s))
    checks: list[tuple[Ramp, float, str]] = []
    stand_up, stance = getattr(program, "stand_up", None), getattr(program, "stance", None)
    if isinstance(stand_up, StandUp) and isinstance(stance, Stance):
        for role, value in stance.current_ma.items():
            level = _dma(value)
            if level <= 0:
                continue
            if role in stand_up.roles:
                ramp = Ramp("stand_up.ramp_s", role, _ms(stand_up.ramp_s), level)
            elif role in STAND_ROLES:
                why = f"stand_up.roles lacks {role}: it steps"
                ramp = Ramp("stand_up.ramp_s", role, 0.0, level, step_why=why)
            else:
                continue
            checks.append((ramp, rise, "limits.max_rise_ma_per_s"))
    cycle, levels = getattr(program, "cycle", None), getattr(program, "current_ma", None)
    roles = getattr(program, "roles", None)
    if cycle is not None and isinstance(levels, dict) and isinstance(roles, list):
        for role in dict.fromkeys(roles):
            level = _dma(float(levels.get(role, 0.0)))
            if level <= 0:
                continue
            up = Ramp("cycle.ramp_up_s", role, _ms(float(cycle.ramp_up_s)), level)
            down = Ramp("cycle.ramp_down_s", role, _ms(float(cycle.ramp_down_s)), level, False)
            checks.append((up, rise, "limits.max_rise_ma_per_s"))
            checks.append((down, fall, "limits.max_fall_ma_per_s"))
    reasons = (ramp_text(ramp, rate, rule) for ramp, rate, rule in checks)
    return [why for why in reasons if why is not None]


def load_program(path: str) -> WalkingProgram:
    return load_model(WalkingProgram, path)
