"""Serial framing: how one catalog message travels over a byte stream.

Wire format of one frame::

    0x00 | COBS( frame_id:u16le | length:u8 | data[length] | crc32c:u32le ) | 0x00

The CRC-32C covers frame_id, length and data. The leading delimiter means that
line noise before a frame ends up in its own (rejected) chunk instead of
spoiling the frame after it. Empty chunks between delimiters are idle fill.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator

from hal.cobs import CobsError, cobs_decode, cobs_encode
from hal.counters import LinkCounters
from hal.crc import crc32c
from hal.errors import (
    CobsFrameError,
    FrameCrcError,
    FrameError,
    FrameLengthError,
    OversizeFrameError,
)

MAX_PAYLOAD = 8
_HEADER = struct.Struct("<HB")
_CRC = struct.Struct("<I")
MIN_BODY = _HEADER.size + _CRC.size
MAX_BODY = MIN_BODY + MAX_PAYLOAD
# COBS adds one byte per 254; bodies here are far shorter than that.
MAX_ENCODED = MAX_BODY + 1
MAX_WIRE_BYTES = MAX_ENCODED + 2


def encode_frame(frame_id: int, data: bytes) -> bytes:
    if not 0 <= frame_id <= 0xFFFF:
        raise ValueError(f"frame id {frame_id} does not fit 16 bits")
    if len(data) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(data)} bytes exceeds {MAX_PAYLOAD}")
    body = _HEADER.pack(frame_id, len(data)) + data
    body += _CRC.pack(crc32c(body))
    return b"\x00" + cobs_encode(body) + b"\x00"


def decode_body(encoded: bytes) -> tuple[int, bytes]:
    """One chunk between delimiters -> (frame_id, data), or a FrameError."""
    if len(encoded) > MAX_ENCODED:
        raise OversizeFrameError(f"{len(encoded)}-byte chunk exceeds {MAX_ENCODED}")
    try:
        body = cobs_decode(encoded)
    except CobsError as exc:
        raise CobsFrameError(str(exc)) from exc
    if len(body) < MIN_BODY:
        raise FrameLengthError(f"{len(body)}-byte frame is shorter than {MIN_BODY}")
    frame_id, length = _HEADER.unpack_from(body)
    if length != len(body) - MIN_BODY:
        raise FrameLengthError(f"length field {length} but {len(body) - MIN_BODY} data bytes")
    (crc,) = _CRC.unpack_from(body, len(body) - _CRC.size)
    if crc != crc32c(body[: -_CRC.size]):
        raise FrameCrcError("frame CRC-32C mismatch")
    return frame_id, body[_HEADER.size : _HEADER.size + length]


class FrameDecoder:
    """Streaming decoder: feed any bytes, get back the frames that passed.

    Memory is bounded: a run of bytes with no delimiter is cut at MAX_ENCODED
    and discarded until the next delimiter (counted once as oversize)."""

    def __init__(self, counters: LinkCounters) -> None:
        self.counters = counters
        self._buf = bytearray()
        self._discarding = False

    def feed(self, chunk: bytes) -> Iterator[tuple[int, bytes]]:
        for byte in chunk:
            if byte != 0:
                if self._discarding:
                    self.counters.bump("garbage_bytes")
                    continue
                self._buf.append(byte)
                if len(self._buf) > MAX_ENCODED:
                    self.counters.bump(OversizeFrameError.kind)
                    self.counters.bump("garbage_bytes", len(self._buf))
                    self._buf.clear()
                    self._discarding = True
                continue
            if self._discarding:
                self._discarding = False
                continue
            if not self._buf:
                continue
            encoded = bytes(self._buf)
            self._buf.clear()
            try:
                yield decode_body(encoded)
            except FrameError as exc:
                self.counters.bump(exc.kind)
                self.counters.bump("garbage_bytes", len(encoded))
