"""docs/protocol.md is what a third party builds a peer from: its tables and
worked session must be what the code does."""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping
from pathlib import Path

from hal.auth import (
    STREAM_COMMANDS,
    STREAM_HEARTBEATS,
    SessionKey,
    batch_tag_input,
    device_tag_input,
    key_check_value,
    split_nonce,
    tag_input,
)
from hal.catalog import load_catalog
from hal.crc import crc32c
from hal.e2e import seal
from hal.framing import MAX_ENCODED, MAX_WIRE_BYTES, encode_frame
from hal.handle_load import (
    NO_READING_COUNT,
    HandleCell,
    HandleLoads,
    LoadCellState,
    loads_of,
    signals_of,
)
from hal.link_verifier import Dropped, LinkVerifier
from hal.protocol import DEVICE_TO_HOST, PROTOCOL_VERSION, NackCode, NackField, ResetReason
from hal.safety_config import MAX_IMAGE_BYTES, image_size
from tests.safety_configs import standard_config

DOC = (Path(__file__).resolve().parent.parent / "docs" / "protocol.md").read_text()
catalog = load_catalog()
SESSION = 0xC0FFEE42


def hexbytes(label: str, after: str = "") -> bytes:
    text = DOC[DOC.index(after) :] if after else DOC
    match = re.search(rf"^\s*{re.escape(label)}\s*: ([0-9a-f ]+?)(?:\s{{2,}}|\+|$)", text, re.M)
    assert match, label
    return bytes.fromhex(match.group(1))


def sealed(name: str, signals: Mapping[str, float], fresh: int, session: int | None) -> bytes:
    fid, packed = catalog.pack(name, signals)
    return seal(fid, packed, fresh, session)


def test_catalog_table_matches_the_dbc() -> None:
    rows = re.findall(r"^\| (0x[0-9A-F]{3}) \| (\w+) \| (host→device|device→host) \|", DOC, re.M)
    assert len(rows) == len(catalog.names)
    for frame_id, name, direction in rows:
        assert catalog.frame_id(name) == int(frame_id, 16)
        assert (name in DEVICE_TO_HOST) == (direction == "device→host")


PAIRING_KEY = bytes(range(16))
HOST_NONCE = 0x0123456789AB1234


def authenticator(frame_id: int, data: bytes, stream: int, freshness: int) -> bytes:
    key = SessionKey.derive(PAIRING_KEY, SESSION, HOST_NONCE)
    tag = key.tag(frame_id, data, stream, freshness)
    return sealed("Authenticator", {"tagged_id": frame_id, "tag": tag}, data[1], None)


def test_worked_session() -> None:
    low, high = split_nonce(HOST_NONCE)
    assert low == 0x1234
    connect = sealed("Connect", {"host_nonce": low, "protocol_version": PROTOCOL_VERSION}, 0, None)
    assert connect == hexbytes("message", "1 Connect (")
    assert encode_frame(0x0F0, connect) == hexbytes("serial on wire", "1 Connect (")
    challenge = sealed("SessionChallenge", {"host_nonce": 0x1234, "challenge": SESSION}, 7, None)
    assert challenge == hexbytes("message", "2 SessionChallenge")
    key = SessionKey.derive(PAIRING_KEY, SESSION, HOST_NONCE)
    assert key.key.hex(" ") in DOC
    opened = sealed("SessionOpen", {"host_nonce_hi": high}, 0, SESSION)
    assert opened == hexbytes("message", "3 SessionOpen")
    assert encode_frame(0x0F2, opened) == hexbytes("serial on wire", "3 SessionOpen")
    assert tag_input(0x0F2, opened, SESSION, 0, 0) == hexbytes("tag input", "3 SessionOpen")
    auth = authenticator(0x0F2, opened, STREAM_COMMANDS, 0)
    assert auth == hexbytes("Authenticator", "3 SessionOpen")
    assert encode_frame(0x0F4, auth) == hexbytes("its serial frame", "3 SessionOpen")
    ack = {"acked_id": 0xF2, "acked_seq": 0, "code": 0, "detail": 0, "detail_channel": 0}
    assert sealed("CommandAck", ack, 0, SESSION) == hexbytes("message", "4 CommandAck")
    hb = sealed("HostHeartbeat", {"host_time_ms": 1000}, 0, SESSION)
    assert hb == hexbytes("message", "5 HostHeartbeat")
    hb_auth = authenticator(0x080, hb, STREAM_HEARTBEATS, 0)
    assert hb_auth == hexbytes("Authenticator", "5 HostHeartbeat")
    refused = {"acked_id": 0xF2, "acked_seq": 0, "code": 19, "detail": 42, "detail_channel": 0}
    assert sealed("CommandAck", refused, 5, None).hex(" ") in DOC


