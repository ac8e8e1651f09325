"""A frame the host (or a CAN bus) cannot put on the line (a port gone, a write that timed
out behind a device that stopped reading) is a lost frame: counted, logged
(rate-limited, hal/guard_log.py), never an exception mid-exchange."""

from __future__ import annotations

import logging

import pytest

from hal.counters import Count, LinkCounters
from hal.link_sender import FrameSender


class _Stuck:
    description = "serial:/dev/pts/9"

    def __init__(self) -> None:
        self.counters = LinkCounters()

    def send(self, frame_id: int, data: bytes) -> None:
        raise OSError("Write timeout")

    def send_frames(self, frames: list[tuple[int, bytes]]) -> None:
        raise OSError("Write timeout")


def test_a_frame_that_cannot_be_sent_is_counted_and_logged(
    caplog: pytest.LogCaptureFixture,
) -> None:
    line = _Stuck()
    sender = FrameSender(line, line.counters)  # type: ignore[arg-type]
    with caplog.at_level(logging.WARNING, logger="hal.link_sender"):
        sender.send((0x100, bytes(8)))
        sender.send_all([(0x101, bytes(8)), (0x0F4, bytes(8))])
        for _ in range(50):
            sender.send((0x102, bytes(8)))
    assert line.counters[Count.TX_ERRORS.value] == 52
    logged = [r for r in caplog.records if r.name == "hal.link_sender"]
    assert logged, "a lost frame only counted, never logged"
    assert "sending to serial:/dev/pts/9 failed (frame 0x100)" in logged[0].getMessage()
    assert len(logged) == 1, "rate-limited: one line, not one per frame"


class _FullBus:
    def send(self, msg: object, timeout: float | None = None) -> None:
        import can

        raise can.CanOperationError("Transmit buffer full")


def test_a_frame_the_can_bus_refuses_is_counted_and_logged(
    caplog: pytest.LogCaptureFixture,
) -> None:
    from hal.can_transport import CanFrameTransport

    transport = CanFrameTransport(_FullBus(), description="can:virtual")  # type: ignore[arg-type]
    with caplog.at_level(logging.WARNING, logger="hal.can_transport"):
        for _ in range(20):
            transport.send(0x101, bytes(8))
    assert transport.counters[Count.TX_DROPPED.value] == 20
    logged = [r for r in caplog.records if r.name == "hal.can_transport"]
    assert len(logged) == 1 and "frame 0x101" in logged[0].getMessage()
