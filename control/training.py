"""Training programmes (``configs/programs/*.yaml``; seed 2.1 and 2.5): walking
(``control.program.WalkingProgram``), standing with timed rests, and a sitting
quadriceps exercise; and their compilation into the one state machine both
ends run (``hal.walker_core.CoreProgram``).

Every kind carries the same ``limits`` block (the stance minimum, rates and
times the device's safety configuration stores), so any of them can be the
programme a patient's configuration is built from, and a device image of any
of them is checked against that configuration the same way."""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Self

from pydantic import Field, model_validator

from control.program import (
    Adjust,
    Limits,
    SitDown,
    Stance,
    StandRole,
    StandUp,
    WalkingProgram,
    ramp_problems,
)
from hal import hardware_limits as hw
from hal.config_loader import ConfigError, FrozenModel, read_yaml, validate_model
from hal.program_image import quantized
from hal.walker_core import CoreProgram, ProgramKind

QuadRole = Literal["quad_l", "quad_r"]


class Bouts(FrozenModel):
    stand_s: float = Field(gt=0, le=3600)  # one standing bout, then a sit-down by itself
    rest_s: float = Field(ge=0, le=3600)  # seated rest before the next bout may start
    count: int = Field(ge=1, le=50)


class StandingProgram(FrozenModel):
    """Standing in bouts with timed seated rests: weight bearing (bone,
    circulation) and quadriceps endurance without stepping."""

    schema_version: Literal[1]
    kind: Literal["standing_program"]
    name: str = Field(min_length=1, max_length=64)
    stand_up: StandUp
    stance: Stance
    bouts: Bouts
    sit_down: SitDown
    adjust: Adjust
    limits: Limits

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        _sit_and_stance(self.sit_down, self.stance, self.limits)
        _ramps_within_limits(self)
        return self


class Cycle(FrozenModel):
    """One knee-extension repetition: ramp up, hold, ramp down, rest."""

    ramp_up_s: float = Field(gt=0, le=10)
    on_s: float = Field(ge=0, le=60)
    ramp_down_s: float = Field(gt=0, le=10)
    off_s: float = Field(ge=0, le=120)


class SittingExercise(FrozenModel):
    """Seated quadriceps training (seed 2.5: knee extension against gravity,
    the strength and fatigue-resistance gains of Table 2.1)."""

    schema_version: Literal[1]
    kind: Literal["sitting_exercise"]
    name: str = Field(min_length=1, max_length=64)
    roles: list[QuadRole] = Field(min_length=1, max_length=2)
    current_ma: dict[QuadRole, float]
    cycle: Cycle
    repetitions: int = Field(ge=1, le=500)
    alternate: bool = False  # one leg per repetition, in the order of ``roles``
    total_s: float = Field(gt=0, le=7200)  # the session stops (ramped down) at this time
    adjust: Adjust
    limits: Limits

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        if len(set(self.roles)) != len(self.roles):
            raise ValueError(f"roles {self.roles}: each quadriceps once")
        for role in self.roles:
            level = self.current_ma.get(role, 0.0)
            if level <= 0:
                raise ValueError(f"current_ma.{role}: an exercised quadriceps needs a level")
            if level not in hw.CURRENT_MA:
                raise ValueError(
                    f"current_ma.{role} = {level:g}: allowed {hw.CURRENT_MA.text('mA')}"
                )
        extra = sorted(set(self.current_ma) - set(self.roles))
        if extra:
            raise ValueError(f"current_ma has {extra}, which roles does not exercise")
        _ramps_within_limits(self)
        return self


def _ramps_within_limits(program: object) -> None:
    """A ramp faster than the programme's own rise or fall rate is refused as
    the file loads, as the device refuses its image (issue 25, item 1)."""
    too_fast = ramp_problems(program)
    if too_fast:
        raise ValueError("; ".join(too_fast))


def _sit_and_stance(sit_down: SitDown, stance: Stance, limits: Limits) -> None:
    if sit_down.ramp_s < limits.min_sit_down_s:
        raise ValueError(
            f"sit_down.ramp_s {sit_down.ramp_s:g} is shorter than "
            f"limits.min_sit_down_s {limits.min_sit_down_s:g}"
        )
    for role in ("quad_l", "quad_r"):
        level = stance.current_ma[role]
        if level < limits.min_stance_ma:
            raise ValueError(
                f"stance.current_ma.{role} {level:g} is below "
                f"limits.min_stance_ma {limits.min_stance_ma:g}"
            )