def test_worked_pairing() -> None:
    text = DOC[DOC.index("## Pairing") :]
    for step in range(4):
        part = int.from_bytes(PAIRING_KEY[4 * step : 4 * step + 4], "little")
        frame = sealed("Pair", {"step": step, "data": part}, step, None)
        assert frame == hexbytes("message", f"Pair step {step}")
    commit = sealed("Pair", {"step": 4, "data": key_check_value(PAIRING_KEY)}, 4, None)
    assert commit == hexbytes("message", "Pair step 4")
    first = sealed("Pair", {"step": 0, "data": 0x03020100}, 0, None)
    assert encode_frame(0x0F5, first) == hexbytes("serial", "Pair step 0")
    ack = {"acked_id": 0xF5, "acked_seq": 4, "code": 0, "detail": 0, "detail_channel": 0}
    assert sealed("CommandAck", ack, 9, None).hex(" ") in text


def test_worked_command_and_nack() -> None:
    signals = {"channel": 1, "current_ma": 200.0, "pulse_width_us": 300, "frequency_hz": 20.0}
    data = sealed("SetChannel", signals, 261, SESSION)
    assert data == hexbytes("message", "`SetChannel` channel 1")
    assert encode_frame(0x100, data) == hexbytes("serial on wire", "`SetChannel` channel 1")
    crc_input = (
        (0x100).to_bytes(2, "little") + data[1:] + (SESSION ^ 261 >> 8).to_bytes(4, "little")
    )
    assert crc_input == hexbytes("E2E CRC input")
    assert f"\\rt1008{data.hex().upper()}\\r" in DOC
    after = "`SetChannel` channel 1"
    assert tag_input(0x100, data, SESSION, 0, 261) == hexbytes("tag input", after)
    auth = authenticator(0x100, data, STREAM_COMMANDS, 261)
    assert auth == hexbytes("Authenticator", after)
    assert encode_frame(0x0F4, auth) == hexbytes("serial", "Authenticator  :")
    assert f"id 0x0F4, DLC 8, {auth.hex(' ')}" in DOC
    assert f"\\rt0F48{auth.hex().upper()}\\r" in DOC
    nack = {"acked_id": 0x100, "acked_seq": 5, "code": 2, "detail": 2, "detail_channel": 1}
    assert sealed("CommandAck", nack, 17, SESSION).hex(" ") in DOC
    v1 = sealed("Connect", {"host_nonce": 0x1234, "protocol_version": 1}, 3, None)
    refusal = {"acked_id": 0xF0, "acked_seq": 3, "code": 7, "detail": 14, "detail_channel": 0}
    assert v1.hex(" ") in DOC and sealed("CommandAck", refusal, 4, None).hex(" ") in DOC


def test_worked_handle_load() -> None:
    after = "HandleLoad example"
    loads = HandleLoads(HandleCell.reading(212.5), HandleCell.reading(198.0))
    data = sealed("HandleLoad", signals_of(loads), 300, SESSION)
    assert data == hexbytes("message", after)
    assert encode_frame(0x0A1, data) == hexbytes("serial on wire", after)
    assert f"id 0x0A1, DLC 8, {data.hex(' ')}" in DOC
    packed = int.from_bytes(data[2:], "little")
    assert f"one little-endian integer: 0x{packed:012X}" in DOC
    assert loads_of(catalog.unpack(0x0A1, data, 300).signals) == loads
    faulted = HandleLoads(HandleCell.reading(212.5), HandleCell.none(LoadCellState.FAULT))
    assert sealed("HandleLoad", signals_of(faulted), 301, SESSION).hex(" ") in DOC
    assert f"*no reading* count {NO_READING_COUNT}" in DOC


def test_every_code_and_detail_is_documented() -> None:
    for code in NackCode:
        assert re.search(rf"^\| {code.value} \| {code.name} \|", DOC, re.M), code
    details = DOC[DOC.index("`CommandAck.detail` (the field") :].split("\n")[0]
    for fld in NackField:
        assert f"{fld.value} {fld.name.lower()}" in details, fld
    for reason in ResetReason:
        assert f"{reason.value} {reason.name}" in DOC


def test_stated_sizes() -> None:
    assert f"longer than {MAX_ENCODED} bytes" in DOC
    assert f"Longest frame on the wire: {MAX_WIRE_BYTES} bytes" in DOC
    assert (
        f"`18 + 16·N` bytes for N channels (N = the device's\nchannel count; {image_size(6)}" in DOC
    )
    assert f"length 1–{MAX_IMAGE_BYTES} bytes" in DOC
    config = standard_config()
    assert config.crc() == crc32c(config.to_bytes())


