"""The message catalog as plain data, and the codec that packs and unpacks it.

The DBC (configs/can/fes.dbc) is the catalog's one source; cantools reads it
(hal/catalog_compile.py) into these specs, which ``hal/catalog_table.py``
holds as generated Python, the way ``cantools generate_c_source`` gives a
firmware its codec. So the host and the device run no DBC parser and import
no cantools at start-up (about 0.35 s of CPU, a third of the loop process's
start: bench/startup_cpu.py), and a frame packs in a few integer operations
instead of cantools' generic path (the device's sealing was 5.8 s of a 57 s
evaluation profile). ``tests/test_catalog_codec.py`` holds the codec to
cantools' own encode and decode for every message, in range and out.

Only what the catalog uses is supported, and the compiler refuses the rest:
little-endian integer signals, linear scaling, value tables, 8-byte
messages, no multiplexing."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from hal.errors import HalError


class SignalRangeError(HalError, ValueError):
    """A value a signal cannot carry (its DBC range, or its bits)."""


@dataclass(frozen=True, slots=True)
class SignalSpec:
    name: str
    start_bit: int  # the least significant bit (Intel byte order)
    length_bits: int
    signed: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None
    choices: tuple[tuple[int, str], ...] = ()

    @property
    def integer_conversion(self) -> bool:
        # cantools keeps an integer scale and offset exact (its
        # LinearIntegerConversion); the codec divides the same way.
        return float(self.scale).is_integer() and float(self.offset).is_integer()

    @property
    def raw_bounds(self) -> tuple[int, int]:
        if self.signed:
            return -(1 << (self.length_bits - 1)), (1 << (self.length_bits - 1)) - 1
        return 0, (1 << self.length_bits) - 1

    @property
    def decimals(self) -> int | None:
        """Decimal places of a scaled value (200.1 mA decodes as 200.1, not
        200.10000000000002); None for a signal that is an integer."""
        if self.scale == 1:
            return None
        return max(0, -math.floor(math.log10(self.scale)))

    def to_raw(self, value: float) -> int:
        if self.integer_conversion:
            scale, offset = int(self.scale), int(self.offset)
            shifted = value - offset
            quotient, remainder = divmod(shifted, scale)
            return round(quotient if remainder == 0 else shifted / scale)
        return round((value - self.offset) / self.scale)

    def check_range(self, message: str, value: float, raw: int) -> None:
        """cantools' strict check: a raw value in the value table passes; else
        the physical value within the DBC's minimum and maximum."""
        if self.choices and any(raw == number for number, _ in self.choices):
            return
        slack = abs(self.scale) * 1e-6
        if self.minimum is not None and value < self.minimum - slack:
            raise SignalRangeError(
                f'Expected signal "{self.name}" value greater than or equal to '
                f'{self.minimum} in message "{message}", but got {value}.'
            )
        if self.maximum is not None and value > self.maximum + slack:
            raise SignalRangeError(
                f'Expected signal "{self.name}" value smaller than or equal to '
                f'{self.maximum} in message "{message}", but got {value}.'
            )


@dataclass(frozen=True, slots=True)
class MessageSpec:
    name: str
    frame_id: int
    length_bytes: int
    signals: tuple[SignalSpec, ...]

    def signal(self, name: str) -> SignalSpec:
        for sig in self.signals:
            if sig.name == name:
                return sig
        raise KeyError(f"{self.name} has no signal {name!r}")


class MessageCodec:
    """One message's pack and unpack, planned once from its spec: every frame
    on the link goes through here, so the per-signal work is a shift, a mask
    and, for a scaled signal, a multiply."""

    def __init__(self, spec: MessageSpec) -> None:
        self.spec = spec
        self.name = spec.name
        self.frame_id = spec.frame_id
        self._length = spec.length_bytes
        # Per signal, planned once: whether its value is its raw value, the
        # physical range that passes the strict check without a look at the
        # value table (cantools' slack of a millionth of the scale), the raw
        # range its bits hold, its mask and place in the word.
        self._pack_plan = tuple(
            (
                s,
                s.name,
                s.scale == 1 and s.offset == 0,
                -math.inf if s.minimum is None else s.minimum - abs(s.scale) * 1e-6,
                math.inf if s.maximum is None else s.maximum + abs(s.scale) * 1e-6,
                *s.raw_bounds,
                (1 << s.length_bits) - 1,
                s.start_bit,
            )
            for s in spec.signals
        )
        self._unpack_plan = tuple(
            (
                s.name,
                s.start_bit,
                (1 << s.length_bits) - 1,
                (1 << (s.length_bits - 1)) if s.signed else 0,
                s.scale,
                s.offset,
                s.decimals,
            )
            for s in spec.signals
            if s.name not in ("crc", "counter")
        )

    def encode(self, values: Mapping[str, float | int], strict: bool) -> bytes:
        """Every signal's value in ``values`` (the caller fills them all).
        ``strict``: each within its DBC range, as cantools' strict encode;
        always: each raw value within its bits."""
        word = 0
        for sig, name, identity, low, high, lo, hi, mask, start in self._pack_plan:
            value = values[name]
            if type(value) is int and identity:
                raw = value  # most signals: an integer as it is
            elif isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f'signal "{name}": {value!r} is not a number')
            else:
                raw = sig.to_raw(value)
            if strict and not low <= value <= high:
                # Outside the plain range (or NaN): the full check, which
                # passes a value-table entry and raises naming the signal.
                sig.check_range(self.name, value, raw)
            if not lo <= raw <= hi:
                raise SignalRangeError(
                    f'signal "{name}" in message "{self.name}": raw value {raw} '
                    f"does not fit {sig.length_bits} bits"
                )
            word |= (raw & mask) << start
        return word.to_bytes(self._length, "little")

    def decode(self, data: bytes) -> dict[str, float | int]:
        """Every signal but the E2E bytes (crc, counter), scaled and rounded
        to the signal's decimals."""
        word = int.from_bytes(data, "little")
        out: dict[str, float | int] = {}
        for name, start, mask, sign_bit, scale, offset, places in self._unpack_plan:
            raw = (word >> start) & mask
            if raw & sign_bit:
                raw -= sign_bit << 1
            if places is None:
                out[name] = raw if offset == 0 else int(raw * scale + offset)
            else:
                out[name] = round(raw * scale + offset, places)
        return out
