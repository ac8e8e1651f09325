"""The evaluation's yardsticks beside ``open_loop_max`` (issue 26): what a
controller's standing time is judged against. They are harness strategies,
not controllers: the oracle reads the rig's truth, which no controller may
(tests/test_standing_controller.py), so none of this is in control/.

* ``oracle``: sees the true holding force and the true quadriceps force of
  its leg after every pulse; aims ``ORACLE_MARGIN`` above the need with a
  fast law (the recruitment it has, scaled by need / force, half the way
  per pulse, rising at ``ORACLE_RISE_MA_PER_S`` and falling no faster than
  the device lets a standing channel fall: its hold level, the ceiling,
  over the programme's minimum sit-down time; a faster fall is refused by
  the device's output stage and the host stops on its over-delivery), and
  a knee guard: a knee flexed
  past ``KNEE_GUARD_DEG`` gets the ceiling until it is straight again. It
  recruits only what the need takes, so the fibres it leaves at rest are
  fresh when the need grows: it stands at least as long as the ceiling
  does (a test), which makes it the upper yardstick.

  It rations only a leg with room to ration: at the stand-up, at the
  ceiling, once the leg's true force stops rising, a leg whose need with
  the margin is ``ORACLE_RATION_BELOW`` of that force or more stays at the
  ceiling for the whole stand, as ``open_loop_max`` does. Near its
  capacity there is little to save, the leg soon stands on the arms'
  catches (sim/standing_physiology.py), and how long that lasts is
  chaotic: on the heavier need's patient 4 (walker share 0.3, need 0.86 of
  the force at the ceiling) the ceiling stands 49.8 s, but 215-219 mA, or
  190-210 mA for the first 13 s, stand 45.5-46.8 s; rationing stood 49.55
  s (docs/controllers.md, "The yardstick").
* ``open_loop_80pct``: 0.8 × the ceiling, constant.
* ``clinician``: the holding test's level × 1.2, raised 10 mA every 20 s
  (a clinic's rule of thumb when no controller runs)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Protocol

from control.controller_notices import ControllerNotice
from control.intensity import Strategy
from control.muscle_model import RecruitmentCurve
from control.standing import SensorFrame

Baseline = Literal["oracle", "open_loop_80pct", "clinician"]
BASELINES: tuple[Baseline, ...] = ("oracle", "open_loop_80pct", "clinician")
EvalStrategy = Strategy | Baseline

ORACLE_MARGIN = 0.05
ORACLE_RATION_BELOW = 0.8  # need / force at the ceiling, at the stand-up
KNEE_GUARD_DEG = 0.3
ORACLE_RISE_MA_PER_S = 1000.0
# The programmes' min_sit_down_s (configs/programs/): a standing channel's
# output falls no faster than its hold level over it (the device's slew).
SIT_DOWN_S = 2.0
CLINICIAN_FACTOR = 1.2
CLINICIAN_STEP_MA = 10.0
CLINICIAN_EVERY_S = 20.0


class LegTruth(Protocol):
    force_n: float
    knee_deg: float
    holding_n: float


@dataclass
class BaselineOutput:
    current_ma: float


@dataclass
class ConstantLevel:
    """``open_loop_80pct``."""

    current_ma: float
    target_n: float = math.nan
    events: list[tuple[float, str]] = field(default_factory=list)
    notices: list[ControllerNotice] = field(default_factory=list)  # a yardstick gives none

    def begin(self, t_s: float) -> None:
        return None

    def step(self, t_s: float, frame: SensorFrame) -> BaselineOutput:
        return BaselineOutput(self.current_ma)


@dataclass
class ClinicianPolicy:
    """``clinician``: from the holding test's level, raised on a clock."""

    held_ma: float
    ceiling_ma: float
    target_n: float = math.nan
    events: list[tuple[float, str]] = field(default_factory=list)
    notices: list[ControllerNotice] = field(default_factory=list)  # a yardstick gives none
    _t0: float = 0.0

    def begin(self, t_s: float) -> None:
        self._t0 = t_s

    def step(self, t_s: float, frame: SensorFrame) -> BaselineOutput:
        raises = math.floor(max(0.0, t_s - self._t0) / CLINICIAN_EVERY_S)
        level = self.held_ma * CLINICIAN_FACTOR + CLINICIAN_STEP_MA * raises
        return BaselineOutput(min(level, self.ceiling_ma))


@dataclass
class Oracle:
    """``oracle``: the truth-seeing fast law with a knee guard."""

    curve: RecruitmentCurve  # only to scale recruitment: the truth does the rest
    ceiling_ma: float
    period_s: float
    margin: float = ORACLE_MARGIN
    ration_below: float = ORACLE_RATION_BELOW
    current_ma: float = 0.0
    target_n: float = math.nan
    events: list[tuple[float, str]] = field(default_factory=list)
    notices: list[ControllerNotice] = field(default_factory=list)  # a yardstick gives none
    _truth: LegTruth | None = None
    _guarding: bool = False
    _rationing: bool | None = None  # decided at the stand-up's peak force
    _peak_n: float = 0.0

    def begin(self, t_s: float) -> None:
        self.current_ma = self.ceiling_ma  # the stand-up reached the ceiling

    def observe(self, truth: LegTruth) -> None:
        """The truth after a pulse: the next step acts on it."""
        self._truth = truth

    def step(self, t_s: float, frame: SensorFrame) -> BaselineOutput:
        """One step of the law per pulse's truth: a caller that steps more
        often (the product's loop ticks faster than the pulses) holds the
        current until the next truth, as the harness's one step per pulse."""
        truth, self._truth = self._truth, None
        if truth is None:
            return BaselineOutput(self.current_ma)
        need = truth.holding_n * (1.0 + self.margin)
        self.target_n = need
        if self._rationing is None:
            # At the ceiling still: once its force stops rising (the
            # muscle's activation and potentiation at the stand-up), the
            # true force is the leg's capacity.
            peak, self._peak_n = self._peak_n, max(self._peak_n, truth.force_n)
            if truth.force_n > peak:
                return BaselineOutput(self.current_ma)
            self._rationing = need < self.ration_below * self._peak_n
            if not self._rationing:
                self.events.append(
                    (
                        round(t_s, 3),
                        f"need {need:.0f} N of {self._peak_n:.0f} N at the ceiling: "
                        "no room to ration, the ceiling",
                    )
                )
        if not self._rationing:
            return BaselineOutput(self.current_ma)
        if truth.knee_deg > KNEE_GUARD_DEG:
            if not self._guarding:
                self._guarding = True
                self.events.append((round(t_s, 3), "knee flexed: ceiling"))
            wanted = self.ceiling_ma
        else:
            self._guarding = False
            r_now = self.curve.fraction(self.current_ma)
            if truth.force_n > 1.0 and r_now > 0.0:
                r_want = min(r_now * need / truth.force_n, 0.999)
                wanted = self.current_ma + 0.5 * (self.curve.current_for(r_want) - self.current_ma)
            else:
                wanted = self.ceiling_ma
        rise = ORACLE_RISE_MA_PER_S * self.period_s
        fall = self.ceiling_ma / SIT_DOWN_S * self.period_s
        lowest = max(self.current_ma - fall, 0.0)
        self.current_ma = min(max(wanted, lowest), self.current_ma + rise, self.ceiling_ma)
        return BaselineOutput(self.current_ma)
