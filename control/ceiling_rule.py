"""When a clinician's new ceiling is refused, and why: the rules the device
enforces on its own too (docs/safety.md), checked first on the host so the
refusal says what to do instead. Pure."""

from __future__ import annotations

from collections.abc import Mapping

from hal.hardware_limits import CURRENT_RESOLUTION_MA
from hal.protocol import DeviceState, Role

__all__ = ["ceiling_refusal"]


def ceiling_refusal(
    channel: int,
    ceiling_ma: float,
    *,
    ceilings_ma: Mapping[int, float],
    role_of: Mapping[int, str],
    standing: bool,
    device_state: DeviceState | None,
    min_stance_ma: float,
    commanded_ma: Mapping[int, float],
    reported_ma: Mapping[int, float],
) -> str | None:
    """Why ``ceiling_ma`` may not be ``channel``'s ceiling now (None: it may).
    A raise only while disarmed; while standing, never under a standing
    channel's stance minimum nor under the channel's present output."""
    if channel not in ceilings_ma:
        return "not a channel of this patient"
    if ceiling_ma > ceilings_ma[channel] and device_state is not DeviceState.DISARMED:
        return "ceilings are raised only while disarmed: disarm first"
    is_standing_role = Role.from_label(role_of.get(channel, "none")).is_standing
    floor = min_stance_ma
    if standing and is_standing_role and ceiling_ma < max(floor, CURRENT_RESOLUTION_MA):
        return f"below the stance minimum of {floor:g} mA while standing: sit down first"
    present = max(commanded_ma.get(channel, 0.0), reported_ma.get(channel, 0.0))
    if standing and ceiling_ma < present - CURRENT_RESOLUTION_MA:
        # The device refuses it too (PHASE_RULE, ceiling): a ceiling under the
        # output would cut it at once, past every stored rate.
        return (
            f"channel {channel} is at {present:g} mA while standing: "
            "lower its intensity first, then its ceiling"
        )
    return None
