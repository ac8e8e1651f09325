"""What the device's reports say, against docs/protocol.md: the channel a
NACK names, and the current ChannelStatus reports."""

from __future__ import annotations

import pytest

from hal.protocol import NackCode, NackField
from tests.firmware_driver import Driver


@pytest.mark.parametrize(
    ("name", "signals"),
    [
        ("SetChannel", {"current_ma": 0, "pulse_width_us": 300, "frequency_hz": 20}),
        ("SetCeiling", {"ceiling_ma": 100}),
        ("SetSequence", {"offset_us": 0}),
    ],
)
@pytest.mark.parametrize("channel", [0, 7])
def test_a_bad_channel_nack_names_the_channel_the_command_named(
    name: str, signals: dict[str, float], channel: int
) -> None:
    """The page: detail_channel is the channel a SetChannel, SetCeiling or
    SetSequence names, whatever the code (but NOT_CONFIGURED). Channel 7 was
    reported as 0, which reads as "no channel"."""
    d = Driver()
    d.connect_and_arm()
    assert d.cmd(name, channel=channel, **signals) is NackCode.BAD_CHANNEL
    assert (d.last_field, d.last_channel) == (NackField.CHANNEL, channel)
