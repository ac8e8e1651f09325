from __future__ import annotations

import functools
import re
from enum import IntEnum
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hal import protocol
from hal.catalog import load_catalog
from hal.crc import crc8_autosar
from hal.e2e import MESSAGE_LENGTH, e2e_crc
from hal.errors import E2ECrcError, FrameLengthError, UnknownMessageError

catalog = load_catalog()


@pytest.mark.parametrize(
    ("message", "signal", "enum"),
    [
        ("CommandAck", "code", protocol.NackCode),
        ("DeviceStatus", "state", protocol.DeviceState),
        ("DeviceStatus", "phase", protocol.Phase),
        ("SetPhase", "phase", protocol.Phase),
        ("SafetyStatus", "config_state", protocol.ConfigState),
        ("SafetyStatus", "reset_reason", protocol.ResetReason),
        ("StoreBegin", "region", protocol.Region),
        ("EmergencyStop", "source", protocol.EStopSource),
        ("DeviceStatus", "estop_source", protocol.EStopSource),
        ("WalkerInput", "handle", protocol.Handle),
        ("WalkerInput", "control", protocol.Control),
        ("SelectProgram", "mode", protocol.Mode),
        ("ProgramStatus", "mode", protocol.Mode),
        ("ProgramStatus", "activity", protocol.ProgramActivity),
        ("SlotStatus", "state", protocol.SlotState),
        ("BatteryStatus", "level", protocol.BatteryLevel),
    ],
)
def test_enums_match_the_dbc(message: str, signal: str, enum: type[IntEnum]) -> None:
    choices = catalog.choices(message, signal)
    assert {k: v.upper() for k, v in choices.items()} == {e.value: e.name for e in enum}


def test_program_kinds_match_the_dbc() -> None:
    from hal.walker_core import ProgramKind

    choices = catalog.choices("ProgramStatus", "kind")
    assert {k: v.upper() for k, v in choices.items()} == {0: "NONE"} | {
        k.value: k.name for k in ProgramKind
    }


def test_directions_cover_the_catalog() -> None:
    assert set(catalog.names) == protocol.HOST_TO_DEVICE | protocol.DEVICE_TO_HOST
    assert not protocol.HOST_TO_DEVICE & protocol.DEVICE_TO_HOST


def test_every_message_is_classic_can_with_crc_and_counter_first() -> None:
    for message in catalog.db.messages:
        assert message.length == MESSAGE_LENGTH and message.frame_id < 0x800
        crc, counter = message.get_signal_by_name("crc"), message.get_signal_by_name("counter")
        assert (crc.start, crc.length, counter.start, counter.length) == (0, 8, 8, 8)


def physical(scale: float, offset: float, raw: int) -> float:
    return round(raw * scale + offset, 1) if scale != 1 else raw


def signal_values(name: str) -> st.SearchStrategy[dict[str, float]]:
    message = catalog.db.get_message_by_name(name)
    fields: dict[str, st.SearchStrategy[float]] = {}
    for sig in message.signals:
        if sig.name in ("crc", "counter"):
            continue
        assert sig.maximum is not None, f"{name}.{sig.name} has no maximum in the DBC"
        raw_max = (1 << sig.length) - 1
        hi = min(raw_max, round((sig.maximum - sig.offset) / sig.scale))
        fields[sig.name] = st.integers(0, hi).map(
            functools.partial(physical, sig.scale, sig.offset)
        )
    return st.fixed_dictionaries(fields)


@given(
    st.sampled_from(sorted(catalog.names)).flatmap(
        lambda n: st.tuples(st.just(n), signal_values(n), st.integers(0, 255))
    )
)
def test_encode_decode_round_trip(case: tuple[str, dict[str, float], int]) -> None:
    name, values, counter = case
    frame_id, data = catalog.encode(name, values, counter)
    decoded = catalog.decode(frame_id, data)
    assert (decoded.name, decoded.counter) == (name, counter)
    assert dict(decoded.signals) == values


def test_strict_encoding_refuses_unrepresentable_values() -> None:
    with pytest.raises(ValueError, match="current_ma"):
        catalog.encode("SetChannel", {"channel": 1, "current_ma": 500}, 0)
    with pytest.raises(ValueError, match="unknown signal"):
        catalog.encode("SetChannel", {"chanel": 1}, 0)
    with pytest.raises(UnknownMessageError):
        catalog.encode("Launch", {}, 0)


def test_e2e_crc_catches_payload_and_data_id_corruption() -> None:
    frame_id, data = catalog.encode("SetCeiling", {"channel": 1, "ceiling_ma": 100}, 3)
    flipped = bytearray(data)
    flipped[3] ^= 0x10
    with pytest.raises(E2ECrcError):
        catalog.decode(frame_id, bytes(flipped))
    # The same payload arriving under another id (a corrupted CAN id) fails too.
    with pytest.raises(E2ECrcError):
        catalog.decode(catalog.frame_id("SetChannel"), data)
    with pytest.raises(FrameLengthError):
        catalog.decode(frame_id, data[:7])
    with pytest.raises(UnknownMessageError):
        catalog.decode(0x7FF, data)