def test_worked_device_tags() -> None:
    """The DeviceAuthenticator examples: the device's own tag input, under
    the worked session's key, for the ACK of SessionOpen and the NACK of
    SetChannel."""
    key = SessionKey.derive(PAIRING_KEY, SESSION, HOST_NONCE)
    ack = {"acked_id": 0xF2, "acked_seq": 0, "code": 0, "detail": 0, "detail_channel": 0}
    nack = {"acked_id": 0x100, "acked_seq": 5, "code": 2, "detail": 2, "detail_channel": 1}
    for signals, freshness, after in (
        (ack, 0, "The ACK of SessionOpen"),
        (nack, 17, "The NACK of"),
    ):
        data = sealed("CommandAck", signals, freshness, SESSION)
        assert data == hexbytes("CommandAck", after)
        assert device_tag_input(SESSION, 0x020, data, freshness) == hexbytes("tag input", after)
        tag = key.device_tag(0x020, data, freshness)
        auth = sealed("DeviceAuthenticator", {"tagged_id": 0x020, "tag": tag}, data[1], None)
        assert auth == hexbytes("DeviceAuthenticator", after)
        assert f"(tag 0x{tag:08X})" in DOC
        assert encode_frame(0x0F6, auth) == hexbytes("serial", after + "")
        assert f"id 0x0F6, DLC 8, {auth.hex(' ')}" in DOC
        assert f"t0F68{auth.hex().upper()}\\r" in DOC
        # The host frame's tag over the same bytes is another: directions never mix.
        assert key.tag(0x020, data, STREAM_COMMANDS, freshness) != tag


def test_worked_session_end_tag() -> None:
    """The tagged end of a session: a session-less status, its tag under the
    ended session's key at the next freshness of its status stream, and the
    host's verifier believing it by that tag alone."""
    after = "The first status after the worked session ended"
    key = SessionKey.derive(PAIRING_KEY, SESSION, HOST_NONCE)
    signals = {
        "state": 0,
        "phase": 0,
        "error_flags": 0,
        "battery_pct": 80,
        "estop_source": 0,
        "host_link_ok": 0,
    }
    status_id = catalog.frame_id("DeviceStatus")
    data = sealed("DeviceStatus", signals, 12, None)
    assert data == hexbytes("DeviceStatus", after)
    assert encode_frame(status_id, data) == hexbytes("serial", after)
    assert device_tag_input(SESSION, status_id, data, 41) == hexbytes("tag input", after)
    tag = key.device_tag(status_id, data, 41)
    auth = sealed("DeviceAuthenticator", {"tagged_id": status_id, "tag": tag}, data[1], None)
    assert auth == hexbytes("DeviceAuthenticator", after)
    assert f"(tag 0x{tag:08X})" in DOC[DOC.index(after) :]
    tag_id = catalog.frame_id("DeviceAuthenticator")
    assert f"serial         : {encode_frame(tag_id, auth).hex(' ')}" in DOC[DOC.index(after) :]
    assert f"id 0x0F6, DLC 8, {auth.hex(' ')}" in DOC
    assert f"t0F68{auth.hex().upper()}\\r" in DOC
    # The host believes it by its tag, while the device's bound statuses
    # were heard just before (freshness 40): no timeout had to pass.
    verifier = LinkVerifier(catalog, 4000.0, 0)
    verifier.open_session(SESSION, 0, {status_id: 40}, key=key)
    assert isinstance(verifier.accept(status_id, data, 0), Dropped)
    assert verifier.session_id == SESSION
    second = sealed("DeviceStatus", signals, 13, None)
    for frame, freshness in ((data, 41), (second, 42)):
        verifier.accept(status_id, frame, 0, key.device_tag(status_id, frame, freshness))
    assert verifier.session_id is None


def test_worked_emg_batch() -> None:
    """The worked EMG batch: the page's block is what tools/worked_emg_batch.py
    makes with the product's code, its tag verifies under the worked session's
    key, and the host's batch gate reads the three frames at their freshness
    (and nothing if one byte of the batch differs)."""
    from hal.emg_tags import EmgBatchGate

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
    from worked_emg_batch import FIRST_FRESHNESS, block, frames

    assert block() in DOC
    after = "The worked batch"
    emg_id = catalog.frame_id("EmgSamples")
    key = SessionKey.derive(PAIRING_KEY, SESSION, HOST_NONCE)
    batch = frames()
    assert [hexbytes(f"EmgSamples {k + 1}", after) for k in range(3)] == batch
    auth = hexbytes("DeviceAuthenticator", after)
    tag = int(catalog.unpack(catalog.frame_id("DeviceAuthenticator"), auth, auth[1]).signals["tag"])
    last = FIRST_FRESHNESS + 2
    assert key.verify_batch(emg_id, tuple(batch), last, tag)
    assert batch_tag_input(SESSION, emg_id, tuple(batch), last) == hexbytes(
        "batch tag input", after
    )
    assert not key.verify_device(emg_id, batch[-1], last, tag)  # not a frame's own tag
    for spoiled in (None, 1):
        gate = EmgBatchGate(catalog)
        sent = list(batch)
        if spoiled is not None:
            sent[spoiled] = sent[spoiled][:7] + bytes([sent[spoiled][7] ^ 1])
        for data in sent:
            assert not gate.offer(emg_id, data, 0, key, FIRST_FRESHNESS - 1).releases
        released = gate.offer(0x0F6, auth, 0, key, FIRST_FRESHNESS - 1).releases
        if spoiled is None:
            assert [r.batch_freshness for r in released] == [261, 262, 263]
        else:
            assert released == ()
