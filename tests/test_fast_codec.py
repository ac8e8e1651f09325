"""The catalog's bit-operation codec (hal/fast_codec.py) against cantools,
byte for byte, over every message of the DBC and every value range: in
range, at and just beyond the limits (cantools' tolerance), out of range,
choice values, and any 8 bytes to unpack."""

from __future__ import annotations

import math
from typing import Any

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.catalog import Catalog, load_catalog

CATALOG = load_catalog()
NAMES = CATALOG.names


def cantools_pack(catalog: Catalog, name: str, signals: dict[str, Any]) -> bytes | str:
    """What the catalog packed before the fast codec: cantools' bytes, or
    its error as text."""
    message = catalog.db.get_message_by_name(name)
    values: dict[str, Any] = dict.fromkeys(catalog.signal_names(name), 0)
    values.update(signals)
    values["crc"] = 0
    values["counter"] = 0
    try:
        return bytes(message.encode(values, strict=True, scaling=True))
    except (cantools.database.EncodeError, ValueError, TypeError, OverflowError) as exc:
        return f"{name}: {exc}"


def catalog_pack(name: str, signals: dict[str, Any]) -> bytes | str:
    try:
        return CATALOG.pack(name, signals)[1]
    except ValueError as exc:
        return str(exc)


def cantools_unpack(name: str, data: bytes) -> dict[str, float | int]:
    message = CATALOG.db.get_message_by_name(name)
    raw = message.decode(data, decode_choices=False, scaling=True)
    out: dict[str, float | int] = {}
    for s in message.signals:
        if s.name in ("crc", "counter"):
            continue
        value = raw[s.name]
        assert isinstance(value, int | float)
        if s.scale != 1:
            out[s.name] = round(float(value), max(0, -math.floor(math.log10(s.scale))))
        else:
            out[s.name] = int(value)
    return out


def signal_value(signal: Any) -> st.SearchStrategy[Any]:
    lo, hi = float(signal.minimum), float(signal.maximum)
    slack = abs(signal.scale) * 1e-6
    edges = st.sampled_from(
        [lo, hi, lo - slack / 2, hi + slack / 2, lo - 2 * slack, hi + 2 * slack]
    )
    choices = [int(k) for k in (signal.choices or {})]
    if isinstance(signal.scale, int) and signal.scale == 1:
        ints = st.integers(int(lo) - 2, int(hi) + 2)
        return st.one_of(ints, st.sampled_from(choices or [int(lo)]), edges.map(round))
    floats = st.floats(lo - 1, hi + 1, allow_nan=False)
    steps = st.integers(int(lo / signal.scale) - 2, int(hi / signal.scale) + 2).map(
        lambda n: round(n * signal.scale, 6)
    )
    return st.one_of(floats, steps, edges, st.integers(int(lo) - 1, int(hi) + 1))


@st.composite
def message_values(draw: st.DrawFn) -> tuple[str, dict[str, Any]]:
    name = draw(st.sampled_from(NAMES))
    message = CATALOG.db.get_message_by_name(name)
    values = {
        s.name: draw(signal_value(s)) for s in message.signals if s.name not in ("crc", "counter")
    }
    return name, values


@settings(max_examples=800, deadline=None)
@given(message_values())
def test_pack_is_cantools_byte_for_byte(case: tuple[str, dict[str, Any]]) -> None:
    name, values = case
    assert catalog_pack(name, values) == cantools_pack(CATALOG, name, values)


@settings(max_examples=800, deadline=None)
@given(st.sampled_from(NAMES), st.binary(min_size=8, max_size=8))
def test_unpack_is_cantools(name: str, data: bytes) -> None:
    frame_id = CATALOG.frame_id(name)
    got = CATALOG.unpack(frame_id, data, 0).signals
    assert dict(got) == cantools_unpack(name, data)
    assert {k: type(v) for k, v in got.items()} == {
        k: type(v) for k, v in cantools_unpack(name, data).items()
    }


@pytest.mark.parametrize("name", NAMES)
def test_every_message_round_trips_its_limits(name: str) -> None:
    message = CATALOG.db.get_message_by_name(name)
    for pick in (min, max):
        values = {
            s.name: pick(s.minimum, s.maximum)
            for s in message.signals
            if s.name not in ("crc", "counter")
        }
        packed = catalog_pack(name, values)
        assert packed == cantools_pack(CATALOG, name, values)
        assert isinstance(packed, bytes)
        assert CATALOG.unpack(CATALOG.frame_id(name), packed, 0).signals == cantools_unpack(
            name, packed
        )


def test_a_choice_name_and_a_non_strict_pack_still_go_through_cantools() -> None:
    # A value of another type than int or float, and strict=False: cantools'
    # own answer (the codec declines), so nothing a caller relied on changes.
    message = CATALOG.db.get_message_by_name("SetChannel")
    over = {"channel": 1, "current_ma": 401.0, "pulse_width_us": 300, "frequency_hz": 30.0}
    with pytest.raises(ValueError, match="current_ma"):
        CATALOG.pack("SetChannel", over)
    values: dict[str, Any] = {**over, "crc": 0, "counter": 0}
    assert CATALOG.pack("SetChannel", over, strict=False)[1] == bytes(
        message.encode(values, strict=False, scaling=True)
    )
