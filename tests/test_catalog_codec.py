"""The compiled catalog (hal/catalog_table.py, hal/catalog_spec.py) against
the DBC as cantools reads it: the table is the DBC's, and every message packs
and unpacks exactly as cantools' own encode and decode, in range and out, so
replacing cantools' run-time path changed no byte on the wire."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal import catalog_table
from hal.catalog import DEFAULT_DBC, Catalog, load_catalog
from hal.catalog_compile import TABLE_PATH, compile_dbc, dbc_sha256, render
from hal.catalog_spec import MessageCodec

DB: Any = cantools.database.load_file(str(DEFAULT_DBC), strict=True)
CATALOG = load_catalog()
NAMES = sorted(CATALOG.names)


def test_the_table_is_the_dbc_compiled() -> None:
    assert TABLE_PATH.read_text() == render(compile_dbc(DEFAULT_DBC), dbc_sha256(DEFAULT_DBC)), (
        "hal/catalog_table.py is stale: run python -m hal.catalog_compile"
    )
    assert CATALOG.messages is catalog_table.MESSAGES


def codec(name: str) -> MessageCodec:
    return MessageCodec(next(m for m in CATALOG.messages if m.name == name))


def cantools_pack(name: str, values: dict[str, float | int], strict: bool) -> bytes | None:
    try:
        return bytes(DB.get_message_by_name(name).encode(values, strict=strict, scaling=True))
    except Exception:  # cantools raises EncodeError, bitstruct's errors, ValueError
        return None


def ours_pack(name: str, values: dict[str, float | int], strict: bool) -> bytes | None:
    try:
        return codec(name).encode(values, strict=strict)
    except (ValueError, TypeError):
        return None


@st.composite
def message_values(draw: st.DrawFn) -> tuple[str, dict[str, float | int]]:
    """A message and a value for each signal: on the signal's grid, between
    grid points (rounding), past its DBC range, and past its bits."""
    name = draw(st.sampled_from(NAMES))
    values: dict[str, float | int] = {}
    for sig in DB.get_message_by_name(name).signals:
        lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
        hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
        # The edges are where a codec goes wrong: the DBC's range and the bits.
        edges = [lo, hi] + [
            round((bound - sig.offset) / sig.scale)
            for bound in (sig.minimum, sig.maximum)
            if bound is not None
        ]
        near_edge = st.sampled_from(edges).flatmap(lambda e: st.integers(e - 3, e + 3))
        raw = draw(st.one_of(near_edge, st.integers(lo - 2, hi + 2)))
        kind = draw(st.sampled_from(("grid", "between", "int")))
        if kind == "int" or sig.scale == 1:
            values[sig.name] = raw * sig.scale + sig.offset if sig.scale == 1 else raw
        else:
            frac = draw(st.sampled_from((0.0, 0.25, 0.5, 0.75))) if kind == "between" else 0.0
            values[sig.name] = (raw + frac) * sig.scale + sig.offset
    return name, values


@settings(max_examples=600, deadline=None)
@given(message_values(), st.booleans())
def test_every_message_packs_as_cantools_packs_it(
    case: tuple[str, dict[str, float | int]], strict: bool
) -> None:
    name, values = case
    assert ours_pack(name, values, strict) == cantools_pack(name, values, strict), (name, values)


@settings(max_examples=600, deadline=None)
@given(st.sampled_from(NAMES), st.binary(min_size=8, max_size=8))
def test_every_payload_unpacks_as_cantools_unpacks_it(name: str, payload: bytes) -> None:
    message = DB.get_message_by_name(name)
    raw = message.decode(payload, decode_choices=False, scaling=True)
    expected = {
        sig.name: round(float(raw[sig.name]), max(0, -math.floor(math.log10(sig.scale))))
        if sig.scale != 1
        else int(raw[sig.name])
        for sig in message.signals
        if sig.name not in ("crc", "counter")
    }
    assert codec(name).decode(payload) == expected


def test_choices_and_names_come_from_the_table() -> None:
    for message in DB.messages:
        assert CATALOG.frame_id(message.name) == message.frame_id
        for sig in message.signals:
            assert CATALOG.choices(message.name, sig.name) == {
                int(k): str(v) for k, v in (sig.choices or {}).items()
            }


def test_an_edited_dbc_is_compiled_at_run_time_not_read_from_a_stale_table(
    tmp_path: Path,
) -> None:
    edited = tmp_path / "fes.dbc"
    shutil.copy(DEFAULT_DBC, edited)
    text = edited.read_text()
    # The SetChannel current's range, narrowed: a stale table would still take 400 mA.
    assert 'SG_ current_ma : 19|12@1+ (0.1,0) [0|400] "mA"' in text
    edited.write_text(text.replace('[0|400] "mA"', '[0|300] "mA"', 1))
    catalog = Catalog(edited)
    assert catalog.messages is not catalog_table.MESSAGES
    with pytest.raises(ValueError, match="current_ma"):
        catalog.encode("SetChannel", {"channel": 1, "current_ma": 350}, 0)
    CATALOG.encode("SetChannel", {"channel": 1, "current_ma": 350}, 0)


def test_the_loop_process_loads_the_catalog_without_cantools_or_python_can() -> None:
    probe = (
        "import sys, json, stimulator.runtime.loop_main\n"
        "from hal.catalog import load_catalog\n"
        "load_catalog().encode('SetChannel', {'channel': 1, 'current_ma': 20}, 0)\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('cantools', 'can', 'bitstruct'))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True
    ).stdout
    assert out.strip() == "[]"


def test_every_signal_at_the_edges_of_its_range_and_bits_packs_as_cantools() -> None:
    """Every signal, one grid step and half a step either side of its DBC
    minimum and maximum and of its bits, strict and not."""
    compared = refused = 0
    for message in DB.messages:
        base = {sig.name: sig.minimum or 0 for sig in message.signals}
        for sig in message.signals:
            lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
            hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
            edges = {lo, hi} | {
                round((b - sig.offset) / sig.scale)
                for b in (sig.minimum, sig.maximum)
                if b is not None
            }
            for edge in edges:
                for step in (-1.0, -0.5, 0.0, 0.5, 1.0):
                    value = (edge + step) * sig.scale + sig.offset
                    for strict in (True, False):
                        values = base | {sig.name: value}
                        ours = ours_pack(message.name, values, strict)
                        assert ours == cantools_pack(message.name, values, strict), (
                            message.name,
                            sig.name,
                            value,
                            strict,
                        )
                        compared += 1
                        refused += ours is None
    assert compared > 3000 and refused > 500  # both sides of every edge were tried
