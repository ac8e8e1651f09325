"""docs/protocol.md is what a third party builds a peer from: its tables and
worked example must be what the code does."""

from __future__ import annotations

import re
from pathlib import Path

from hal.catalog import load_catalog
from hal.framing import MAX_ENCODED, MAX_WIRE_BYTES, encode_frame
from hal.protocol import DEVICE_TO_HOST

DOC = (Path(__file__).resolve().parent.parent / "docs" / "protocol.md").read_text()
catalog = load_catalog()


def hexbytes(label: str) -> bytes:
    match = re.search(rf"^{re.escape(label)}\s*: ([0-9a-f ]+?)(?:\s{{2,}}|\+|$)", DOC, re.M)
    assert match, label
    return bytes.fromhex(match.group(1))


def test_catalog_table_matches_the_dbc() -> None:
    rows = re.findall(r"^\| (0x[0-9A-F]{3}) \| (\w+) \| (host→device|device→host) \|", DOC, re.M)
    assert len(rows) == len(catalog.names)
    for frame_id, name, direction in rows:
        assert catalog.frame_id(name) == int(frame_id, 16)
        assert (name in DEVICE_TO_HOST) == (direction == "device→host")


def test_worked_example() -> None:
    fid, data = catalog.encode(
        "SetChannel",
        {"channel": 1, "current_ma": 200.0, "pulse_width_us": 300, "frequency_hz": 20.0},
        5,
    )
    assert data == hexbytes("message")
    assert encode_frame(fid, data) == hexbytes("serial on wire")
    assert f"t{fid:03X}8{data.hex().upper()}\\r" in DOC
    _, ack = catalog.encode(
        "CommandAck", {"acked_id": 0x100, "acked_seq": 5, "code": 2, "detail": 2}, 17
    )
    assert ack.hex(" ") in DOC


def test_stated_sizes() -> None:
    assert f"longer than {MAX_ENCODED} bytes" in DOC
    assert f"Longest frame on the wire: {MAX_WIRE_BYTES} bytes" in DOC
