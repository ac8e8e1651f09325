"""The device's safety kernel: the rules a stimulator enforces on every command
and every tick from its stored safety configuration, whatever the host sends.
Pure functions over plain values, so the firmware, the tests and the
exhaustive checks (issue "Local mode") all apply the same rules.

Refusals are ``Nack`` (the code and field a CommandAck carries); the output
stage's own limiting is ``slew``. Rules (docs/protocol.md, "Safety kernel"):

* a setting within the hardware range, its ceiling and its dose caps;
* in STANCE and SWING each quadriceps stays at or above its stance minimum,
  except the swing leg's during its own swing;
* in every standing phase a peroneal channel is on only in its own swing,
  so at most one swing is ever stimulated; the device ends a swing itself
  after ``max_swing_ms``;
* outputs rise and fall within the stored rates; in a standing phase a
  standing channel falls no faster than its hold level over
  ``min_sit_down_ms``, so no sit-down (or drop) is quicker than that;
* phases follow STANDBY → STAND_UP → STANCE ⇄ SWING, STANCE/STAND_UP →
  SIT_DOWN → STANDBY (or back to STAND_UP); standing needs both quadriceps
  configured; sitting down is complete only when every standing channel's
  demand is 0;
* ceilings are raised only while disarmed and never below a standing
  channel's stance minimum.
"""

from __future__ import annotations

from dataclasses import dataclass

from hal.dose import charge_per_pulse_uc, rms_current_ma
from hal.hardware_limits import CURRENT_RESOLUTION_MA
from hal.protocol import DeviceState, NackCode, NackField, Phase, Role
from hal.safety_config import ChannelSafety, SafetyConfig
from sim.errors import SimError

TOLERANCE_MA = CURRENT_RESOLUTION_MA / 2


class Nack(SimError):
    def __init__(
        self, code: NackCode, field: NackField = NackField.NONE, channel: int | None = None
    ) -> None:
        super().__init__(f"{code.name} ({field.name.lower()})")
        self.code = code
        self.field = field
        self.channel = channel


ALLOWED_PHASES: dict[Phase, frozenset[Phase]] = {
    Phase.STANDBY: frozenset({Phase.STANDBY, Phase.STAND_UP}),
    Phase.STAND_UP: frozenset({Phase.STAND_UP, Phase.STANCE, Phase.SIT_DOWN}),
    Phase.STANCE: frozenset({Phase.STANCE, Phase.SWING_LEFT, Phase.SWING_RIGHT, Phase.SIT_DOWN}),
    Phase.SWING_LEFT: frozenset({Phase.SWING_LEFT, Phase.STANCE}),
    Phase.SWING_RIGHT: frozenset({Phase.SWING_RIGHT, Phase.STANCE}),
    Phase.SIT_DOWN: frozenset({Phase.SIT_DOWN, Phase.STANDBY, Phase.STAND_UP}),
}


def exempt_swing_quad(role: Role, phase: Phase) -> bool:
    """The swing leg's quadriceps during its own swing (Fig 2.6: off)."""
    return role.is_quadriceps and phase.swing_side == role.side


def swing_off(role: Role, phase: Phase) -> bool:
    """A peroneal (the swing's stimulus) must be off in this phase: upright
    and not its own leg's swing."""
    return role.is_peroneal and phase.is_standing and phase.swing_side != role.side


def stance_floor_ma(cfg: ChannelSafety, phase: Phase) -> float:
    """The least a channel may be demanded in ``phase`` (0: no floor)."""
    if phase.is_upright and cfg.role.is_quadriceps and not exempt_swing_quad(cfg.role, phase):
        return cfg.stance_min_ma
    return 0.0


@dataclass(frozen=True)
class Setting:
    current_ma: float
    pulse_width_us: int
    frequency_hz: float


