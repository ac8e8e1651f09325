"""Classic CAN frames through python-can, apart from hal/transport.py so that
a serial session never imports python-can (about 0.2 s of CPU at the loop
process's start-up: bench/startup_cpu.py)."""

from __future__ import annotations

import logging
import threading
import time

import can

from hal.counters import Count, LinkCounters
from hal.deadline import Deadline
from hal.guard_log import GuardLog
from hal.transport import Frame

log = logging.getLogger(__name__)


class CanFrameTransport:
    """Classic CAN frames through any python-can bus."""

    kind = "can"

    def __init__(
        self,
        bus: can.BusABC,
        description: str = "can",
        counters: LinkCounters | None = None,
        bitrate: int = 500_000,
    ) -> None:
        self.bus = bus
        self.description = description
        self.counters = counters or LinkCounters()
        # A frame the bus did not take (its queue full, the adapter gone):
        # counted and logged, rate-limited.
        self._tx_guard = GuardLog(log, "sending on the CAN bus")
        self.bitrate = bitrate
        self._tx_lock = threading.Lock()

    def send(self, frame_id: int, data: bytes) -> None:
        msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
        with self._tx_lock:
            try:
                self.bus.send(msg, timeout=0.05)
            except can.CanError:
                self.counters.bump(Count.TX_DROPPED)
                self._tx_guard.failed(f"frame 0x{frame_id:03X}")
                return
        self.counters.bump(Count.FRAMES_TX)

    def recv(self, timeout_s: float) -> Frame | None:
        deadline = Deadline(timeout_s)
        while True:
            remaining = deadline.remaining_s()
            try:
                msg = self.bus.recv(timeout=remaining)
            except can.CanError:
                # The adapter went away (unplugged USB, device process gone):
                # count it and report silence; heartbeat loss handles the rest.
                self.counters.bump(Count.RX_ERRORS)
                time.sleep(min(remaining, 0.01))
                return None
            except ValueError:
                # A garbled adapter line (python-can's slcan parses it with
                # int()): noise on the serial side of the adapter, one frame lost.
                self.counters.bump(Count.ADAPTER_GARBAGE)
                continue
            if msg is None:
                return None
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
                self.counters.bump(Count.CAN_REJECTED_FRAMES)
                continue
            return int(msg.arbitration_id), bytes(msg.data)

    def wire_bits(self, payload_len: int) -> int:
        # Classic base frame: 47 overhead bits + data, plus worst-case stuffing.
        bits = 47 + 8 * payload_len
        return bits + (34 + 8 * payload_len - 1) // 4

    def close(self) -> None:
        try:
            self.bus.shutdown()
        except (can.CanError, OSError):
            # Closing an adapter that already vanished: nothing left to release.
            self.counters.bump(Count.CLOSE_ERRORS)