@given(st.sampled_from(sorted(catalog.names)), st.binary(min_size=8, max_size=8))
def test_random_payloads_are_rejected_or_decode_in_range(name: str, payload: bytes) -> None:
    frame_id = catalog.frame_id(name)
    sealed = bytearray(payload)
    from hal.e2e import e2e_crc

    sealed[0] = e2e_crc(frame_id, sealed)  # force the CRC right: the decoder must still cope
    decoded = catalog.decode(frame_id, bytes(sealed))
    message = catalog.db.get_message_by_name(name)
    for sig in message.signals:
        if sig.name in decoded.signals:
            if sig.is_signed:
                raw_min, raw_max = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
            else:
                raw_min, raw_max = 0, (1 << sig.length) - 1
            lo, hi = raw_min * sig.scale + sig.offset, raw_max * sig.scale + sig.offset
            assert lo - 1e-9 <= decoded.signals[sig.name] <= hi + 1e-9


# ------------------------------------------------------- session binding
sessions = st.integers(1, 0xFFFFFFFF)
freshness = st.integers(0, 0xFFFFFFFF)


@given(sessions, freshness, st.sampled_from(sorted(catalog.names)))
def test_bound_frames_verify_only_with_their_session_and_freshness(
    session: int, fresh: int, name: str
) -> None:
    from hal.e2e import intact, seal

    frame_id, packed = catalog.pack(name, {})
    data = seal(frame_id, packed, fresh, session)
    assert intact(frame_id, data, session, fresh)
    # A one-bit difference in the implicit part is always caught (a CRC
    # detects every single-bit error): the next epoch, a neighbouring session.
    for bit in range(8, 32):
        assert not intact(frame_id, data, session, fresh ^ (1 << bit))
    for bit in range(32):
        assert not intact(frame_id, data, session ^ (1 << bit), fresh)
    # (Whether it also passes the session-less check is a 1-in-256 matter,
    # not a guarantee: hypothesis finds such frames. docs/threat-model.md.)


@given(st.integers(0, 1 << 31), st.integers(1, 127))
def test_freshness_rebuilds_gaps_and_refuses_the_past(last: int, delta: int) -> None:
    from hal.e2e import Freshness, seal
    from hal.sequence import Verdict

    rx = Freshness(0xC0FFEE)
    rx.accept(1, last)
    frame_id, packed = catalog.pack("SetPhase", {"phase": 0})
    new = seal(frame_id, packed, last + delta, 0xC0FFEE)
    check = rx.check(frame_id, new, 1)
    assert (check.verdict, check.freshness, check.lost) == (Verdict.NEW, last + delta, delta - 1)
    if last >= 256:
        old = seal(frame_id, packed, last + delta - 256, 0xC0FFEE)
        assert rx.check(frame_id, old, 1).verdict is not Verdict.NEW


DBC_TEXT = (Path(__file__).resolve().parent.parent / "configs" / "can" / "fes.dbc").read_text()


def test_the_dbc_comment_describes_the_e2e_input_the_code_computes() -> None:
    """A peer built from the DBC alone reads its comment: it must give the
    layout hal.e2e computes (one folded 32-bit word after the message), not
    the first draft's session id and freshness apart (16 bytes, refused: a
    flip of id bit b with CRC bit b+1 passed every bound frame)."""
    comment = re.search(r'^CM_ "([^"]*)";$', DBC_TEXT, re.M)
    assert comment is not None
    text = comment.group(1)
    layout = re.search(
        r"frame id as 2 bytes little endian, then bytes 1\.\.7; for a session-bound message"
        r" one implicit word after them, never sent: session_id \^ \(freshness >> 8\)"
        r" as 4 bytes little endian \((\d+) bytes in all\)",
        text,
    )
    assert layout is not None, text
    assert not re.search(r"\b3 bytes", text), "the first draft: freshness bits apart"
    session_id, freshness = 0xC0FFEE42, 0x105
    frame_id, data = catalog.pack(
        "SetChannel", {"channel": 1, "current_ma": 200, "pulse_width_us": 300, "frequency_hz": 20}
    )
    data = bytes([0, freshness & 0xFF]) + data[2:]
    described = (
        frame_id.to_bytes(2, "little")
        + data[1:]
        + (session_id ^ (freshness >> 8)).to_bytes(4, "little")
    )
    assert len(described) == int(layout.group(1))
    assert crc8_autosar(described) == e2e_crc(frame_id, data, session_id, freshness)
