"""The catalog's messages packed and unpacked with integer bit operations,
laid out from the same DBC that cantools reads: what every frame of a real-
time path costs in Python (cantools spends ~60 us packing one 8-byte frame
and ~25 us unpacking it; this ~5 and ~4, bench/walker_latency.py --trace).

The conversions (scaled to raw, raw to scaled) are cantools' own, called per
signal, so the numbers are its numbers; only the bit layout and the strict
range check are done here, as cantools does them (a value within
``scale * 1e-6`` of a limit passes; a raw value in the signal's value table
skips the range check). Whatever this codec does not cover it declines
(``None``), and the caller uses cantools: a value of another type (a choice
name), a raw value that does not fit its bits, a layout other than
little-endian integers. tests/test_fast_codec.py checks byte for byte
against cantools over every message and every value range."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

MESSAGE_BITS = 64


@dataclass(frozen=True)
class _Field:
    name: str
    start: int
    length: int
    signed: bool
    minimum: float
    maximum: float
    tolerance: float  # cantools' slack at the limits: |scale| * 1e-6
    choices: frozenset[int]
    conversion: Any  # the signal's cantools conversion (scaled <-> raw)

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1


class MessageCodec:
    """One message's signals in and out of its 8 bytes, or ``None`` where
    the caller must use cantools."""

    def __init__(self, fields: tuple[_Field, ...]) -> None:
        self._fields = fields

    def encode(self, values: Mapping[str, Any]) -> bytes | None:
        """Strict encoding of every field from ``values`` (all present)."""
        word = 0
        for f in self._fields:
            value = values[f.name]
            if type(value) is not int and type(value) is not float:
                return None  # a choice name, a bool, a NamedSignalValue: cantools
            raw = f.conversion.numeric_scaled_to_raw(value)
            if type(raw) is not int:
                return None
            if raw not in f.choices and not (
                f.minimum - f.tolerance <= value <= f.maximum + f.tolerance
            ):
                return None  # cantools raises its own EncodeError
            if f.signed:
                if not -(1 << (f.length - 1)) <= raw < 1 << (f.length - 1):
                    return None
                raw &= f.mask
            elif not 0 <= raw <= f.mask:
                return None
            word |= raw << f.start
        return word.to_bytes(8, "little")

    def decode(self, data: bytes) -> dict[str, int | float]:
        """Every field of 8 bytes, scaled as cantools scales it."""
        word = int.from_bytes(data, "little")
        out: dict[str, int | float] = {}
        for f in self._fields:
            raw = (word >> f.start) & f.mask
            if f.signed and raw >> (f.length - 1):
                raw -= 1 << f.length
            out[f.name] = f.conversion.raw_to_scaled(raw, False)
        return out


def codec_for(message: Any) -> MessageCodec | None:
    """The codec of a cantools message, None for a layout it does not cover."""
    if message.length != 8 or message.is_container or message.is_multiplexed():
        return None
    fields = []
    for s in message.signals:
        if (
            s.byte_order != "little_endian"
            or s.is_float
            or s.minimum is None
            or s.maximum is None
            or s.start + s.length > MESSAGE_BITS
        ):
            return None
        fields.append(
            _Field(
                s.name,
                s.start,
                s.length,
                s.is_signed,
                s.minimum,
                s.maximum,
                abs(s.conversion.scale) * 1e-6,
                frozenset(int(k) for k in (s.conversion.choices or {})),
                s.conversion,
            )
        )
    return MessageCodec(tuple(fields))
