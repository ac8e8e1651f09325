"""The patient's channel plan and the safety configuration the device stores
from it (``hal.safety_config``): ceilings and hold levels from the patient
profile, stance minimum, rates and swing/sit-down times from the walking
program, fallback timing and dose caps from the hardware profile. The same
numbers the host supervisor enforces, so host and device refuse alike."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from control.training import TrainingProgram
from hal.hardware_limits import MAX_CHARGE_UC
from hal.profile import HardwareProfile
from hal.protocol import Role
from hal.safety_config import ChannelSafety, SafetyConfig

# A channel the patient profile does not use: no output possible (ceiling 0),
# but the device still needs a complete record for it.
UNUSED_CHARGE_UC = 0.01


@dataclass(frozen=True)
class ChannelPlan:
    """One channel as the patient profile sets it up (built by the app layer)."""

    channel: int
    role: str
    ceiling_ma: float
    pulse_width_us: int
    frequency_hz: float
    hold_current_ma: float = 0.0

    @property
    def protocol_role(self) -> Role:
        return Role.from_label(self.role)


def device_safety_config(
    plans: Sequence[ChannelPlan], program: TrainingProgram, hardware: HardwareProfile
) -> SafetyConfig:
    by_channel = {p.channel: p for p in plans}
    limits = program.limits
    # A sitting exercise has no stance: hold levels then come from the patient.
    stance_block = getattr(program, "stance", None)
    stance: dict[str, float] = (
        dict(stance_block.current_ma.items()) if stance_block is not None else {}
    )
    records = []
    for number in range(1, hardware.channel_count + 1):
        plan = by_channel.get(number)
        role = plan.protocol_role if plan is not None else Role.NONE
        ceiling = plan.ceiling_ma if plan is not None else 0.0
        hold = 0.0
        if plan is not None and role.is_standing:
            hold = min(plan.hold_current_ma or stance.get(plan.role, 0.0), ceiling)
        charge = (
            min(ceiling * plan.pulse_width_us / 1000.0, MAX_CHARGE_UC)
            if plan is not None and ceiling > 0
            else UNUSED_CHARGE_UC
        )
        records.append(
            ChannelSafety(
                channel=number,
                role=role,
                ceiling_ma=ceiling,
                stance_min_ma=limits.min_stance_ma if role.is_quadriceps else 0.0,
                hold_ma=hold,
                max_rise_ma_per_s=limits.max_rise_ma_per_s,
                max_fall_ma_per_s=limits.max_fall_ma_per_s,
                max_rms_ma=hardware.electrical_safety.max_rms_current_ma,
                max_charge_uc=charge,
            )
        )
    safe = hardware.safe_behaviour
    return SafetyConfig(
        channels=tuple(records),
        heartbeat_timeout_ms=hardware.link.heartbeat_timeout_ms,
        grace_ms=safe.grace_ms,
        ramp_down_ms=safe.ramp_down_ms,
        max_swing_ms=round(limits.max_swing_s * 1000),
        min_sit_down_ms=round(limits.min_sit_down_s * 1000),
        min_double_stance_ms=round(limits.min_double_stance_s * 1000),
        swing_window_ms=round(limits.swing_window_s * 1000),
        max_swing_share_pct=limits.max_swing_share_pct,
    )
