"""The virtual stimulator's non-volatile store: what a real device keeps in
flash across power cycles (its safety configuration, later its programmes).

A file (or memory, for an embedded device), written whole and atomically
(temporary file, fsync, rename), so a power cut leaves the old content or the
new, never half of each. Layout, little endian::

    b"FESNV" | format u8 (1) | region count u8 | records | crc32c u32 over all before it
    record: region u8 | length u32 | bytes

A file whose magic, format or CRC is wrong reads as CORRUPT: the device then
refuses to arm and says so, instead of guessing what the clinician stored."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from hal.atomic_file import write_atomic
from hal.crc import crc32c

MAGIC = b"FESNV"
FORMAT = 1
_RECORD = struct.Struct("<BI")


class StoreHealth(Enum):
    EMPTY = "empty"
    OK = "ok"
    CORRUPT = "corrupt"


@dataclass
class MemoryStore:
    """Regions kept in memory: an embedded device that forgets at exit."""

    regions: dict[int, bytes] = field(default_factory=dict)
    health: StoreHealth = StoreHealth.EMPTY
    why: str = ""

    def read(self, region: int) -> bytes | None:
        return self.regions.get(region)

    def write(self, region: int, data: bytes) -> None:
        self.regions[region] = bytes(data)
        self.health, self.why = StoreHealth.OK, ""
        self._persist()

    def _persist(self) -> None:
        """Nothing to keep beyond this process."""


def encode_store(regions: dict[int, bytes]) -> bytes:
    body = bytearray(MAGIC + bytes([FORMAT, len(regions)]))
    for region in sorted(regions):
        body += _RECORD.pack(region, len(regions[region])) + regions[region]
    return bytes(body) + crc32c(body).to_bytes(4, "little")


def decode_store(raw: bytes) -> dict[int, bytes]:
    """Regions of a store file; ValueError naming the fault if it is corrupt."""
    head = len(MAGIC) + 2
    if len(raw) < head + 4 or raw[: len(MAGIC)] != MAGIC:
        raise ValueError("not a store file (bad magic or too short)")
    if raw[len(MAGIC)] != FORMAT:
        raise ValueError(f"store format {raw[len(MAGIC)]}, this device reads {FORMAT}")
    if crc32c(raw[:-4]) != int.from_bytes(raw[-4:], "little"):
        raise ValueError("store CRC mismatch")
    count, offset, regions = raw[len(MAGIC) + 1], head, {}
    for _ in range(count):
        if offset + _RECORD.size > len(raw) - 4:
            raise ValueError("store truncated")
        region, length = _RECORD.unpack_from(raw, offset)
        offset += _RECORD.size
        if offset + length > len(raw) - 4:
            raise ValueError("store truncated")
        regions[region] = raw[offset : offset + length]
        offset += length
    return regions


class FileStore(MemoryStore):
    """Regions in a file that survives the process (a power cycle)."""

    def __init__(self, path: str | Path) -> None:
        super().__init__()
        self.path = Path(path)
        if not self.path.exists():
            return
        try:
            self.regions = decode_store(self.path.read_bytes())
            self.health = StoreHealth.OK
        except (OSError, ValueError) as exc:
            self.health, self.why = StoreHealth.CORRUPT, f"{self.path}: {exc}"

    def _persist(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(self.path, encode_store(self.regions))
