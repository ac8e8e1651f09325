"""The message catalog: one DBC (``configs/can/fes.dbc``), compiled with
cantools into ``hal/catalog_table.py`` (hal/catalog_compile.py), used by host
and device alike, over CAN and inside serial frames.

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

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from hal.catalog_spec import MessageCodec, MessageSpec
from hal.configs import CONFIGS_DIR
from hal.e2e import MESSAGE_LENGTH, e2e_crc, seal
from hal.errors import E2ECrcError, FrameLengthError, UnknownMessageError

DEFAULT_DBC = CONFIGS_DIR / "can" / "fes.dbc"
log = logging.getLogger(__name__)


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
    """The message catalog (the CAN database, configs/can/*.dbc): packs and
    unpacks every message's signals by name or frame id (the E2E bytes are
    sealed and checked by ``hal.e2e``). The default DBC comes compiled
    (hal/catalog_table.py) while its hash matches; any other DBC, or an
    edited one, is compiled with cantools here."""

    def __init__(self, dbc_path: Path = DEFAULT_DBC) -> None:
        self.dbc_path = dbc_path
        self._messages = _specs(dbc_path)
        codecs = [MessageCodec(m) for m in self._messages]
        self._by_name = {c.name: c for c in codecs}
        self._by_id = {c.frame_id: c for c in codecs}
        self._signal_names = {
            m.name: [s.name for s in m.signals if s.name not in ("crc", "counter")]
            for m in self._messages
        }

    @property
    def messages(self) -> tuple[MessageSpec, ...]:
        return self._messages

    @property
    def db(self) -> Any:
        """The DBC as cantools reads it, for tools and tests that need
        cantools' own view (the codec never uses it)."""
        import cantools

        return cantools.database.load_file(str(self.dbc_path), strict=True)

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
        return list(self._signal_names[name])

    def choices(self, name: str, signal: str) -> dict[int, str]:
        return dict(self._by_name[name].spec.signal(signal).choices)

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
        values: dict[str, Any] = dict.fromkeys(self._signal_names[name], 0)
        if not values.keys() >= signals.keys():
            unknown = set(signals) - set(values)
            raise ValueError(f"{name}: unknown signal(s) {sorted(unknown)}")
        values.update(signals)
        values["crc"] = 0
        values["counter"] = 0
        try:
            data = message.encode(values, strict=strict)
        except (ValueError, TypeError, OverflowError) as exc:
            raise ValueError(f"{name}: {exc}") from exc
        return message.frame_id, data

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
        signals = message.decode(bytes(data))
        return Decoded(message.name, frame_id, counter, signals, bound)


def _specs(dbc_path: Path) -> tuple[MessageSpec, ...]:
    from hal import catalog_table
    from hal.catalog_compile import compile_dbc, dbc_sha256

    if dbc_sha256(dbc_path) == catalog_table.DBC_SHA256:
        return catalog_table.MESSAGES
    if dbc_path.resolve() == DEFAULT_DBC.resolve():
        # An edited DBC with a stale table: correct, only slower to load.
        log.warning("%s differs from hal/catalog_table.py: compiling it with cantools", dbc_path)
    return compile_dbc(dbc_path)


@lru_cache(maxsize=4)
def load_catalog(dbc_path: Path = DEFAULT_DBC) -> Catalog:
    return Catalog(dbc_path)
