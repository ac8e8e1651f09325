"""A clinician's new ceiling (control.ceiling_rule): each refusal and its
reason, and what passes."""

from __future__ import annotations

from typing import Any

import pytest

from control.ceiling_rule import ceiling_refusal
from hal.protocol import DeviceState

BASE: dict[str, Any] = {
    "ceilings_ma": {1: 100.0, 3: 60.0},
    "role_of": {1: "quad_l", 3: "peroneal_l"},
    "standing": True,
    "device_state": DeviceState.ARMED,
    "min_stance_ma": 60.0,
    "commanded_ma": {1: 80.0, 3: 0.0},
    "reported_ma": {1: 75.0},
}


@pytest.mark.parametrize(
    ("channel", "ceiling_ma", "changes", "why"),
    [
        (9, 50.0, {}, "not a channel of this patient"),
        (1, 120.0, {}, "ceilings are raised only while disarmed: disarm first"),
        (1, 120.0, {"device_state": None}, "ceilings are raised only while disarmed"),
        (1, 120.0, {"device_state": DeviceState.DISARMED, "standing": False}, None),
        (1, 50.0, {}, "below the stance minimum of 60 mA while standing: sit down first"),
        (1, 70.0, {}, "channel 1 is at 80 mA while standing: lower its intensity first"),
        (1, 70.0, {"commanded_ma": {1: 60.0}, "reported_ma": {1: 79.0}}, "channel 1 is at 79 mA"),
        (1, 79.95, {}, None),  # within the current resolution of the output
        (1, 50.0, {"standing": False}, None),
        (3, 10.0, {}, None),  # a peroneal channel at 0 mA has no stance minimum
    ],
)
def test_ceiling_refusal(
    channel: int, ceiling_ma: float, changes: dict[str, Any], why: str | None
) -> None:
    said = ceiling_refusal(channel, ceiling_ma, **(BASE | changes))
    if why is None:
        assert said is None
    else:
        assert said is not None and said.startswith(why)