TrainingProgram = WalkingProgram | StandingProgram | SittingExercise
KINDS: dict[str, type[FrozenModel]] = {
    "walking_program": WalkingProgram,
    "standing_program": StandingProgram,
    "sitting_exercise": SittingExercise,
}


def load_training_program(path: str | Path) -> TrainingProgram:
    """Any programme kind, by its ``kind`` key (ConfigError naming the file
    and the field otherwise)."""
    source = str(path)
    data = read_yaml(Path(path))
    kind = data.get("kind")
    if kind == "walking_program":
        return validate_model(WalkingProgram, data, source)
    if kind == "standing_program":
        return validate_model(StandingProgram, data, source)
    if kind == "sitting_exercise":
        return validate_model(SittingExercise, data, source)
    raise ConfigError(source, [f"kind = {kind!r}: not a programme (allowed: {', '.join(KINDS)})"])


def check_standing_data(data: dict[str, object], source: str) -> list[str]:
    validate_model(StandingProgram, data, source)
    return []


def check_sitting_data(data: dict[str, object], source: str) -> list[str]:
    validate_model(SittingExercise, data, source)
    return []


def core_program(program: TrainingProgram) -> CoreProgram:
    """The state machine's numbers for ``program``, at the resolution a
    device image holds: the host runs exactly what the device would."""
    adjust = program.adjust
    limits = program.limits
    common = {
        "name": program.name,
        "adjust_step_ma": adjust.step_ma,
        "repeat_delay_s": adjust.repeat_delay_s,
        "repeat_every_s": adjust.repeat_every_s,
        "min_stance_ma": limits.min_stance_ma,
        "max_rise_ma_per_s": limits.max_rise_ma_per_s,
        "min_double_stance_s": limits.min_double_stance_s,
        "swing_window_s": limits.swing_window_s,
        "max_swing_share_pct": limits.max_swing_share_pct,
    }
    if isinstance(program, WalkingProgram):
        levels: dict[str, float] = dict(program.stance.current_ma.items())
        levels.update(program.step.peroneal_ma.items())
        core = CoreProgram(
            kind=ProgramKind.WALK,
            levels_ma=levels,
            stand_up_ramp_s=program.stand_up.ramp_s,
            stand_up_roles=tuple(program.stand_up.roles),
            swing_s=program.step.swing_s,
            quad_return_ramp_s=program.step.quad_return_ramp_s,
            sit_down_ramp_s=program.sit_down.ramp_s,
            **common,  # type: ignore[arg-type]
        )
    elif isinstance(program, StandingProgram):
        stand_levels: dict[str, float] = dict(program.stance.current_ma.items())
        core = CoreProgram(
            kind=ProgramKind.STAND,
            levels_ma=stand_levels,
            stand_up_ramp_s=program.stand_up.ramp_s,
            stand_up_roles=tuple(program.stand_up.roles),
            sit_down_ramp_s=program.sit_down.ramp_s,
            stand_s=program.bouts.stand_s,
            rest_s=program.bouts.rest_s,
            bouts=program.bouts.count,
            **common,  # type: ignore[arg-type]
        )
    else:
        cycle = program.cycle
        core = CoreProgram(
            kind=ProgramKind.SIT,
            levels_ma=dict(program.current_ma.items()),
            exercise_roles=tuple(program.roles),
            ramp_up_s=cycle.ramp_up_s,
            on_s=cycle.on_s,
            ramp_down_s=cycle.ramp_down_s,
            off_s=cycle.off_s,
            repetitions=program.repetitions,
            alternate=program.alternate,
            total_s=program.total_s,
            **common,  # type: ignore[arg-type]
        )
    return quantized(core)


__all__ = [
    "KINDS",
    "Bouts",
    "Cycle",
    "SittingExercise",
    "StandRole",
    "StandingProgram",
    "TrainingProgram",
    "check_sitting_data",
    "check_standing_data",
    "core_program",
    "load_training_program",
]
