"""Frame transports: move (frame_id, 8-byte data) between two ends and drop
whatever fails the transport's own integrity check. Message-level checks (E2E
CRC, counters) happen above, identically for every transport."""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any, Protocol

from hal.counters import Count, LinkCounters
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

    kind = "serial"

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


def describe(obj: Any) -> str:
    return str(getattr(obj, "description", type(obj).__name__))
