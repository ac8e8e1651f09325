"""The message catalog: one DBC (``configs/can/fes.dbc``) read with cantools,
used by host and device alike, over CAN and inside serial frames.

Every message is 8 bytes: byte 0 is a CRC-8/AUTOSAR over the 16-bit data ID
(the frame id), bytes 1..7 and, for a message bound to a session, an implicit
session and freshness extension (``hal.e2e``); byte 1 the freshness low byte.
That is the AUTOSAR E2E idea (CRC + counter + data ID) applied to every
message, not just some: cheaper to reason about than a list of exceptions.

``pack``/``unpack`` move signals in and out of the 8 bytes and leave the
protection to ``hal.e2e``; ``encode``/``decode`` are the session-less shortcut
(seal and check with no extension).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import cantools

from hal.configs import CONFIGS_DIR
from hal.e2e import MESSAGE_LENGTH, e2e_crc, seal
from hal.errors import E2ECrcError, FrameLengthError, SignalDecodeError, UnknownMessageError

DEFAULT_DBC = CONFIGS_DIR / "can" / "fes.dbc"


@dataclass(frozen=True, slots=True)
class Decoded:
    """A message that passed its end-to-end check. ``counter`` is its
    freshness (32-bit for a session-bound message, else the 8-bit alive
    counter); ``bound`` says whether it verified against a session."""

    name: str
    frame_id: int
    counter: int
    signals: Mapping[str, float | int]
    bound: bool = False


class Catalog:
    """The message catalog (the CAN database, configs/can/*.dbc) loaded with
    cantools: packs and unpacks every message's signals by name or frame id
    (the E2E bytes are sealed and checked by ``hal.e2e``)."""

    def __init__(self, dbc_path: Path = DEFAULT_DBC) -> None:
        db = cantools.database.load_file(str(dbc_path), strict=True)
        if not isinstance(db, cantools.database.can.Database):
            raise TypeError(f"{dbc_path} is not a CAN database")
        self.db = db
        self._by_name = {m.name: m for m in self.db.messages}
        self._by_id = {m.frame_id: m for m in self.db.messages}
        # Decimal places per scaled signal, so 200.1 mA decodes as 200.1, not
        # 200.10000000000002, and equality tests mean what they say.
        self._decimals: dict[str, dict[str, int]] = {
            m.name: {
                s.name: max(0, -math.floor(math.log10(s.scale))) for s in m.signals if s.scale != 1
            }
            for m in self.db.messages
        }

    @property
    def names(self) -> list[str]:
        return list(self._by_name)

    def frame_id(self, name: str) -> int:
        return int(self._by_name[name].frame_id)

    def name_of(self, frame_id: int) -> str:
        try:
            return str(self._by_id[frame_id].name)
        except KeyError:
            raise UnknownMessageError(f"unknown frame id 0x{frame_id:03X}") from None

    def signal_names(self, name: str) -> list[str]:
        return [s.name for s in self._by_name[name].signals if s.name not in ("crc", "counter")]

    def choices(self, name: str, signal: str) -> dict[int, str]:
        sig = self._by_name[name].get_signal_by_name(signal)
        return {int(k): str(v) for k, v in (sig.choices or {}).items()}

    def is_known(self, frame_id: int) -> bool:
        return frame_id in self._by_id

    def encode(
        self, name: str, signals: Mapping[str, float | int], counter: int
    ) -> tuple[int, bytes]:
        """Pack and seal session-less with ``counter`` as the alive counter."""
        frame_id, data = self.pack(name, signals)
        return frame_id, seal(frame_id, data, counter)

    def pack(
        self, name: str, signals: Mapping[str, float | int], strict: bool = True
    ) -> tuple[int, bytes]:
        """Encode strictly (a value outside a signal's range raises ValueError
        naming it); bytes 0 and 1 are left 0 for ``hal.e2e.seal``. ``strict``
        False only checks that a value fits its bits: for benches and tests
        that show the device refusing what a host must never send."""
        message = self._by_name.get(name)
        if message is None:
            raise UnknownMessageError(f"unknown message {name!r}")
        values: dict[str, Any] = dict.fromkeys(self.signal_names(name), 0)
        unknown = set(signals) - set(values)
        if unknown:
            raise ValueError(f"{name}: unknown signal(s) {sorted(unknown)}")
        values.update(signals)
        values["crc"] = 0
        values["counter"] = 0
        try:
            data = message.encode(values, strict=strict, scaling=True)
        except (cantools.database.EncodeError, ValueError, TypeError, OverflowError) as exc:
            raise ValueError(f"{name}: {exc}") from exc
        return int(message.frame_id), bytes(data)

    def decode(self, frame_id: int, data: bytes | bytearray) -> Decoded:
        """Check session-less, then unpack."""
        message = self._by_id.get(frame_id)
        if message is None:
            raise UnknownMessageError(f"unknown frame id 0x{frame_id:03X}")
        if len(data) != MESSAGE_LENGTH:
            raise FrameLengthError(f"{message.name}: {len(data)} bytes, expected {MESSAGE_LENGTH}")
        if data[0] != e2e_crc(frame_id, data):
            raise E2ECrcError(f"{message.name}: end-to-end CRC mismatch")
        return self.unpack(frame_id, data, data[1])

    def unpack(
        self, frame_id: int, data: bytes | bytearray, counter: int, bound: bool = False
    ) -> Decoded:
        """Signals of a frame whose protection the caller has checked."""
        message = self._by_id.get(frame_id)
        if message is None:
            raise UnknownMessageError(f"unknown frame id 0x{frame_id:03X}")
        if len(data) != MESSAGE_LENGTH:
            raise FrameLengthError(f"{message.name}: {len(data)} bytes, expected {MESSAGE_LENGTH}")
        try:
            raw: dict[str, Any] = message.decode(bytes(data), decode_choices=False, scaling=True)  # type: ignore[assignment]
        except Exception as exc:  # cantools raises several types for bad payloads
            raise SignalDecodeError(f"{message.name}: {exc}") from exc
        decimals = self._decimals[message.name]
        signals: dict[str, float | int] = {}
        for key, value in raw.items():
            if key in ("crc", "counter"):
                continue
            places = decimals.get(key)
            signals[key] = round(float(value), places) if places is not None else int(value)
        return Decoded(str(message.name), int(frame_id), int(counter), signals, bound)


@lru_cache(maxsize=4)
def load_catalog(dbc_path: Path = DEFAULT_DBC) -> Catalog:
    return Catalog(dbc_path)