def check_setting(
    cfg: ChannelSafety | None, state: DeviceState, phase: Phase, setting: Setting
) -> None:
    """SetChannel after the range check: ceiling, dose, arm state, phase rules."""
    current = setting.current_ma
    if current <= 0:
        if state.in_fallback:
            raise Nack(NackCode.BAD_STATE, NackField.MESSAGE)
        if cfg is not None and current < stance_floor_ma(cfg, phase) - TOLERANCE_MA:
            raise Nack(NackCode.STANCE_MIN, NackField.CURRENT, cfg.channel)
        return
    if cfg is None:
        raise Nack(NackCode.NOT_CONFIGURED, NackField.STORE)
    n = cfg.channel
    if current > cfg.ceiling_ma + TOLERANCE_MA:
        raise Nack(NackCode.ABOVE_CEILING, NackField.CURRENT, n)
    if charge_per_pulse_uc(current, setting.pulse_width_us) > cfg.max_charge_uc + 1e-9:
        raise Nack(NackCode.DOSE_LIMIT, NackField.CHARGE, n)
    rms = rms_current_ma(current, setting.pulse_width_us, setting.frequency_hz)
    if rms > cfg.max_rms_ma + 1e-9:
        raise Nack(NackCode.DOSE_LIMIT, NackField.RMS, n)
    if state is DeviceState.ESTOP:
        raise Nack(NackCode.ESTOP_LATCHED, NackField.CURRENT, n)
    if state is DeviceState.DISARMED:
        raise Nack(NackCode.DISARMED, NackField.CURRENT, n)
    if state.in_fallback:
        raise Nack(NackCode.BAD_STATE, NackField.MESSAGE, n)
    if current < stance_floor_ma(cfg, phase) - TOLERANCE_MA:
        raise Nack(NackCode.STANCE_MIN, NackField.CURRENT, n)
    if swing_off(cfg.role, phase):
        # No step unless standing in that side's swing: never two swings.
        raise Nack(NackCode.PHASE_RULE, NackField.CURRENT, n)


def check_phase(
    config: SafetyConfig | None,
    state: DeviceState,
    current: Phase,
    new: Phase,
    targets_ma: dict[int, float],
    outputs_ma: dict[int, float],
) -> None:
    if state.in_fallback:
        raise Nack(NackCode.BAD_STATE, NackField.MESSAGE)
    if new is Phase.STANDBY and current is Phase.STANDBY:
        return
    if state is DeviceState.ESTOP:
        raise Nack(NackCode.ESTOP_LATCHED, NackField.PHASE)
    if state is DeviceState.DISARMED:
        raise Nack(NackCode.DISARMED, NackField.PHASE)
    if config is None:
        raise Nack(NackCode.NOT_CONFIGURED, NackField.STORE)
    if new.is_standing and not config.standing_ready:
        raise Nack(NackCode.NOT_CONFIGURED, NackField.ROLE)
    if new not in ALLOWED_PHASES[current]:
        raise Nack(NackCode.PHASE_RULE, NackField.PHASE)
    if current is Phase.STANDBY and new is Phase.STAND_UP:
        for ch in config.channels:
            if ch.role.is_peroneal and targets_ma.get(ch.channel, 0.0) > 0:
                raise Nack(NackCode.PHASE_RULE, NackField.CURRENT, ch.channel)
    if new.swing_side and current is not new:
        for ch in config.channels:
            if ch.role.is_peroneal and outputs_ma.get(ch.channel, 0.0) > 0:
                # The last swing's peroneal is still coming down: one at a time.
                raise Nack(NackCode.PHASE_RULE, NackField.CURRENT, ch.channel)
    if current is Phase.SIT_DOWN and new is Phase.STANDBY:
        for ch in config.channels:
            if ch.role.is_standing and targets_ma.get(ch.channel, 0.0) > 0:
                # Seated means the standing channels are on their way to 0.
                raise Nack(NackCode.PHASE_RULE, NackField.CURRENT, ch.channel)


def check_ceiling(
    config: SafetyConfig | None, state: DeviceState, channel: int, ceiling_ma: float
) -> None:
    if config is None:
        raise Nack(NackCode.NOT_CONFIGURED, NackField.STORE)
    cfg = config.channel(channel)
    if cfg is None:
        raise Nack(NackCode.BAD_CHANNEL, NackField.CHANNEL, channel)
    if ceiling_ma > cfg.ceiling_ma + TOLERANCE_MA and state is not DeviceState.DISARMED:
        raise Nack(NackCode.BAD_STATE, NackField.CEILING, channel)
    if cfg.role.is_standing and ceiling_ma < cfg.stance_min_ma - TOLERANCE_MA:
        raise Nack(NackCode.STANCE_MIN, NackField.CEILING, channel)
    if cfg.role.is_standing and ceiling_ma <= 0:
        raise Nack(NackCode.STANCE_MIN, NackField.CEILING, channel)


