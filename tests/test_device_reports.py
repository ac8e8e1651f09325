"""What the device's reports say, against docs/protocol.md: the channel a
NACK names, and the current ChannelStatus reports."""

from __future__ import annotations

import re
from pathlib import Path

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


def test_channel_status_reports_the_delivered_current_not_the_demand() -> None:
    """The page says so (a host written from it waits for the reported
    current to reach its demand): during a rise at 1 200 mA/s every report
    is the output of that moment, below the 150 mA asked for, until it
    reaches it."""
    d = Driver()
    d.connect_and_arm()
    assert d.set(1, 150.0) is NackCode.ACK
    reports: list[tuple[float, float]] = []  # (reported, delivered) mA
    for _ in range(400):
        for tx in d.advance(1000):
            if tx.name == "ChannelStatus" and tx.signals["channel"] == 1:
                reports.append((float(tx.signals["current_ma"]), d.output(1)))
    assert all(reported == pytest.approx(delivered, abs=0.1) for reported, delivered in reports)
    assert any(reported < 150.0 for reported, _ in reports), reports
    assert reports[-1][0] == 150.0
    assert DOC_CHANNEL_STATUS.search(DOC), "the page says what ChannelStatus reports"


DOC = (Path(__file__).resolve().parent.parent / "docs" / "protocol.md").read_text()
DOC_CHANNEL_STATUS = re.compile(
    r"\*\*ChannelStatus reports the delivered current\*\*: its `current_ma` is the\s+channel's"
    r" present output"
)
