"""Frame transports: move (frame_id, 8-byte data) between two ends and drop
whatever fails the transport's own integrity check. Message-level checks (E2E
CRC, counters) happen above, identically for every transport."""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Any, Protocol

import can

from hal.counters import Count, LinkCounters
from hal.deadline import Deadline
from hal.framing import FrameDecoder, FrameReceiver, encode_frame
from hal.streams import ByteStream

Frame = tuple[int, bytes]


class FrameTransport(Protocol):
    counters: LinkCounters
    description: str

    def send(self, frame_id: int, data: bytes) -> None: ...

    def recv(self, timeout_s: float) -> Frame | None: ...

    def wire_bits(self, payload_len: int) -> int:
        """Bits on the wire for one frame, for the latency floor."""
        ...

    def close(self) -> None: ...


# The bounded receiver (hal.framing.FrameReceiver: it returns by its deadline
# however fast bytes come); the old name kept for importers.
StreamReceiver = FrameReceiver


class SerialFrameTransport:
    """Frames over a pyserial port (any ``serial_for_url`` URL) or a ByteStream."""

    def __init__(
        self, stream: ByteStream, description: str = "serial", counters: LinkCounters | None = None
    ) -> None:
        self.stream = stream
        self.description = description
        self.counters = counters or LinkCounters()
        self._decoder = FrameDecoder(self.counters)
        self.receiver = FrameReceiver(stream, self._decoder.feed)
        self._tx_lock = threading.Lock()

    def send(self, frame_id: int, data: bytes) -> None:
        wire = encode_frame(frame_id, data)
        with self._tx_lock:
            written = self.stream.write(wire)
        if written is not None and written < len(wire):
            self.counters.bump(Count.TX_DROPPED)
        else:
            self.counters.bump(Count.FRAMES_TX)

    def send_frames(self, frames: Sequence[Frame]) -> None:
        """Several frames in one write: a frame and the DeviceAuthenticator
        after it reach the reader together, so a host that holds the frame
        for its tag reads both in one wake-up instead of waiting on the
        line's flush a second time. The bytes are those of one ``send``
        after another; a short write drops the frames it did not finish."""
        wires = [encode_frame(frame_id, data) for frame_id, data in frames]
        blob = b"".join(wires)
        with self._tx_lock:
            written = self.stream.write(blob)
        if written is None:
            written = len(blob)
        end = 0
        for wire in wires:
            end += len(wire)
            self.counters.bump(Count.FRAMES_TX if end <= written else Count.TX_DROPPED)

    def recv(self, timeout_s: float) -> Frame | None:
        return self.receiver.recv(timeout_s)

    def wire_bits(self, payload_len: int) -> int:
        # 8N1: 10 bits per byte; frame = 2 delimiters + COBS overhead + body.
        return 10 * (2 + 1 + 2 + 1 + payload_len + 4)

    def close(self) -> None:
        self.stream.close()


class CanFrameTransport:
    """Classic CAN frames through any python-can bus."""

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
        self.bitrate = bitrate
        self._tx_lock = threading.Lock()

    def send(self, frame_id: int, data: bytes) -> None:
        msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
        with self._tx_lock:
            try:
                self.bus.send(msg, timeout=0.05)
            except can.CanError:
                self.counters.bump(Count.TX_DROPPED)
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


def describe(obj: Any) -> str:
    return str(getattr(obj, "description", type(obj).__name__))