def fall_rate_ma_per_s(cfg: ChannelSafety, phase: Phase, min_sit_down_ms: int) -> float:
    """Fastest fall now: in a standing phase a standing channel (but the swing
    leg's quadriceps in its swing) comes down no faster than its hold level
    over the minimum sit-down time."""
    rate = cfg.max_fall_ma_per_s
    if phase.is_standing and cfg.role.is_standing and not exempt_swing_quad(cfg.role, phase):
        rate = min(rate, max(cfg.hold_ma, cfg.stance_min_ma) * 1000.0 / min_sit_down_ms)
    return rate


def slew(
    output_ma: float,
    target_ma: float,
    dt_s: float,
    cfg: ChannelSafety,
    phase: Phase,
    sit_ms: int,
    stood: bool = False,
) -> float:
    """The output one step on towards the demand, within the stored rates.

    A quadriceps that has already stood (``stood``: at its stance minimum
    since it last sat) and is below its floor while upright (the landing leg
    after its swing) goes back to the floor at once: not buckling outranks
    comfort (the host supervisor's rule too). One that has not stood yet
    rises at the stored rate like every other output, so no programme or
    host can skip the stand-up by going to STANCE early (issue 25, item 1).
    ``dt_s`` is the caller's bounded tick (``bounded_step_us``)."""
    if target_ma > output_ma:
        if stood:
            floor = min(stance_floor_ma(cfg, phase), target_ma)
            output_ma = max(output_ma, floor)
        return min(target_ma, output_ma + cfg.max_rise_ma_per_s * dt_s)
    return max(target_ma, output_ma - fall_rate_ma_per_s(cfg, phase, sit_ms) * dt_s)


def still_stood(stood: bool, output_ma: float, cfg: ChannelSafety, phase: Phase) -> bool:
    """Whether a channel counts as standing after this tick: a quadriceps
    stands once its output reaches the stance minimum in a standing phase and
    stops standing when it falls below it outside its own swing (a sit-down,
    a fallback ramp, standby)."""
    if not cfg.role.is_quadriceps or not phase.is_standing:
        return False
    if output_ma >= cfg.stance_min_ma - TOLERANCE_MA:
        return True
    return stood and exempt_swing_quad(cfg.role, phase)


# The device loop runs every millisecond (NOMINAL_TICK_US). A tick interval
# longer than MAX_STEP_US (a stalled loop, a clock that jumped) or below 0
# (a clock that went back) is a clock fault: it is counted and reported, and
# the outputs and the fallback's timers advance by MAX_STEP_US at most, so
# no output moves more than its rate × MAX_STEP_US between two ticks,
# whatever the clock says (issue 25, item 8). 5 ms is what the device loop
# is specified to keep; a host-visible stall longer than that is reported.
NOMINAL_TICK_US = 1_000
MAX_STEP_US = 5_000
# Ticks in a row that read the same clock: a clock that stopped (the loop
# runs every millisecond, 50 equal readings are 50 ms of no time).
FROZEN_TICKS = 50


# The fallback's hold and ramp timers take a longer step (a loaded machine
# stalls the loop for tens of ms, and each stall would lengthen the hold),
# still bounded: a clock that jumps 4.5 s moves the hold on by 50 ms. The
# outputs never move faster for it: they follow the ramp through the slew.
MAX_TIMER_STEP_US = 50_000


def bounded_step_us(interval_us: int, bound_us: int = MAX_STEP_US) -> int:
    """The step the outputs (or, with MAX_TIMER_STEP_US, the fallback's
    timers) take for a tick interval."""
    return min(max(interval_us, 0), bound_us)


def clock_fault(interval_us: int) -> bool:
    return interval_us < 0 or interval_us > MAX_STEP_US
