"""The safety configuration image, store region 0 (docs/protocol.md, "The safety configuration").

Version 2, little-endian: an 18-byte device header, then one 16-byte record
per channel. Values are kept in the page's wire units (0.1 mA, mA/s,
0.01 mA, 0.01 uC) so the image is exactly what the caller wrote.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from tests.doc_peer.catalog import Role
from tests.doc_peer.codec import crc32c

FORMAT_VERSION = 2
HEADER = struct.Struct("<BBHHHHHHHBB")
RECORD = struct.Struct("<BBHHHHHHH")
CHUNK_BYTES = 4


@dataclass(frozen=True)
class ChannelRecord:
    channel: int
    role: Role | int  # an int: an image may carry a role the page does not define
    ceiling_dma: int
    stance_min_dma: int
    hold_dma: int
    max_rise_ma_per_s: int
    max_fall_ma_per_s: int
    max_rms_cma: int
    max_charge_cuc: int

    def pack(self) -> bytes:
        return RECORD.pack(
            self.channel,
            int(self.role),
            self.ceiling_dma,
            self.stance_min_dma,
            self.hold_dma,
            self.max_rise_ma_per_s,
            self.max_fall_ma_per_s,
            self.max_rms_cma,
            self.max_charge_cuc,
        )


@dataclass(frozen=True)
class SafetyConfig:
    heartbeat_timeout_ms: int
    grace_ms: int
    ramp_down_ms: int
    max_swing_ms: int
    min_sit_down_ms: int
    channels: tuple[ChannelRecord, ...]
    min_double_stance_ms: int = 200
    swing_window_ms: int = 10_000
    max_swing_share_pct: int = 60
    format_version: int = FORMAT_VERSION

    def image(self) -> bytes:
        header = HEADER.pack(
            self.format_version,
            len(self.channels),
            self.heartbeat_timeout_ms,
            self.grace_ms,
            self.ramp_down_ms,
            self.max_swing_ms,
            self.min_sit_down_ms,
            self.min_double_stance_ms,
            self.swing_window_ms,
            self.max_swing_share_pct,
            0,
        )
        return header + b"".join(record.pack() for record in self.channels)

    def crc(self) -> int:
        return crc32c(self.image())

    def record(self, channel: int) -> ChannelRecord:
        for record in self.channels:
            if record.channel == channel:
                return record
        raise KeyError(f"no record for channel {channel}")


def chunks(image: bytes) -> list[int]:
    """StoreWrite `data` values: bytes 4k..4k+3 as a little-endian u32, zero-padded."""
    padded = image + bytes(-len(image) % CHUNK_BYTES)
    return [
        int.from_bytes(padded[offset : offset + CHUNK_BYTES], "little")
        for offset in range(0, len(padded), CHUNK_BYTES)
    ]
