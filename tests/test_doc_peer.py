"""docs/protocol.md implemented by a third party: the doc peer against the virtual device.

The peer (tests/doc_peer) was written from the page alone; the device is a
black box started as `python -m sim.device_main --serial pty` and reached
through its pty. Codec tests check the peer against the page's worked bytes
and the CRC catalogue's check values; device tests check the device against
the page's rules, with the peer's encoder as the only reference.

Timing: device-side intervals are measured on the device's own PulseSync
timestamps (exact to one pulse period). Wall-clock bounds are one-sided where
causality gives them (a reply cannot come before its cause plus the page's
delay) and get WALL_MARGIN_S on the other side: a loaded 2-core machine can
delay a Python reader thread by hundreds of milliseconds.
"""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.doc_peer.auth import STREAM_COMMANDS, STREAM_HEARTBEATS, session_key, tag
from tests.doc_peer.catalog import (
    BY_NAME,
    CatalogError,
    Code,
    ConfigState,
    Detail,
    ErrorFlag,
    EstopSource,
    Phase,
    Role,
    State,
    pack_signals,
    unpack_signals,
)
from tests.doc_peer.codec import (
    Deframer,
    FramingError,
    cobs_decode,
    cobs_encode,
    crc8_autosar,
    crc32c,
    decode_body,
    encode_frame,
)
from tests.doc_peer.configs import (
    GLUTEAL_HOLD_MA,
    GLUTEAL_L,
    GLUTEAL_R,
    PERONEAL_L,
    PERONEAL_R,
    QUAD_CEILING_MA,
    QUAD_HOLD_MA,
    QUAD_L,
    QUAD_R,
    QUAD_STANCE_MIN_MA,
    dose_config,
    walking_config,
    with_record,
)
from tests.doc_peer.e2e import (
    MAX_HELD,
    StreamReceiver,
    Verdict,
    claims_session,
    e2e_input,
    seal,
    verifies,
)
from tests.doc_peer.pace import StreamPace
from tests.doc_peer.peer import (
    Ack,
    AckTimeout,
    HostPeer,
    Received,
    SessionRefused,
    pulses,
    unwrap_us,
)
from tests.doc_peer.safety_image import SafetyConfig, chunks

# A loaded 2-core machine (the lead's suite and another helper) can stall the
# reader thread or the device process for a few hundred ms; every wall-clock
# upper bound is the page's figure plus this.
WALL_MARGIN_S = 0.6
READY_TIMEOUT_S = 30.0
# The device loop is 0.5 ms (page, "Output stage"); pulse times may sit on it.
DEVICE_LOOP_US = 500
# PulseSync stamps sit on the ideal pulse grid, but on a loaded machine the
# virtual device evaluates a pulse's current a few ms late: 8 ms seen with
# three copies of this file running at once. Current-versus-time checks allow
# this much lag (timing-only checks on the stamps do not need it).
DEVICE_LAG_US = 25_000
HEARTBEAT_PERIOD_S = 0.025


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# -- the page's worked bytes, without a device -------------------------------


def test_crc_check_values_of_the_crc_catalogue() -> None:
    # Check values from the CRC catalogue (reveng), not from the page: an
    # independent reference for both polynomials and their parameters.
    assert crc8_autosar(b"123456789") == 0xDF
    assert crc32c(b"123456789") == 0xE3069283


def _word(name: str, **raw: int) -> int:
    return pack_signals(BY_NAME[name], raw)


def test_worked_session_bytes() -> None:
    """The page's worked session, protocol 3 (pairing key 00..0f, host
    nonce 0x0123456789AB1234)."""
    session = 0xC0FFEE42
    connect = seal(0x0F0, _word("Connect", host_nonce=0x1234, protocol_version=3), 0, None)
    assert connect == h("3e 00 34 12 03 00 00 00")
    assert encode_frame(0x0F0, connect) == h(
        "00 02 f0 03 08 3e 04 34 12 03 01 01 05 89 30 e7 72 00"
    )
    challenge = seal(
        0x0F1, _word("SessionChallenge", host_nonce=0x1234, challenge=session), 7, None
    )
    assert challenge == h("fd 07 34 12 42 ee ff c0")
    session_open = seal(0x0F2, _word("SessionOpen", host_nonce_hi=0x0123456789AB), 0, session)
    assert session_open == h("2c 00 ab 89 67 45 23 01")
    key = session_key(bytes(range(16)), session, 0x0123456789AB1234)
    assert key == h("ad 5f a9 26 01 e7 2a e6 ce b5 c4 88 e7 66 81 ae")
    assert tag(key, 0x0F2, session_open, session, STREAM_COMMANDS, 0) == 0x4D8AC4E7
    ack = seal(0x020, _word("CommandAck", acked_id=0x0F2), 0, session)
    assert ack == h("3a 00 f2 00 00 00 00 00")
    heartbeat = seal(0x080, _word("HostHeartbeat", host_time_ms=1000), 0, session)
    assert heartbeat == h("e6 00 e8 03 00 00 00 00")
    assert tag(key, 0x080, heartbeat, session, STREAM_HEARTBEATS, 0) == 0xD5168FE8


def test_worked_set_channel_bytes() -> None:
    session = 0xC0FFEE42
    word = _word("SetChannel", channel=1, current_ma=2000, pulse_width_us=300, frequency_hz=200)
    assert word >> 16 == 0x0000C8963E81
    message = seal(0x100, word, 261, session)
    assert e2e_input(0x100, message[1:], session, 261) == h(
        "00 01 05 81 3e 96 c8 00 00 43 ee ff c0"
    )
    assert message == h("8b 05 81 3e 96 c8 00 00")
    assert encode_frame(0x100, message) == h(
        "00 01 09 01 08 8b 05 81 3e 96 c8 01 05 19 02 49 80 00"
    )
    slcan = f"t{0x100:03X}8{message.hex().upper()}\r"
    assert slcan == "t10088B05813E96C80000\r"
    assert unpack_signals(BY_NAME["SetChannel"], message) == {
        "channel": 1,
        "current_ma": 2000,
        "pulse_width_us": 300,
        "frequency_hz": 200,
    }
    nack = seal(
        0x020,
        _word(
            "CommandAck",
            acked_id=0x100,
            acked_seq=0x05,
            code=Code.ABOVE_CEILING,
            detail=Detail.CURRENT,
            detail_channel=1,
        ),
        17,
        session,
    )
    assert nack == h("76 11 00 01 05 02 02 01")


def test_worked_version_1_connect_and_its_refusal() -> None:
    v1 = seal(0x0F0, _word("Connect", host_nonce=0x1234, protocol_version=1), 3, None)
    assert v1 == h("48 03 34 12 01 00 00 00")
    refusal = seal(
        0x020,
        _word(
            "CommandAck",
            acked_id=0x0F0,
            acked_seq=3,
            code=Code.BAD_VALUE,
            detail=Detail.PROTOCOL_VERSION,
        ),
        4,
        None,
    )
    assert refusal == h("99 04 f0 00 03 07 0e 00")


def test_a_bound_frame_fails_for_another_session_and_another_wrap() -> None:
    session = 0xC0FFEE42
    message = h("8b 05 81 3e 96 c8 00 00")
    assert verifies(0x100, message, session, 261)
    assert not verifies(0x100, message, session + 1, 261)  # neighbouring session id
    assert not verifies(0x100, message, session, 261 + 256)  # one wrap later
    assert not verifies(0x100, message, None, 0)  # as if session-less
    assert not verifies(0x101, message, session, 261)  # another data id


@given(st.binary(max_size=300))
def test_cobs_round_trip_has_no_zero(data: bytes) -> None:
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data


@given(
    st.integers(min_value=0, max_value=0x7FF),
    st.binary(max_size=8),
    st.binary(max_size=40),
    st.integers(min_value=1, max_value=17),
)
def test_deframer_finds_frames_after_noise_however_split(
    frame_id: int, data: bytes, noise: bytes, split: int
) -> None:
    wire = noise + encode_frame(frame_id, data) + encode_frame(frame_id, data)
    deframer = Deframer()
    found: list[tuple[int, bytes]] = []
    for offset in range(0, len(wire), split):
        found += deframer.feed(wire[offset : offset + split])
    assert found[-2:] == [(frame_id, data), (frame_id, data)]


def test_deframer_rejects_bad_crc_bad_length_and_overlong_runs() -> None:
    good = encode_frame(0x081, bytes(8))
    flipped = bytearray(good)
    flipped[-3] = flipped[-3] ^ 0x01 or 0x02  # a CRC byte, never made 0x00
    deframer = Deframer()
    assert deframer.feed(bytes(flipped)) == []
    assert deframer.rejected == 1
    assert deframer.feed(b"\x00" + b"\x11" * 40 + good) == [(0x081, bytes(8))]
    assert deframer.overlong == 1
    with pytest.raises(FramingError, match="length byte"):
        body = b"\x81\x00\x09" + bytes(9)
        decode_body(cobs_encode(body + crc32c(body).to_bytes(4, "little")))
    with pytest.raises(FramingError, match="CRC-32C"):
        decode_body(cobs_encode(b"\x81\x00\x00\x00\x00\x00\x00"))
    with pytest.raises(FramingError, match="code byte 0"):
        cobs_decode(b"\x03\x00\x01")
    with pytest.raises(FramingError, match="needs"):
        cobs_decode(b"\x05\x01")
    with pytest.raises(ValueError, match="11-bit"):
        encode_frame(0x800, b"")
    with pytest.raises(ValueError, match="above 8"):
        encode_frame(0x100, bytes(9))


def test_receiver_rule_table() -> None:
    ok = lambda _f: True  # noqa: E731 - the CRC is not under test here
    rx = StreamReceiver(bound=True)
    assert rx.judge(0x05, ok).verdict is Verdict.NEW and rx.last == 5
    assert rx.judge(0x05, ok).verdict is Verdict.DUPLICATE
    judged = rx.judge(0x05 + 127, ok)
    assert (judged.verdict, judged.freshness, judged.lost) == (Verdict.NEW, 132, 126)
    stale = rx.judge(132 - 128 & 0xFF, ok)
    assert (stale.verdict, stale.freshness, rx.last) == (Verdict.STALE, 4, 132)
    wrapped = rx.judge((132 + 200) & 0xFF, ok)  # 200 ahead reads as 56 behind
    assert wrapped.verdict is Verdict.STALE and rx.last == 132
    assert rx.judge(0x99, lambda _f: False).verdict is Verdict.FAILED and rx.last == 132


def test_resynchronisation_after_an_outage_finds_the_wrap_by_crc() -> None:
    session = 0x01020304
    word = _word("PulseSync", channel=1, current_ma=500, device_time_us=123)
    rx = StreamReceiver(bound=True, last=1000)
    for true_freshness in (1000 + 300, 1000 + 200, 1000 + 4 * 256 + 100):
        message = seal(0x200, word, true_freshness, session)
        rx.last = 1000

        def check(f: int, m: bytes = message) -> bool:
            return verifies(0x200, m, session, f)

        assert rx.judge(message[1], check).verdict in (Verdict.FAILED, Verdict.STALE)
        judged = rx.judge_after_outage(message[1], check)
        # "A value found so is held, not used": the frame is dropped...
        assert (judged.verdict, judged.freshness) == (Verdict.HELD, true_freshness)
        assert rx.last == 1000 and rx.held == [true_freshness]
        # ...and the stream's next frame confirms it (delta 1-127 against it).
        following = seal(0x200, word, true_freshness + 1, session)

        def check_next(f: int, m: bytes = following) -> bool:
            return verifies(0x200, m, session, f)

        assert rx.judge(following[1], check_next).verdict is not Verdict.NEW
        confirmed = rx.judge_after_outage(following[1], check_next)
        assert (confirmed.verdict, confirmed.freshness) == (Verdict.NEW, true_freshness + 1)
        assert confirmed.lost == true_freshness - 1000  # the held frame is lost too
        assert rx.last == true_freshness + 1 and rx.held == []
    beyond = seal(0x200, word, 1000 + 6 * 256 + 1, session)
    rx.last = 1000
    assert (
        rx.judge_after_outage(beyond[1], lambda f: verifies(0x200, beyond, session, f)).verdict
        is Verdict.FAILED
    )


def test_catch_up_candidates_are_the_page_s_k_0_to_4() -> None:
    rx = StreamReceiver(bound=True, last=1000)  # low byte 0xE8
    # delta 1-127: the rebuilt value was tried, k = 1…4 remain.
    assert rx.outage_candidates(0xE8 + 5 & 0xFF) == [1005 + 256 * k for k in range(1, 5)]
    # delta 128-255: the table read it as stale, so k = 0 is ahead and untried.
    assert rx.outage_candidates(1000 + 200 & 0xFF) == [1200 + 256 * k for k in range(5)]
    # delta 0: `last` itself is not above `last`.
    assert rx.outage_candidates(0xE8) == [1000 + 256 * k for k in range(1, 5)]
    # No frame yet in the session: low + 256·k (k = 0 is the "no last" row).
    assert StreamReceiver(bound=True).outage_candidates(7) == [7 + 256 * k for k in range(1, 5)]
    assert StreamReceiver(bound=False, last=3).outage_candidates(200) == []


def test_held_values_need_a_confirming_frame_and_a_normal_reading_drops_them() -> None:
    ok = lambda _f: True  # noqa: E731 - the CRC is not under test here
    rx = StreamReceiver(bound=True, last=1000)
    held = rx.judge_after_outage(1300 & 0xFF, lambda f: f == 1300)
    assert (held.verdict, rx.held, rx.last) == (Verdict.HELD, [1300], 1000)
    # A second copy of the held frame (delta 0 against it) confirms nothing
    # and holds the same value once.
    again = rx.judge_after_outage(1300 & 0xFF, lambda f: f == 1300)
    assert again.verdict is Verdict.HELD and rx.held == [1300]

    # Up to MAX_HELD values, the oldest dropped; any of them may be confirmed.
    def only(value: int) -> Callable[[int], bool]:
        return lambda f: f == value

    for extra in (1301 + 256, 1302 + 256, 1303 + 512, 1304 + 768):
        rx.accept(rx.peek_after_outage(extra & 0xFF, only(extra)))
    assert len(rx.held) == MAX_HELD and 1300 not in rx.held
    confirmed = rx.judge_after_outage(1815 + 3 & 0xFF, lambda f: f == 1815 + 3)
    assert (confirmed.verdict, confirmed.freshness) == (Verdict.NEW, 1818)
    assert rx.last == 1818 and rx.held == []
    # "A frame that reads normally against last drops the held value."
    rx.judge_after_outage(1818 + 400 & 0xFF, lambda f: f == 1818 + 400)
    assert rx.held == [2218]
    assert rx.judge(1819 & 0xFF, ok).verdict is Verdict.NEW and rx.held == []


def test_the_pace_bound_of_our_host() -> None:
    second = 1_000_000_000
    pace = StreamPace(read_ns=0)
    # Pace unknown: 4 000 frames/s, times 1.2, plus 16.
    assert pace.catch_up_reach(second // 10) == pytest.approx(1.2 * 4000 * 0.1 + 16)
    for n in range(201):  # 200 frames/s for a second
        pace.read(n, n * second // 200)
    assert pace.per_second() == pytest.approx(200.0)
    read_ns = 200 * second // 200
    assert pace.catch_up_reach(read_ns + 2 * second) == pytest.approx(1.2 * 200 * 2 + 16)
    assert pace.admits(496, read_ns + 2 * second, catch_up=True)
    assert not pace.admits(497, read_ns + 2 * second, catch_up=True)
    assert pace.admits(5000, read_ns + 2 * second, catch_up=False)  # the ordinary reading
    # More than 127 counted (the stream's own next frames, arriving and not
    # moving it): every new reading at least that many on. The count is
    # judged a second on, when the stream can have sent them (1.2 · 200 + 16).
    for n in range(127):
        assert pace.arrived(201 + n & 0xFF)
    assert pace.admits(1, read_ns + second, catch_up=False)
    assert pace.arrived(201 + 127 & 0xFF)
    assert not pace.admits(127, read_ns + second, catch_up=False)
    assert pace.admits(128, read_ns + second, catch_up=False)
    pace.read(400, read_ns + second)
    assert pace.counted == 0


# -- the peer's receiving rules, fed by hand (no device) ---------------------

OFFLINE_SESSION = 0x5EED0001


class FakeClock:
    def __init__(self) -> None:
        self.ns = 1_000_000_000_000

    def __call__(self) -> int:
        return self.ns

    def advance(self, seconds: float) -> None:
        self.ns += round(seconds * 1e9)


def frame(name: str, freshness: int, session_id: int | None, **raw: int) -> tuple[int, bytes]:
    message = BY_NAME[name]
    return message.frame_id, seal(
        message.frame_id, pack_signals(message, raw), freshness, session_id
    )


def offline_peer(clock: FakeClock, session_id: int | None = OFFLINE_SESSION) -> HostPeer:
    peer = HostPeer("/dev/null", clock_ns=clock)
    if session_id is not None:
        peer.adopt_session(session_id)
    return peer


def pulse(freshness: int, session_id: int = OFFLINE_SESSION) -> tuple[int, bytes]:
    return frame("PulseSync", freshness, session_id, channel=1, current_ma=500, device_time_us=7)


def failing(frame_id: int, low: int, session_id: int) -> bytes:
    """A frame of the stream that verifies neither session-less nor at any freshness < 8192."""
    body = bytes([low, 1, 2, 3, 4, 5, 6])
    for crc in range(256):
        message = bytes([crc]) + body
        if not verifies(frame_id, message, None, 0) and not any(
            verifies(frame_id, message, session_id, f) for f in range(low, 8192, 256)
        ):
            return message
    raise AssertionError("no failing CRC byte")


def at_200_per_s(peer: HostPeer, clock: FakeClock, freshness: range) -> None:
    for f in freshness:
        peer.receive(*pulse(f))
        clock.advance(0.005)


def test_peer_holds_a_caught_up_value_until_the_stream_s_next_frame() -> None:
    clock = FakeClock()
    peer = offline_peer(clock)
    at_200_per_s(peer, clock, range(150))  # pace 200 frames/s, last 149
    clock.advance(2.0)  # a one-way outage: 400 frames lost
    start = peer.mark()
    peer.receive(*pulse(549))
    assert peer.counters.held == 1 and peer.since(start, "PulseSync") == []
    # A frame replayed again and again holds its own value; it cannot
    # displace the genuine stream's.
    for _ in range(6):
        peer.receive(*pulse(449))
    assert peer.counters.held == 7 and peer.since(start, "PulseSync") == []
    lost = peer.counters.lost
    peer.receive(*pulse(550))
    assert [f.freshness for f in peer.since(start, "PulseSync")] == [550]
    assert peer.counters.lost - lost == 550 - 149 - 1  # the held frame is lost too
    peer.receive(*pulse(551))
    assert [f.freshness for f in peer.since(start, "PulseSync")] == [550, 551]
    assert peer.counters.crc_failures == 0


def test_peer_drops_its_held_value_when_the_stream_reads_normally() -> None:
    clock = FakeClock()
    peer = offline_peer(clock)
    at_200_per_s(peer, clock, range(150))
    clock.advance(2.0)
    peer.receive(*pulse(549))
    start = peer.mark()
    peer.receive(*pulse(150))  # reads normally against last
    # 550 would have confirmed 549; now it is a catch-up of 400 frames, 0 s
    # after the stream was last read: beyond the pace bound.
    peer.receive(*pulse(550))
    assert [f.freshness for f in peer.since(start, "PulseSync")] == [150]
    assert (peer.counters.held, peer.counters.crc_failures) == (1, 1)


def test_peer_catches_up_no_further_than_the_stream_s_pace() -> None:
    clock = FakeClock()
    peer = offline_peer(clock)
    at_200_per_s(peer, clock, range(150))
    clock.advance(0.5)  # reach: 1.2 · 200 · 0.5 + 16 = 136 frames past last
    start = peer.mark()
    for f in (149 + 300, 149 + 301):  # a fixed error pattern 256 on, say
        peer.receive(*pulse(f))
    assert peer.counters.held == 0 and peer.counters.crc_failures == 2
    clock.advance(1.5)  # reach now 496
    peer.receive(*pulse(149 + 302))
    peer.receive(*pulse(149 + 303))
    assert [f.freshness for f in peer.since(start, "PulseSync")] == [452]


def test_peer_reads_nothing_short_of_the_frames_that_arrived_and_failed() -> None:
    clock = FakeClock()
    peer = offline_peer(clock)
    at_200_per_s(peer, clock, range(150))
    for n in range(130):  # the stream's next 130 frames (150-279) arrive and fail
        peer.receive(0x200, failing(0x200, 150 + n & 0xFF, OFFLINE_SESSION))
    assert peer.counters.crc_failures == 130
    clock.advance(1.0)
    start = peer.mark()
    peer.receive(*pulse(150))  # verifies, but only 1 frame on: refused
    assert peer.counters.paced_out == 1
    peer.receive(*pulse(149 + 131))  # caught up (delta 131: k = 0) and held
    peer.receive(*pulse(149 + 132))
    assert peer.counters.held == 1
    assert [f.freshness for f in peer.since(start, "PulseSync")] == [281]


def _status(freshness: int, session_id: int | None, host_link_ok: int, **raw: int) -> bytes:
    return frame("DeviceStatus", freshness, session_id, host_link_ok=host_link_ok, **raw)[1]


def _session_where(condition: Callable[[int], bool]) -> int:
    """The first session id (from 1) that meets `condition`."""
    return next(s for s in itertools.count(1) if condition(s))


def test_peer_takes_a_frame_that_verifies_both_ways_as_bound_only_if_it_continues() -> None:
    # Whether a session-less frame also verifies for the session depends on
    # the frame (1 in 256 of them, the implicit word after the message): so a
    # session is searched for which the session-less status with counter 9
    # verifies bound at 265 and the others of this sequence do not.
    def both_ways(counter: int, s: int, freshness: int) -> bool:
        return verifies(0x081, _status(counter, None, 0), s, freshness)

    session = _session_where(
        lambda s: (
            both_ways(9, s, 265)
            and not any(both_ways(c, s, c) for c in (150, 151))
            and not verifies(0x081, _status(200, s, 1), None, 0)
        )
    )
    peer = offline_peer(FakeClock(), session)
    start = peer.mark()
    peer.receive(0x081, _status(200, session, 1))  # bound: last 200
    # Counter 9 rebuilds to 265 (epoch 1) and verifies for the session too,
    # but 65 frames on: ambiguous, so read session-less (the 1st end status),
    # and the bound stream does not move...
    peer.receive(0x081, _status(9, None, 0))
    assert peer.counters.ambiguous == 1
    # ...so 201 is new (nothing lost), and a new bound status sets the count back.
    lost = peer.counters.lost
    peer.receive(0x081, _status(201, session, 1))
    assert peer.counters.lost == lost and peer.counters.stale == 0
    for freshness in range(202, 265):
        peer.receive(0x081, _status(freshness, session, 1))
    # Now counter 9 continues the bound stream (delta 1 from 264): bound.
    peer.receive(0x081, _status(9, None, 0))
    assert peer.counters.ambiguous == 1
    peer.receive(0x081, _status(150, None, 0))  # rebuilt 150 (stale): session-less, 1st
    assert peer.session_id == session
    statuses = [(f.bound, f.freshness) for f in peer.since(start, "DeviceStatus")]
    assert statuses[:3] == [(True, 200), (False, 9), (True, 201)]
    assert statuses[-2:] == [(True, 265), (False, 150)]
    peer.receive(0x081, _status(151, None, 0))
    assert peer.session_id is None and peer.inbox.session_ended_s is not None


def test_a_session_less_ack_never_moves_a_never_read_ack_stream_past_its_first_frame() -> None:
    # The page's case: our e-stop's session-less copy verifies for the session
    # too. As the ack stream's first frame it continues it only at freshness 0.
    def estop_ack(counter: int, session_id: int | None) -> bytes:
        return frame("CommandAck", counter, session_id, acked_id=0x010, acked_seq=counter)[1]

    session = _session_where(lambda s: verifies(0x020, estop_ack(40, None), s, 40))
    peer = offline_peer(FakeClock(), session)
    start = peer.mark()
    peer.receive(0x020, estop_ack(40, None))
    ack = peer.wait_ack(0x010, 40, 0.0, start)
    assert ack is not None and not ack.bound  # used: it acks an EmergencyStop
    assert peer.counters.ambiguous == 1
    peer.receive(*frame("CommandAck", 0, session, acked_id=0x100, acked_seq=1))
    bound = peer.wait_ack(0x100, 1, 0.0, start)
    assert bound is not None and bound.bound  # the genuine first ack, not stale
    assert (peer.counters.stale, peer.counters.crc_failures) == (0, 0)

    first = _session_where(lambda s: verifies(0x020, estop_ack(0, None), s, 0))
    peer = offline_peer(FakeClock(), first)
    start = peer.mark()
    peer.receive(0x020, estop_ack(0, None))  # freshness 0 of a never-read stream: bound
    taken = peer.wait_ack(0x010, 0, 0.0, start)
    assert taken is not None and taken.bound and peer.counters.ambiguous == 0


def test_peer_judges_session_less_frames_in_its_session_by_crc_alone() -> None:
    peer = offline_peer(FakeClock())
    start = peer.mark()
    # Used in a session: a status with host_link_ok 0, an EmergencyStop's ack.
    peer.receive(*frame("CommandAck", 40, None, acked_id=0x010, acked_seq=2))
    # Not used: any other session-less frame.
    peer.receive(*frame("CommandAck", 41, None, acked_id=0x100, acked_seq=5))
    peer.receive(0x081, _status(60, None, 1))
    peer.receive(*pulse(0, OFFLINE_SESSION ^ 1))  # another session's: verifies neither way
    assert [(f.name, f.used) for f in peer.frames[start:]] == [
        ("CommandAck", True),
        ("CommandAck", False),
        ("DeviceStatus", False),
    ]
    assert peer.wait_ack(0x010, 2, 0.0, start) is not None
    assert peer.wait_ack(0x100, 5, 0.0, start) is None
    assert peer.wait_ack(0x100, 5, 0.0, start, unused_too=True) is not None
    assert peer.latest("DeviceStatus") is None and peer.inbox.last_status_s is None
    # A device that reset restarts its counters at 0 and must be believed at
    # once: the same counter twice is no duplicate here, and the two statuses
    # that end the session count from this session's first one.
    peer.receive(0x081, _status(0, None, 0))
    assert peer.session_id == OFFLINE_SESSION
    peer.receive(0x081, _status(0, None, 0))
    assert peer.session_id is None
    assert peer.counters.duplicates == 0 and peer.counters.crc_failures == 1
    # After the session the table applies again, from no `last`.
    after = peer.mark()
    peer.receive(0x081, _status(0, None, 0))
    peer.receive(0x081, _status(0, None, 0))
    assert len(peer.since(after, "DeviceStatus")) == 1 and peer.counters.duplicates == 1


def test_peer_matches_a_session_challenge_by_nonce_never_by_counter() -> None:
    peer = offline_peer(FakeClock(), session_id=None)
    start = peer.mark()
    for counter, nonce in ((7, 0x1111), (7, 0x2222), (3, 0x3333)):
        peer.receive(*frame("SessionChallenge", counter, None, host_nonce=nonce, challenge=5))
    answers = peer.since(start, "SessionChallenge")
    assert [f.signals["host_nonce"] for f in answers] == [0x1111, 0x2222, 0x3333]
    for counter in (7, 7, 3):  # any other stream before a session: the table
        peer.receive(*frame("SafetyStatus", counter, None))
    assert [f.freshness for f in peer.since(start, "SafetyStatus")] == [7]
    assert (peer.counters.duplicates, peer.counters.stale) == (1, 1)


def test_the_pace_is_the_higher_of_the_last_5_s_and_the_last_second() -> None:
    second = 1_000_000_000
    for slow_first in (True, False):
        pace = StreamPace(read_ns=0)
        before, after = (100, 300) if slow_first else (300, 100)
        for n in range(4 * before + 1):  # 4 s at one rate...
            pace.read(n, n * second // before)
        for m in range(1, after + 1):  # ...then a second at the other
            pace.read(4 * before + m, 4 * second + m * second // after)
        five_s, last_s = (4 * before + after) / 5, float(after)
        assert pace.per_second() == pytest.approx(max(five_s, last_s))
        expected = 1.2 * max(five_s, last_s) * 1 + 16
        assert pace.catch_up_reach(6 * second) == pytest.approx(expected)


def test_a_stream_not_read_for_a_second_starts_its_pace_afresh() -> None:
    second = 1_000_000_000
    step = second // 200
    for pause_ms, restarted in ((1000, True), (900, False)):
        pace = StreamPace(read_ns=0)
        for n in range(401):  # 200 frames/s for 2 s
            pace.read(n, n * step)
        resumed = 2 * second + pause_ms * 1_000_000
        pace.read(401, resumed)
        assert (pace.per_second() is None) is restarted
        if not restarted:
            continue
        # Unknown again (under 0.5 s of it): 4 000 frames/s.
        assert pace.catch_up_reach(resumed + second // 10) == pytest.approx(1.2 * 4000 * 0.1 + 16)
        for m in range(1, 100):
            pace.read(401 + m, resumed + m * step)
        assert pace.per_second() is None  # 0.495 s of it
        pace.read(501, resumed + 100 * step)
        assert pace.per_second() == pytest.approx(200.0)


def test_arrivals_count_only_when_their_counter_byte_follows_on() -> None:
    second = 1_000_000_000
    pace = StreamPace(read_ns=0)  # never read: counts from -1
    assert not pace.arrived(4)  # 5 past -1
    assert pace.arrived(0) and pace.arrived(3)
    assert not pace.arrived(3)  # a duplicate of the last counted
    assert not pace.arrived(8)  # 5 past
    assert not pace.arrived(2)  # behind
    assert pace.arrived(7)  # 4 past
    assert pace.counted == 3
    pace.read(10, 0)  # a reading: counted again from its counter byte
    assert pace.counted == 0 and not pace.arrived(10) and pace.arrived(11)

    # No more than the stream can have sent since it was last read.
    pace = StreamPace(read_ns=0)
    for n in range(200):
        assert pace.arrived(n)
    assert pace.count(0) == 16  # pace unknown: 4 000/s · 1.2 · 0 s + 16
    assert pace.count(second // 100) == 64  # 1.2 · 4 000 · 0.01 + 16
    assert pace.admits(1, second // 100, catch_up=False)
    assert pace.count(second) == 200
    assert not pace.admits(199, second, catch_up=False)  # freshness 198, from -1
    assert pace.admits(200, second, catch_up=False)
    # A never-read stream with more than 127 counted is not caught up at all.
    assert pace.may_catch_up(False, second) and not pace.may_catch_up(True, second)
    assert pace.may_catch_up(True, 0)


def test_peer_reads_nothing_behind_a_fixed_error_pattern() -> None:
    # Frame f verifies 256 frames behind (a stuck bit): 600-726 fail, 727-854
    # verify stale, 855 duplicate, 856 on would read 600 on. Every one of them
    # arrives without moving the stream, its counter byte 1 past the last
    # counted: counted, so the ordinary readings 256 behind are refused.
    clock = FakeClock()
    peer = offline_peer(clock)
    at_200_per_s(peer, clock, range(600))
    start = peer.mark()
    for f in range(600, 900):
        peer.receive(*pulse(f - 256))
        clock.advance(0.005)
    assert peer.since(start, "PulseSync") == []
    assert peer.counters.stale > 100 and peer.counters.duplicates >= 1
    assert peer.counters.paced_out >= 40 and peer.counters.held == 0


def test_a_burst_cannot_push_the_bound_past_the_stream_s_genuine_frames() -> None:
    clock = FakeClock()
    peer = offline_peer(clock)
    at_200_per_s(peer, clock, range(150))  # last 149
    replayed = pulse(100)
    injected = failing(0x200, 7, OFFLINE_SESSION)
    for _ in range(300):  # counter bytes that do not follow on: not counted
        peer.receive(*replayed)
        peer.receive(0x200, injected)
    # Bytes that do follow on, 200 of them within 10 ms: more than the stream
    # can have sent since it was last read (1.2 · 200/s · 15 ms + 16 = 19).
    for n in range(200):
        peer.receive(0x200, failing(0x200, 150 + n & 0xFF, OFFLINE_SESSION))
    clock.advance(0.01)
    start = peer.mark()
    peer.receive(*pulse(150))
    peer.receive(*pulse(151))
    assert [f.freshness for f in peer.since(start, "PulseSync")] == [150, 151]
    assert peer.counters.paced_out == 0


@pytest.mark.parametrize("failed", [127, 128])
def test_a_never_read_stream_whose_frames_keep_failing_is_not_caught_up(failed: int) -> None:
    clock = FakeClock()
    peer = offline_peer(clock)
    for n in range(failed):  # from the first: counter bytes 0, 1, ... (from -1)
        peer.receive(0x200, failing(0x200, n, OFFLINE_SESSION))
        clock.advance(1 / 300)
    start = peer.mark()
    peer.receive(*pulse(300))  # would be caught up (low 44 + 256) and held...
    peer.receive(*pulse(301))  # ...and confirmed by the next
    read = [f.freshness for f in peer.since(start, "PulseSync")]
    if failed == 127:
        assert read == [301] and peer.counters.held == 1
        return
    assert read == [] and peer.counters.held == 0
    # Its ordinary readings must be at least 128 frames on (from -1).
    peer.receive(*pulse(100))
    assert peer.counters.paced_out == 1
    peer.receive(*pulse(130))
    assert [f.freshness for f in peer.since(start, "PulseSync")] == [130]


def test_an_end_status_stale_against_the_first_counted_starts_the_count_again() -> None:
    peer = offline_peer(FakeClock())
    peer.receive(0x081, _status(100, None, 0))  # forged or corrupt, far ahead: 1st
    peer.receive(0x081, _status(20, None, 0))  # stale against it: 1st again
    assert peer.session_id == OFFLINE_SESSION
    peer.receive(0x081, _status(21, None, 0))  # new against 20: the 2nd
    assert peer.session_id is None and peer.inbox.session_ended_s is not None
    # Judged against the first one counted, not the latest.
    peer = offline_peer(FakeClock())
    for counter in (30, 150):  # 150 is new against 30: the 2nd
        peer.receive(0x081, _status(counter, None, 0))
    assert peer.session_id is None
    peer = offline_peer(FakeClock())
    for counter in (30, 160):  # 160 is stale against 30: 1st again
        peer.receive(0x081, _status(counter, None, 0))
    assert peer.session_id == OFFLINE_SESSION
    peer.receive(0x081, _status(161, None, 0))
    assert peer.session_id is None


class ScriptedPeer(HostPeer):
    """A peer whose Connects are answered by `script(counter byte)`, not by a device."""

    def __init__(
        self, script: Callable[[int], list[tuple[int, bytes]]], ack_timeout_s: float = 0.02
    ) -> None:
        super().__init__("/dev/null", ack_timeout_s=ack_timeout_s, max_retries=0)
        self.script = script

    def send_message(self, frame_id: int, message: bytes) -> None:
        assert frame_id == 0x0F0
        for answer in self.script(message[1]):
            self.receive(*answer)


def _connect_refusal(counter: int, acked_seq: int) -> tuple[int, bytes]:
    return frame(
        "CommandAck",
        counter,
        None,
        acked_id=0x0F0,
        acked_seq=acked_seq,
        code=Code.NOT_OWNER,
        detail=Detail.MESSAGE,
    )


def _challenge(nonce: int) -> tuple[int, bytes]:
    return frame("SessionChallenge", 3, None, host_nonce=nonce, challenge=0xABCD1234)


def test_peer_takes_a_connect_refusal_only_if_it_acks_its_connect_and_no_challenge_came() -> None:
    # Another node's refusal (acked_seq not our Connect's counter) is not ours.
    peer = ScriptedPeer(lambda c: [_connect_refusal(5, c + 1), _challenge(0x77)])
    assert peer.request_challenge(0x77) == 0xABCD1234
    with pytest.raises(AckTimeout):
        ScriptedPeer(lambda c: [_connect_refusal(5, c + 1)]).request_challenge(0x77)
    # Ours, but a challenge for our nonce wins over it...
    peer = ScriptedPeer(lambda c: [_connect_refusal(5, c), _challenge(0x77)])
    assert peer.request_challenge(0x77) == 0xABCD1234
    # ...even one that comes after it.
    late = ScriptedPeer(lambda c: [_connect_refusal(5, c)], ack_timeout_s=1.0)
    timer = threading.Timer(0.01, lambda: late.receive(*_challenge(0x77)))
    timer.start()
    try:
        assert late.request_challenge(0x77) == 0xABCD1234
    finally:
        timer.join()
    # A challenge for another nonce does not.
    peer = ScriptedPeer(lambda c: [_connect_refusal(5, c), _challenge(0x78)])
    with pytest.raises(SessionRefused) as refused:
        peer.request_challenge(0x77)
    assert refused.value.ack.code == Code.NOT_OWNER and not refused.value.ack.bound
    # Matched by acked_seq, never by its counter: stale against the ack
    # stream (a NOT_CONNECTED ack at 50 before it), it is still taken.
    peer = ScriptedPeer(lambda c: [_connect_refusal(10, c)])
    peer.receive(*frame("CommandAck", 50, None, acked_id=0x103, code=Code.NOT_CONNECTED))
    with pytest.raises(SessionRefused):
        peer.request_challenge(0x77)
    assert peer.counters.stale == 0


def test_two_stale_session_less_frames_in_a_row_restart_the_stream() -> None:
    peer = offline_peer(FakeClock(), session_id=None)
    start = peer.mark()

    def feed(*counters: int) -> list[int]:
        mark = peer.mark()
        for counter in counters:
            peer.receive(*frame("SafetyStatus", counter, None))
        return [f.freshness for f in peer.since(mark, "SafetyStatus")]

    assert feed(100, 101) == [100, 101]
    # The device resets: its counters restart at 0. The second stale frame,
    # after the first, restarts the stream there.
    assert feed(0, 1, 2) == [1, 2]
    assert (peer.counters.stale, peer.counters.restarts) == (1, 1)
    # Not after the first (a replayed frame again, or an earlier one): no restart.
    assert feed(200, 200, 199) == []
    # A new frame between them: not in a row.
    assert feed(150, 3, 151) == [3]
    assert feed(152) == [152]  # in a row with 151, after it
    assert peer.counters.restarts == 2
    assert len(peer.since(start, "SafetyStatus")) == 6


def test_a_device_that_reset_after_the_session_ended_is_heard_again() -> None:
    peer = offline_peer(FakeClock())
    for counter in (90, 91):  # the device ended the session
        peer.receive(0x081, _status(counter, None, 0))
    assert peer.session_id is None
    start = peer.mark()
    for counter in (92, 0, 1, 2):  # then reset: its counters restart at 0
        peer.receive(0x081, _status(counter, None, 0))
    assert [f.freshness for f in peer.since(start, "DeviceStatus")] == [92, 1, 2]
    latest = peer.latest("DeviceStatus")
    assert latest is not None and latest.freshness == 2


def test_packing_refuses_values_the_bits_cannot_hold() -> None:
    with pytest.raises(CatalogError, match=r"SetChannel.current_ma raw 4096 outside 0..4095"):
        _word("SetChannel", channel=1, current_ma=4096)
    with pytest.raises(CatalogError, match="no signal"):
        _word("SetChannel", volts=1)
    with pytest.raises(CatalogError, match="every message has 8"):
        unpack_signals(BY_NAME["DeviceStatus"], bytes(7))
    samples = seal(0x600, _word("EmgSamples", channel=1, sample0=-32768, sample1=-1), 0, None)
    assert unpack_signals(BY_NAME["EmgSamples"], samples)["sample0"] == -32768
    assert unpack_signals(BY_NAME["EmgSamples"], samples)["sample1"] == -1


def test_safety_image_layout() -> None:
    config = walking_config()
    image = config.image()
    assert len(image) == 18 + 16 * 6 == 114
    assert image[0:2] == bytes([2, 6])
    assert int.from_bytes(image[2:4], "little") == config.heartbeat_timeout_ms
    assert int.from_bytes(image[12:14], "little") == config.min_double_stance_ms
    assert int.from_bytes(image[14:16], "little") == config.swing_window_ms
    assert image[16:18] == bytes([config.max_swing_share_pct, 0])
    quad_r = image[18 + 16 : 18 + 32]
    assert quad_r[0:2] == bytes([QUAD_R, 2])
    assert int.from_bytes(quad_r[2:4], "little") == round(QUAD_CEILING_MA * 10)
    assert int.from_bytes(quad_r[4:6], "little") == round(QUAD_STANCE_MIN_MA * 10)
    assert int.from_bytes(quad_r[6:8], "little") == round(QUAD_HOLD_MA * 10)
    data = chunks(image)
    assert len(data) == 29  # 114 bytes: 28 whole chunks and a half one
    assert data[3] == int.from_bytes(image[12:16], "little")
    assert chunks(b"\x01\x02\x03\x04\x05") == [0x04030201, 0x05]


def test_unwrap_device_time() -> None:
    assert unwrap_us([0xFFFF_FF00, 0x0000_0100, 0x0000_0050]) == [
        0xFFFF_FF00,
        0x1_0000_0100,
        0x1_0000_0050,
    ]


def test_peer_settings_outside_the_page_s_ranges_are_refused() -> None:
    with pytest.raises(ValueError, match=r"ack_timeout_s = 2.0 outside the page's 0.005-1.0"):
        HostPeer("/dev/null", ack_timeout_s=2.0)
    with pytest.raises(ValueError, match="max_retries = 6"):
        HostPeer("/dev/null", max_retries=6)
    with pytest.raises(ValueError, match=r"heartbeat_period_s = 0\.005"):
        HostPeer("/dev/null", heartbeat_period_s=0.005)


# -- the virtual device as a black box ---------------------------------------


class _Device:
    """``fes device --serial pty`` in a process of its own, in a folder of
    its own (its output files, its working directory)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.stdout_path = folder / "device.out"
        with self.stdout_path.open("w") as stdout, (folder / "device.err").open("w") as stderr:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "sim.device_main", "--serial", "pty"],
                stdout=stdout,
                stderr=stderr,
                cwd=folder,
            )

    def ready(self) -> str:
        """Its pty path, once it says READY."""
        deadline = time.monotonic() + READY_TIMEOUT_S
        while True:
            match = re.search(r"^READY serial:(\S+)$", self.stdout_path.read_text(), re.MULTILINE)
            if match:
                return match.group(1)
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(
                    f"device never became READY (exit {self.process.poll()}):"
                    f" {(self.folder / 'device.err').read_text()[-2000:]}"
                )
            time.sleep(0.02)

    def end(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


@pytest.fixture(scope="module")
def devices(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Callable[[], _Device]]:
    """A fresh device for each test, the next one started while the test
    before it runs: a device process takes about a second of CPU to import
    and answer, which each of this module's tests otherwise waited out in
    its set-up (issue 27). Each device is still a new process, power-on
    state and all; only its start is earlier."""
    ahead: list[_Device] = []

    def start() -> _Device:
        return _Device(tmp_path_factory.mktemp("device"))

    def take() -> _Device:
        device = ahead.pop() if ahead else start()
        ahead.append(start())
        return device

    yield take
    for device in ahead:
        device.end()


@pytest.fixture
def port(devices: Callable[[], _Device]) -> Iterator[str]:
    """A device that has not been used, its pty path; ended after the test."""
    device = devices()
    try:
        yield device.ready()
    finally:
        device.end()


@pytest.fixture
def peer(port: str) -> Iterator[HostPeer]:
    with HostPeer(
        port, ack_timeout_s=0.3, max_retries=3, heartbeat_period_s=HEARTBEAT_PERIOD_S
    ) as host:
        yield host


def assert_ack(ack: Ack, code: Code, detail: Detail = Detail.NONE, channel: int = 0) -> None:
    expected = (int(code), int(detail), channel)
    assert (ack.code, ack.detail, ack.detail_channel) == expected, ack.describe()


def configured(peer: HostPeer, config: SafetyConfig | None = None) -> SafetyConfig:
    """Open a session and store `config` (default: walking_config)."""
    config = walking_config() if config is None else config
    if peer.session_id is None:
        peer.connect()
    start = peer.mark()
    assert_ack(peer.store_safety_config(config.image()), Code.ACK)
    status = peer.wait_for(
        lambda r: r.name == "SafetyStatus" and r.signals["config_crc"] == config.crc(), 2.0, start
    )
    assert status is not None, f"no SafetyStatus with CRC 0x{config.crc():08X}"
    return config


def delivering(channel: int, current_dma: int) -> Callable[[Received], bool]:
    def match(frame: Received) -> bool:
        return (
            frame.name == "PulseSync"
            and frame.signals["channel"] == channel
            and frame.signals["current_ma"] == current_dma
        )

    return match


def standing(
    peer: HostPeer,
    quads_ma: tuple[float, float] = (60.0, 60.0),
    gluteals_ma: float = 40.0,
    frequency_hz: float = 50.0,
    *,
    until_delivered: bool = True,
) -> None:
    """Arm, STAND_UP, quadriceps (and gluteals) up, STANCE: the order the kernel allows."""
    assert_ack(peer.arm(True), Code.ACK)
    assert_ack(peer.set_phase(Phase.STAND_UP), Code.ACK)
    for channel, current in ((QUAD_L, quads_ma[0]), (QUAD_R, quads_ma[1])):
        assert_ack(peer.set_channel(channel, current, 300, frequency_hz), Code.ACK)
    for channel in (GLUTEAL_L, GLUTEAL_R):
        assert_ack(peer.set_channel(channel, gluteals_ma, 300, frequency_hz), Code.ACK)
    start = peer.mark()
    assert_ack(peer.set_phase(Phase.STANCE), Code.ACK)
    assert peer.wait_status(lambda s: s["phase"] == Phase.STANCE, 1.0, start) is not None
    if not until_delivered:
        return
    for channel, current in ((QUAD_L, quads_ma[0]), (QUAD_R, quads_ma[1])):
        at_demand = peer.wait_for(delivering(channel, round(current * 10)), 1.0, start)
        assert at_demand is not None, f"channel {channel} never delivered {current} mA"


def wait_status(
    peer: HostPeer, state: State, phase: Phase, timeout_s: float, start: int
) -> Received:
    status = peer.wait_status(
        lambda s: s["state"] == state and s["phase"] == phase, timeout_s, start
    )
    assert status is not None, f"no DeviceStatus {state.name}/{phase.name} within {timeout_s} s"
    return status


def test_version_1_connect_is_refused_as_in_the_worked_example(peer: HostPeer) -> None:
    # Four session-less commands first: their NOT_CONNECTED acks take the
    # device's session-less ack counters 0-3, so the refusal carries counter 4
    # and must be the page's frame byte for byte.
    for _ in range(4):
        ack = peer.set_channel(1, 0.0)
        assert_ack(ack, Code.NOT_CONNECTED, Detail.MESSAGE)
        assert not ack.bound
    start = peer.mark()
    peer.send_message(0x0F0, h("48 03 34 12 01 00 00 00"))
    refusal = peer.wait_ack(0x0F0, 3, 1.0, start)
    assert refusal is not None
    assert refusal.message == h("99 04 f0 00 03 07 0e 00")
    assert peer.session_id is None


def test_session_opens_and_a_retried_session_open_gets_the_same_ack(peer: HostPeer) -> None:
    start = peer.mark()
    challenge = peer.request_challenge(0x1234)
    answer = peer.wait_for(lambda r: r.name == "SessionChallenge", 1.0, start)
    assert answer is not None and not answer.bound
    assert answer.signals["host_nonce"] == 0x1234 and challenge != 0
    ack = peer.open_session(challenge)
    assert ack.bound and ack.message[1] == 0  # device CommandAck stream, freshness 0
    assert ack.message == seal(0x020, _word("CommandAck", acked_id=0x0F2), 0, challenge)
    status = peer.wait_status(lambda s: s["host_link_ok"] == 1, 1.0, start)
    assert status is not None and status.bound
    duplicates = peer.counters.duplicates
    again = peer.mark()
    peer.send_message(0x0F2, peer.last_session_open)
    deadline = time.monotonic() + 1.0
    while peer.counters.duplicates == duplicates and time.monotonic() < deadline:
        time.sleep(0.01)
    assert peer.counters.duplicates > duplicates  # the identical ack, dropped as a duplicate
    assert peer.wait_ack(0x0F2, 0, 0.2, again) is None
    assert_ack(
        peer.arm(False), Code.ACK
    )  # the session still commands: SessionOpen was not re-applied


def test_challenges_are_single_use_short_lived_and_bound_to_their_nonce(peer: HostPeer) -> None:
    first = peer.request_challenge(0x0001)
    second = peer.request_challenge(0x0002)
    assert first != second
    assert peer.request_challenge(0x0001) == first  # the same nonce: the same challenge
    with pytest.raises(SessionRefused) as wrong:
        peer.open_session(second ^ 0x10)
    assert_ack(wrong.value.ack, Code.BAD_SESSION, Detail.CHALLENGE)
    # Another nonce's Connect did not void the first challenge (the page:
    # bound to its nonce); once a session opens, the others open nothing.
    peer.open_session(first)
    assert_ack(peer.close_session(), Code.ACK)
    with pytest.raises(SessionRefused) as dropped:
        peer.open_session(second)
    assert_ack(dropped.value.ack, Code.BAD_SESSION, Detail.CHALLENGE)
    assert not dropped.value.ack.bound
    expiring = peer.request_challenge(0x0003)
    time.sleep(1.2)  # the page: a challenge lives 1 s
    with pytest.raises(SessionRefused) as expired:
        peer.open_session(expiring)
    assert_ack(expired.value.ack, Code.BAD_SESSION, Detail.CHALLENGE)
    used = peer.connect(0x0004)
    assert_ack(peer.close_session(), Code.ACK)
    with pytest.raises(SessionRefused) as replayed:
        peer.open_session(used)
    assert_ack(replayed.value.ack, Code.BAD_SESSION, Detail.CHALLENGE)
    # Protocol 3: the version travels in Connect only; a version-2 Connect is refused.
    with pytest.raises(SessionRefused) as version:
        peer.request_challenge(0x0005, protocol_version=2)
    assert_ack(version.value.ack, Code.BAD_VALUE, Detail.PROTOCOL_VERSION)


def test_safety_configuration_stored_and_confirmed_by_its_crc(peer: HostPeer) -> None:
    start = peer.mark()
    peer.connect()
    assert_ack(peer.arm(True), Code.NOT_CONFIGURED, Detail.STORE)
    assert_ack(peer.set_ceiling(QUAD_L, 50.0), Code.NOT_CONFIGURED, Detail.STORE)
    status = peer.wait_for(lambda r: r.name == "SafetyStatus", 2.0, start)
    assert status is not None
    assert (status.signals["config_state"], status.signals["config_crc"]) == (ConfigState.NONE, 0)
    config = configured(peer)
    start = peer.mark()
    status = peer.wait_for(lambda r: r.name == "SafetyStatus", 2.0, start)
    assert status is not None and status.bound
    assert status.signals["config_crc"] == crc32c(config.image())
    assert status.signals["config_state"] == ConfigState.VALID
    device = peer.wait_status(lambda s: True, 1.0, start)
    assert device is not None and not device.signals["error_flags"] & ErrorFlag.NO_VALID_CONFIG
    assert_ack(peer.arm(True), Code.ACK)
    assert_ack(
        peer.command("StoreBegin", region=0, length_bytes=114), Code.BAD_STATE, Detail.REGION
    )
    assert_ack(peer.arm(False), Code.ACK)


def test_refused_images_leave_the_stored_one(peer: HostPeer) -> None:
    config = configured(peer)
    image = config.image()
    assert_ack(
        peer.command("StoreBegin", region=9, length_bytes=114), Code.STORE_ERROR, Detail.REGION
    )
    assert_ack(
        peer.command("StoreBegin", region=0, length_bytes=115), Code.STORE_ERROR, Detail.LENGTH
    )
    assert_ack(
        peer.command("StoreWrite", region=0, chunk=0, data=0), Code.STORE_ERROR, Detail.REGION
    )
    assert_ack(peer.command("StoreBegin", region=0, length_bytes=len(image)), Code.ACK)
    assert_ack(
        peer.command("StoreWrite", region=0, chunk=29, data=0), Code.STORE_ERROR, Detail.CHUNK
    )
    assert_ack(peer.command("StoreWrite", region=0, chunk=0, data=chunks(image)[0]), Code.ACK)
    assert_ack(
        peer.command("StoreCommit", region=0, image_crc=crc32c(image)),
        Code.STORE_ERROR,
        Detail.IMAGE_INCOMPLETE,
    )
    # The commit discarded the staging: a commit now has nothing begun.
    assert_ack(
        peer.command("StoreCommit", region=0, image_crc=crc32c(image)),
        Code.STORE_ERROR,
        Detail.REGION,
    )
    assert_ack(peer.store_safety_config(image), Code.ACK)  # the same image again is fine
    assert_ack(peer.command("StoreBegin", region=0, length_bytes=len(image)), Code.ACK)
    for index, data in enumerate(chunks(image)):
        assert_ack(peer.command("StoreWrite", region=0, chunk=index, data=data), Code.ACK)
    assert_ack(
        peer.command("StoreCommit", region=0, image_crc=crc32c(image) ^ 1),
        Code.STORE_ERROR,
        Detail.IMAGE_CRC,
    )
    no_stance_min = with_record(config, replace(config.record(QUAD_R), stance_min_dma=0))
    assert_ack(
        peer.store_safety_config(no_stance_min.image()), Code.STORE_ERROR, Detail.STANCE_MIN, QUAD_R
    )
    bad_version = replace(config, format_version=3)
    assert_ack(
        peer.store_safety_config(bad_version.image()), Code.STORE_ERROR, Detail.IMAGE_VERSION
    )
    # A version-1 image (the layout before the swing bounds) is refused too.
    v1 = bytes([1]) + config.image()[1:12] + config.image()[18:]
    assert_ack(peer.store_safety_config(v1), Code.STORE_ERROR, Detail.IMAGE_VERSION)
    chained = replace(config, min_double_stance_ms=20)
    assert_ack(peer.store_safety_config(chained.image()), Code.STORE_ERROR, Detail.DOUBLE_STANCE)
    share_below_a_swing = replace(config, swing_window_ms=2000, max_swing_share_pct=10)
    assert_ack(
        peer.store_safety_config(share_below_a_swing.image()), Code.STORE_ERROR, Detail.SWING_SHARE
    )
    # Both within their own ranges, but ramp_down_ms < min_sit_down_ms.
    ramp_too_short = replace(config, ramp_down_ms=700, min_sit_down_ms=800)
    assert_ack(peer.store_safety_config(ramp_too_short.image()), Code.STORE_ERROR, Detail.RAMP_DOWN)
    start = peer.mark()
    status = peer.wait_for(lambda r: r.name == "SafetyStatus", 2.0, start)
    assert status is not None
    assert (status.signals["config_crc"], status.signals["config_state"]) == (
        config.crc(),
        ConfigState.VALID,
    )


def test_stand_up_with_pulse_sync_at_the_commanded_rate_and_sequence(peer: HostPeer) -> None:
    configured(peer)
    offset_us = 10_000
    assert_ack(peer.command("SetSequence", channel=QUAD_R, offset_us=offset_us), Code.ACK)
    # STAND_UP is not upright: a quadriceps below its stance minimum is allowed...
    assert_ack(peer.arm(True), Code.ACK)
    assert_ack(peer.set_phase(Phase.STAND_UP), Code.ACK)
    assert_ack(peer.set_channel(QUAD_L, 60.0, 300, 25.0), Code.ACK)
    assert_ack(peer.set_channel(QUAD_R, 20.0, 300, 25.0), Code.ACK)
    start = peer.mark()
    assert_ack(peer.set_phase(Phase.STANCE), Code.ACK)
    wait_status(peer, State.ARMED, Phase.STANCE, 1.0, start)
    time.sleep(1.2)
    left = pulses(peer.frames[start:], QUAD_L)
    right = pulses(peer.frames[start:], QUAD_R)
    # ...and entering STANCE raises it to the stance minimum at its rise rate
    # (it has not stood yet: "Output stage"), so from the second pulse on
    # (40 ms at 25 Hz covers the 20 mA climb) it is at least that.
    assert right and all(current >= round(QUAD_STANCE_MIN_MA * 10) for _, current in right[1:])
    assert left and all(current == 600 for _, current in left)
    period_us = 40_000  # 25 Hz
    for train in (left, right):
        intervals = [b[0] - a[0] for a, b in itertools.pairwise(train)]
        assert len(intervals) >= 20
        assert all(abs(i - period_us) <= DEVICE_LOOP_US for i in intervals), intervals
    # Sequencing: pulse k of QUAD_R at epoch + offset + k/f, QUAD_L at epoch + k/f.
    lag = (right[0][0] - left[0][0]) % period_us
    assert abs(lag - offset_us) <= DEVICE_LOOP_US


def test_kernel_refuses_what_the_page_says(peer: HostPeer) -> None:
    configured(peer)
    standing(peer)
    stance_min = QUAD_STANCE_MIN_MA
    assert_ack(
        peer.set_channel(QUAD_L, stance_min - 5.0, 300, 50.0),
        Code.STANCE_MIN,
        Detail.CURRENT,
        QUAD_L,
    )
    assert_ack(
        peer.set_channel(PERONEAL_L, 20.0, 300, 50.0), Code.PHASE_RULE, Detail.CURRENT, PERONEAL_L
    )
    assert_ack(peer.arm(False), Code.PHASE_RULE, Detail.PHASE)
    assert_ack(
        peer.set_ceiling(QUAD_L, QUAD_CEILING_MA + 10.0), Code.BAD_STATE, Detail.CEILING, QUAD_L
    )
    assert_ack(peer.set_ceiling(QUAD_L, stance_min - 1.0), Code.STANCE_MIN, Detail.CEILING, QUAD_L)
    assert_ack(
        peer.set_channel(QUAD_L, QUAD_CEILING_MA + 1.0, 300, 50.0),
        Code.ABOVE_CEILING,
        Detail.CURRENT,
        QUAD_L,
    )
    assert_ack(peer.set_channel(7, 0.0), Code.BAD_CHANNEL, Detail.CHANNEL, 7)
    assert_ack(peer.set_channel(QUAD_L, 401.0), Code.OUT_OF_RANGE, Detail.CURRENT, QUAD_L)
    assert_ack(
        peer.set_channel(QUAD_L, 60.0, 99, 50.0), Code.OUT_OF_RANGE, Detail.PULSE_WIDTH, QUAD_L
    )
    assert_ack(peer.set_phase(9), Code.BAD_VALUE, Detail.PHASE)
    assert_ack(peer.set_phase(Phase.STANDBY), Code.PHASE_RULE, Detail.PHASE)
    assert_ack(peer.set_phase(Phase.SWING_LEFT), Code.ACK)
    assert_ack(peer.set_phase(Phase.SWING_RIGHT), Code.PHASE_RULE, Detail.PHASE)
    assert_ack(
        peer.set_channel(PERONEAL_R, 20.0, 300, 50.0), Code.PHASE_RULE, Detail.CURRENT, PERONEAL_R
    )
    assert_ack(
        peer.command("SetEmgStream", channel_mask=1, sample_rate_hz=1234),
        Code.OUT_OF_RANGE,
        Detail.EMG_RATE,
    )
    assert_ack(peer.set_phase(Phase.STANCE), Code.ACK)
    # None of the NACKs changed anything: the quadriceps still get their 60 mA.
    start = peer.mark()
    time.sleep(0.2)
    for channel in (QUAD_L, QUAD_R):
        train = pulses(peer.frames[start:], channel)
        assert train and all(current == 600 for _, current in train)
    status = peer.wait_status(lambda s: True, 1.0, start)
    assert status is not None
    assert (status.signals["state"], status.signals["phase"]) == (State.ARMED, Phase.STANCE)


def test_dose_caps_are_r_m_s_and_charge_in_si_units(peer: HostPeer) -> None:
    # PERONEAL_L: charge cap 15 uC, r.m.s. cap 8 mA. The dose checks come
    # before "armed" in SetChannel's order, so a disarmed device answers
    # DISARMED exactly when the dose passes.
    configured(peer, dose_config())
    cases = [
        (60.0, 300, 20.0, Code.DOSE_LIMIT, Detail.CHARGE),  # 18 uC
        (60.0, 200, 50.0, Code.DISARMED, Detail.CURRENT),  # 12 uC, 6.0 mA rms
        (100.0, 140, 50.0, Code.DOSE_LIMIT, Detail.RMS),  # 14 uC, 8.4 mA rms
        (100.0, 120, 40.0, Code.DISARMED, Detail.CURRENT),  # 12 uC, 6.9 mA rms
    ]
    for current, width, frequency, code, detail in cases:
        ack = peer.set_channel(PERONEAL_L, current, width, frequency)
        assert_ack(ack, code, detail, PERONEAL_L)


def test_a_held_swing_is_ended_by_the_device_after_max_swing_ms(peer: HostPeer) -> None:
    config = configured(peer)
    standing(peer, frequency_hz=50.0)
    start = peer.mark()
    sent_s = time.monotonic()
    assert_ack(peer.set_phase(Phase.SWING_LEFT), Code.ACK)
    assert_ack(peer.set_channel(PERONEAL_L, 30.0, 300, 50.0), Code.ACK)
    assert_ack(peer.set_channel(QUAD_L, 20.0, 300, 50.0), Code.ACK)  # the swing leg's quadriceps
    ended = peer.wait_status(
        lambda s: (
            s["phase"] == Phase.STANCE and bool(s["error_flags"] & ErrorFlag.DEVICE_ENDED_SWING)
        ),
        config.max_swing_ms / 1000 + WALL_MARGIN_S,
        start,
    )
    assert ended is not None, "the device did not end the swing"
    # Causal lower bound: the device started the swing after it was sent.
    assert ended.t_host_s - sent_s >= config.max_swing_ms / 1000 - 0.005
    assert ended.signals["state"] == State.ARMED
    time.sleep(0.3)
    peroneal = pulses(peer.frames[start:], PERONEAL_L)
    assert peroneal and peroneal[0][1] > 0
    on = [t for t, current in peroneal if current > 0]
    # On at or after the swing's start, off within one 50 Hz period of its end
    # (30 mA falls at 2000 mA/s in 15 ms).
    assert on[-1] - on[0] <= config.max_swing_ms * 1000 + 20_000
    quad = pulses(peer.frames[start:], QUAD_L)
    assert min(c for _, c in quad) == 200  # lowered in its own swing
    assert quad[-1][1] == 600  # back to its demand before the swing
    assert_ack(peer.set_phase(Phase.SWING_RIGHT), Code.ACK)  # a new swing from STANCE is fine


def test_sit_down_is_no_quicker_than_the_stored_minimum(peer: HostPeer) -> None:
    config = configured(peer)
    standing(peer, quads_ma=(60.0, 60.0), gluteals_ma=0.0)
    assert_ack(peer.set_phase(Phase.SIT_DOWN), Code.ACK)
    # detail_channel: the first standing channel still asked for current.
    assert_ack(peer.set_phase(Phase.STANDBY), Code.PHASE_RULE, Detail.CURRENT, QUAD_L)
    start = peer.mark()
    sent_s = time.monotonic()
    for channel in (QUAD_L, QUAD_R):
        assert_ack(peer.set_channel(channel, 0.0, 300, 50.0), Code.ACK)
    assert_ack(peer.set_phase(Phase.STANDBY), Code.ACK)  # acknowledged at once...
    # ...but STANDBY only once the outputs reached 0, falling at no more than
    # hold / min_sit_down_ms: 60 mA at 50 mA per 0.5 s takes 0.6 s.
    fall_s = 60.0 / (QUAD_HOLD_MA / (config.min_sit_down_ms / 1000))
    done = wait_status(peer, State.ARMED, Phase.STANDBY, fall_s + WALL_MARGIN_S, start)
    assert done.t_host_s - sent_s >= fall_s - 0.025  # a device loop and a 0.1 mA step
    sitting = peer.wait_status(lambda s: s["phase"] == Phase.SIT_DOWN, 0.0, start)
    assert sitting is not None and sitting.t_host_s < done.t_host_s
    max_fall_dma_per_us = QUAD_HOLD_MA * 10 / (config.min_sit_down_ms * 1000)
    for channel in (QUAD_L, QUAD_R):
        train = pulses(peer.frames[start:], channel)
        assert len(train) >= 25
        # Over every window of 100 ms or more, allowing DEVICE_LAG_US: a device
        # that fell at its 2000 mA/s fall rate would exceed this tenfold.
        for i, (t0, c0) in enumerate(train):
            for t1, c1 in train[i + 5 :]:
                allowed = max_fall_dma_per_us * (t1 - t0 + DEVICE_LAG_US) + 1
                assert c0 - c1 <= allowed, (t0, c0, t1, c1)
    assert_ack(peer.arm(False), Code.ACK)


def _fallback_session(peer: HostPeer) -> SafetyConfig:
    config = configured(peer, walking_config(heartbeat_timeout_ms=500))
    # Quadriceps above their hold level: the first step below 60 mA marks the
    # fallback's start on the device clock.
    standing(peer, quads_ma=(60.0, 60.0), gluteals_ma=40.0, frequency_hz=50.0)
    return config


def test_link_loss_holds_then_ramps_then_disarms(peer: HostPeer) -> None:
    config = _fallback_session(peer)
    time.sleep(0.1)
    start = peer.mark()
    peer.heartbeats_enabled = False
    time.sleep(HEARTBEAT_PERIOD_S * 2)
    last_heartbeat_s = peer.last_heartbeat_sent_s
    assert last_heartbeat_s is not None
    timeout_s = config.heartbeat_timeout_ms / 1000
    grace_s, ramp_s = config.grace_ms / 1000, config.ramp_down_ms / 1000
    hold = wait_status(
        peer, State.FALLBACK_HOLD, Phase.STANCE, timeout_s + WALL_MARGIN_S + 0.5, start
    )
    assert hold.t_host_s - last_heartbeat_s >= timeout_s - 0.005
    assert hold.t_host_s - last_heartbeat_s <= timeout_s + WALL_MARGIN_S
    assert not hold.bound and hold.signals["host_link_ok"] == 0
    assert hold.signals["error_flags"] & ErrorFlag.HOST_LINK_LOST
    ramp = wait_status(peer, State.FALLBACK_RAMP, Phase.SIT_DOWN, grace_s + WALL_MARGIN_S, start)
    done = wait_status(peer, State.DISARMED, Phase.STANDBY, ramp_s + WALL_MARGIN_S, start)
    assert done.t_host_s - last_heartbeat_s >= timeout_s + grace_s + ramp_s - 0.005
    assert ramp.t_host_s < done.t_host_s
    assert peer.session_id is None and peer.inbox.session_ended_s is not None

    hold_dma = round(QUAD_HOLD_MA * 10)
    quad = pulses(peer.frames[start:], QUAD_L)
    fallback_start = next(t for t, current in quad if current < 600)
    ramp_start = next(t for t, current in quad if t > fallback_start and current < hold_dma)
    last_on = max(t for t, current in quad if current > 0)
    period_us = 20_000  # 50 Hz
    grace_error_us = (ramp_start - fallback_start) - config.grace_ms * 1000
    assert abs(grace_error_us) <= period_us + DEVICE_LAG_US
    assert abs((last_on - ramp_start) - config.ramp_down_ms * 1000) <= 2 * period_us + DEVICE_LAG_US
    plateau = [c for t, c in quad if fallback_start + 150_000 < t < ramp_start]
    assert plateau and all(c == hold_dma for c in plateau)
    for t, current in quad:
        if ramp_start <= t <= last_on:
            elapsed = t - (ramp_start - period_us / 2)
            expected = hold_dma * (1 - elapsed / (config.ramp_down_ms * 1000))
            assert (
                abs(current - expected)
                <= hold_dma * (period_us + DEVICE_LAG_US) / (config.ramp_down_ms * 1000) + 2
            )
    gluteal = pulses(peer.frames[start:], GLUTEAL_L)
    assert round(GLUTEAL_HOLD_MA * 10) in {c for _, c in gluteal}
    assert not [p for p in pulses(peer.frames[start:], PERONEAL_L) if p[1] > 0]
    after = peer.mark()
    time.sleep(0.3)
    assert not [f for f in peer.frames[after:] if f.name == "PulseSync" and f.signals["current_ma"]]


def test_a_new_session_takes_over_the_fallback_without_a_jump(port: str) -> None:
    first = HostPeer(port, ack_timeout_s=0.3, max_retries=3, heartbeat_period_s=HEARTBEAT_PERIOD_S)
    with first:
        old_session = first.connect()
        config = _fallback_session(first)
        first.heartbeats_enabled = False
        hold = wait_status(first, State.FALLBACK_HOLD, Phase.STANCE, 0.5 + WALL_MARGIN_S, 0)
        assert hold is not None
    with HostPeer(
        port, ack_timeout_s=0.3, max_retries=3, heartbeat_period_s=HEARTBEAT_PERIOD_S
    ) as second:
        new_session = second.connect()
        assert new_session != old_session
        # During the fallback only Arm(1) (and lowering a ceiling) is taken.
        assert_ack(second.arm(False), Code.BAD_STATE, Detail.MESSAGE)
        assert_ack(second.set_phase(Phase.STANCE), Code.BAD_STATE, Detail.MESSAGE)
        # "any current during a fallback": 0 mA included.
        zero = second.set_channel(PERONEAL_L, 0.0, 300, 50.0)
        assert_ack(zero, Code.BAD_STATE, Detail.MESSAGE)
        start = second.mark()
        assert_ack(second.arm(True), Code.ACK)
        status = second.wait_status(lambda s: s["state"] == State.ARMED, 1.0, start)
        assert status is not None and status.signals["phase"] == Phase.STANCE
        assert status.bound
        time.sleep(config.grace_ms / 1000 + 0.3)  # past when the fallback would have ramped
        # Demands = the fallback's present outputs: the quadriceps keep what
        # they had when the new owner armed (the hold or the way down to it).
        quad = pulses(second.frames, QUAD_L)
        max_step = QUAD_HOLD_MA * 10 / (config.min_sit_down_ms / 1000) / 50 + 1  # per 50 Hz pulse
        assert quad and all(a[1] - b[1] <= max_step for a, b in itertools.pairwise(quad))
        after_arm = [c for t, c in pulses(second.frames[start:], QUAD_L)]
        assert after_arm and all(c == after_arm[-1] for c in after_arm[3:])
        assert round(QUAD_HOLD_MA * 10) <= after_arm[-1] <= 600
        latest = second.latest("DeviceStatus")
        assert latest is not None and latest.signals["state"] == State.ARMED
        assert_ack(second.set_channel(QUAD_L, 55.0, 300, 50.0), Code.ACK)
        # A command of the old session verifies neither way: dropped, no ack.
        before = second.mark()
        stale = seal(0x103, _word("Arm", armed=0), 100, old_session)
        second.send_message(0x103, stale)
        assert second.wait_ack(0x103, 100, 0.5, before) is None
        flags = second.wait_status(
            lambda s: bool(s["error_flags"] & ErrorFlag.FOREIGN_FRAMES), 1.0, before
        )
        assert flags is not None


def test_only_the_owner_commands_and_anyone_can_stop(peer: HostPeer) -> None:
    configured(peer)
    # The peer holds the session and plays another host here: the device's
    # session-less answers are frames the page's host does not use in its
    # session (Sessions 7a and 8), so they are looked for among the unused.
    with pytest.raises(SessionRefused) as refused:
        peer.request_challenge(0x4242, unused_too=True)
    assert refused.value.ack.code == Code.NOT_OWNER and not refused.value.ack.bound
    start = peer.mark()
    session_less = seal(0x103, _word("Arm", armed=1), 9, None)
    peer.send_message(0x103, session_less)
    ack = peer.wait_ack(0x103, 9, 1.0, start, unused_too=True)
    assert ack is not None and ack.code == Code.NOT_OWNER and not ack.bound
    # "In a session our host uses a session-less CommandAck only if it acks
    # an EmergencyStop": the session's own view never had it.
    assert peer.wait_ack(0x103, 9, 0.0, start) is None
    assert peer.session_id is not None
    latest = peer.latest("DeviceStatus")
    assert latest is not None and latest.signals["state"] == State.DISARMED
    # EmergencyStop from anyone (session-less) is honoured, but not by the owner.
    start = peer.mark()
    counters = peer.emergency_stop(EstopSource.WALKER, bound=False)
    wait_status(peer, State.ESTOP, Phase.STANDBY, 1.0, start)
    acks = [peer.wait_ack(0x010, c, 1.0, start) for c in counters]
    assert acks and all(a is not None and a.ok and not a.bound for a in acks)  # as it came
    safety = peer.wait_for(lambda r: r.name == "SafetyStatus", 2.0, start)
    # Another's stop, unless the first copy's 8-bit CRC happens to verify
    # bound to this session too (1 in 256 sessions).
    first = seal(0x010, _word("EmergencyStop", source=EstopSource.WALKER), counters[0], None)
    session = peer.session_id
    assert session is not None
    claimed = claims_session(0x010, first, session)
    assert safety is not None and safety.signals["estop_by_owner"] == int(claimed)
    status = peer.latest("DeviceStatus")
    assert status is not None and status.signals["estop_source"] == EstopSource.WALKER
    assert_ack(peer.command("ResetEmergencyStop", confirm=0x5A), Code.ACK)


def test_emergency_stop_while_standing_and_its_reset(peer: HostPeer) -> None:
    configured(peer)
    standing(peer)
    start = peer.mark()
    counters = peer.emergency_stop(EstopSource.CONSOLE)
    acks = [peer.wait_ack(0x010, counter, 1.0, start) for counter in counters]
    assert all(a is not None and a.ok for a in acks)
    # Sent bound, session-less, bound; each acked as it came, and the
    # session-less ack of an EmergencyStop is used in the session.
    assert [a is not None and a.bound for a in acks] == [True, False, True]
    stopped = wait_status(peer, State.ESTOP, Phase.STANDBY, 1.0, start)
    assert stopped.signals["estop_source"] == EstopSource.CONSOLE
    assert stopped.signals["error_flags"] & ErrorFlag.ESTOP_LATCHED
    safety = peer.wait_for(
        lambda r: r.name == "SafetyStatus" and r.signals["estop_by_owner"] == 1, 2.0, start
    )
    assert safety is not None
    after = peer.mark()
    time.sleep(0.2)
    assert not [f for f in peer.frames[after:] if f.name == "PulseSync" and f.signals["current_ma"]]
    assert_ack(peer.arm(True), Code.ESTOP_LATCHED, Detail.MESSAGE)
    assert_ack(
        peer.set_channel(QUAD_L, 50.0, 300, 50.0), Code.ESTOP_LATCHED, Detail.CURRENT, QUAD_L
    )
    assert_ack(peer.set_phase(Phase.STAND_UP), Code.ESTOP_LATCHED, Detail.PHASE)
    # Arm(0) is taken but the e-stop stays latched: the state stays ESTOP (the
    # page's defaults table says "DISARMED (an e-stop stays latched)").
    disarm = peer.mark()
    assert_ack(peer.arm(False), Code.ACK)
    assert peer.wait_status(lambda s: s["state"] != State.ESTOP, 0.2, disarm) is None
    assert_ack(peer.command("ResetEmergencyStop", confirm=0x11), Code.BAD_VALUE, Detail.CONFIRM)
    start = peer.mark()
    assert_ack(peer.command("ResetEmergencyStop", confirm=0x5A), Code.ACK)
    reset = wait_status(peer, State.DISARMED, Phase.STANDBY, 1.0, start)
    assert not reset.signals["error_flags"] & ErrorFlag.ESTOP_LATCHED
    assert_ack(peer.command("ResetEmergencyStop", confirm=0x5A), Code.BAD_STATE, Detail.MESSAGE)
    assert_ack(peer.arm(True), Code.ACK)


@pytest.mark.parametrize("heard_before", [True, False], ids=["after-pulses", "before-any"])
def test_telemetry_survives_a_one_way_outage_of_more_than_256_frames(
    peer: HostPeer, heard_before: bool
) -> None:
    configured(peer)
    if not heard_before:
        # The stream's first frames are lost too: the page's "no last" row
        # alone (high bits 0) cannot recover from this.
        peer.deaf_to = frozenset({0x200})
    # 4 channels at 50 Hz: 200 PulseSync/s
    standing(peer, frequency_hz=50.0, until_delivered=heard_before)
    if heard_before:
        # Long enough for the peer to measure the stream's pace (tests/doc_peer/
        # pace.py): the catch-up then has to pass the page's pace bound too.
        time.sleep(1.0)
    peer.deaf_to = frozenset({0x200})
    time.sleep(2.0)  # about 400 PulseSync lost: beyond one wrap of the counter byte
    start = peer.mark()
    crc_failures = peer.counters.crc_failures
    peer.deaf_to = frozenset()
    assert peer.wait_for(lambda r: r.name == "PulseSync", 1.0, start) is not None
    time.sleep(0.3)
    received = peer.since(start, "PulseSync")
    assert len(received) >= 40 and all(f.bound for f in received)
    assert received[0].freshness >= 256
    assert [f.freshness for f in received] == list(
        range(received[0].freshness, received[0].freshness + len(received))
    )
    assert peer.counters.crc_failures == crc_failures
    # The first frame after the outage was held, not used (page: "the outage
    # then costs one frame more").
    assert peer.counters.held >= 1
    assert peer.session_id is not None
    assert_ack(peer.set_channel(QUAD_L, 55.0, 300, 50.0), Code.ACK)


def test_lowering_a_ceiling_lowers_the_stored_hold_level_with_it(peer: HostPeer) -> None:
    config = configured(peer)
    start = peer.mark()
    assert_ack(peer.arm(True), Code.ACK)
    assert_ack(peer.set_ceiling(QUAD_L, 45.0), Code.ACK)  # below the 50 mA hold level
    lowered = with_record(config, replace(config.record(QUAD_L), ceiling_dma=450, hold_dma=450))
    status = peer.wait_for(
        lambda r: r.name == "SafetyStatus" and r.signals["config_crc"] != config.crc(), 1.0, start
    )
    assert status is not None and status.signals["config_crc"] == lowered.crc()
    assert_ack(
        peer.set_channel(QUAD_L, 46.0, 300, 50.0), Code.ABOVE_CEILING, Detail.CURRENT, QUAD_L
    )


def test_a_lost_ack_is_recovered_by_resending_the_identical_frame(peer: HostPeer) -> None:
    peer.connect()
    first = peer.arm(False)
    first_ack = peer.latest("CommandAck")
    assert first.ok and first_ack is not None
    peer.drop_acks = 1
    retries = peer.counters.retries
    start = peer.mark()
    assert_ack(peer.set_channel(QUAD_L, 0.0, 250, 30.0), Code.ACK)
    assert peer.counters.retries >= retries + 1  # more if the machine is slow
    # The device answered the retry with the identical ack (the next freshness
    # of its ack stream), not with a second one for a second application.
    acks = peer.since(start, "CommandAck")
    assert [a.freshness for a in acks] == [first_ack.freshness + 1]
    assert_ack(peer.arm(False), Code.ACK)
    latest = peer.latest("CommandAck")
    assert latest is not None and latest.freshness == first_ack.freshness + 2
    status = peer.wait_for(
        lambda r: r.name == "ChannelStatus" and r.signals["channel"] == QUAD_L, 1.0, start
    )
    assert status is not None
    assert (status.signals["pulse_width_us"], status.signals["frequency_hz"]) == (250, 300)


def test_unknown_commands_suppressor_and_emg_budget(peer: HostPeer) -> None:
    session = peer.connect()
    start = peer.mark()
    # An id in 0x100-0x17F the device does not know: UNSUPPORTED, sealed for the owner.
    freshness = peer.reserve_command_freshness()
    peer.send_tagged(0x150, seal(0x150, 0, freshness, session), freshness)
    unsupported = peer.wait_ack(0x150, freshness & 0xFF, 1.0, start)
    assert unsupported is not None and unsupported.bound
    assert unsupported.code == Code.UNSUPPORTED
    assert_ack(peer.arm(False), Code.ACK)  # the NACK consumed its number, the next one works
    suppressor = peer.command("SetSuppressor", blank_us=499, end_margin_us=1450, enabled=1)
    assert_ack(suppressor, Code.OUT_OF_RANGE, Detail.BLANK)
    suppressor = peer.command("SetSuppressor", blank_us=1200, end_margin_us=5001, enabled=1)
    assert_ack(suppressor, Code.OUT_OF_RANGE, Detail.END_MARGIN)
    start = peer.mark()
    assert_ack(
        peer.command("SetSuppressor", blank_us=1200, end_margin_us=1500, enabled=1), Code.ACK
    )
    status = peer.wait_for(lambda r: r.name == "SuppressorStatus", 1.0, start)
    assert status is not None
    assert dict(status.signals) == {"blank_us": 1200, "end_margin_us": 1500, "enabled": 1}
    emg = peer.command("SetEmgStream", channel_mask=1, sample_rate_hz=1500)  # not a divisor
    assert_ack(emg, Code.OUT_OF_RANGE, Detail.EMG_RATE)
    emg = peer.command("SetEmgStream", channel_mask=0x40, sample_rate_hz=1000)  # channel 7
    assert_ack(emg, Code.BAD_CHANNEL, Detail.EMG_CHANNELS)
    # The device budgets EMG for its default 115 200-baud line ("refused at
    # any rate >= 1 kHz"), whatever baud rate the host set on the pty.
    emg = peer.command("SetEmgStream", channel_mask=1, sample_rate_hz=1000)
    assert_ack(emg, Code.BAD_VALUE, Detail.EMG_RATE)
    assert_ack(peer.command("SetEmgStream", channel_mask=0, sample_rate_hz=0), Code.ACK)


def _store_faults(config: SafetyConfig) -> list[tuple[str, SafetyConfig, Detail, int]]:
    """(what, image, detail, detail_channel) for each rule of the page's configuration tables."""
    r = config.record
    return [
        (
            "five channel records",
            replace(config, channels=config.channels[:5]),
            Detail.CHANNEL_COUNT,
            0,
        ),
        (
            "channel 5 twice",
            replace(config, channels=(*config.channels[:5], replace(r(6), channel=5))),
            Detail.CHANNEL_COUNT,
            0,
        ),
        ("role 7", with_record(config, replace(r(6), role=7)), Detail.ROLE, 6),
        ("ceiling 401 mA", with_record(config, replace(r(1), ceiling_dma=4010)), Detail.CEILING, 1),
        (
            "stance minimum above the ceiling",
            with_record(config, replace(r(1), stance_min_dma=1100)),
            Detail.STANCE_MIN,
            1,
        ),
        (
            "a peroneal stance minimum",
            with_record(config, replace(r(3), stance_min_dma=10)),
            Detail.ROLE,
            3,
        ),
        (
            "hold below the stance minimum",
            with_record(config, replace(r(1), hold_dma=300)),
            Detail.HOLD_CURRENT,
            1,
        ),
        (
            "a gluteal hold of 0",
            with_record(config, replace(r(5), hold_dma=0)),
            Detail.HOLD_CURRENT,
            5,
        ),
        ("a peroneal hold", with_record(config, replace(r(3), hold_dma=10)), Detail.ROLE, 3),
        (
            "rise 0 mA/s",
            with_record(config, replace(r(1), max_rise_ma_per_s=0)),
            Detail.RISE_RATE,
            1,
        ),
        (
            "fall 20 001 mA/s",
            with_record(config, replace(r(1), max_fall_ma_per_s=20_001)),
            Detail.FALL_RATE,
            1,
        ),
        ("r.m.s. 50.01 mA", with_record(config, replace(r(1), max_rms_cma=5001)), Detail.RMS, 1),
        ("charge 0", with_record(config, replace(r(1), max_charge_cuc=0)), Detail.CHARGE, 1),
        (
            "heartbeat timeout 49 ms",
            replace(config, heartbeat_timeout_ms=49),
            Detail.HEARTBEAT_TIMEOUT,
            0,
        ),
        ("grace 10 001 ms", replace(config, grace_ms=10_001), Detail.GRACE, 0),
        ("max swing 199 ms", replace(config, max_swing_ms=199), Detail.MAX_SWING, 0),
        ("min sit-down 499 ms", replace(config, min_sit_down_ms=499), Detail.MIN_SIT_DOWN, 0),
    ]


def test_every_configuration_rule_names_its_field_and_channel(peer: HostPeer) -> None:
    config = configured(peer)
    assert_ack(
        peer.command("StoreBegin", region=0, length_bytes=0), Code.STORE_ERROR, Detail.LENGTH
    )
    mismatches = []
    for what, image, detail, channel in _store_faults(config):
        ack = peer.store_safety_config(image.image())
        if (ack.code, ack.detail, ack.detail_channel) != (Code.STORE_ERROR, detail, channel):
            mismatches.append(f"{what}: {ack.describe()}")
    assert not mismatches
    # A role on two channels is refused as well; the page does not say which
    # channel detail_channel then names.
    twice = with_record(config, replace(config.record(6), role=Role.GLUTEAL_L))
    ack = peer.store_safety_config(twice.image())
    assert (ack.code, ack.detail) == (Code.STORE_ERROR, Detail.ROLE)
    start = peer.mark()
    status = peer.wait_for(lambda r: r.name == "SafetyStatus", 2.0, start)
    assert status is not None and status.signals["config_crc"] == config.crc()


def test_standing_needs_both_quadriceps_configured(peer: HostPeer) -> None:
    base = walking_config()
    no_quad_r = with_record(
        base, replace(base.record(QUAD_R), role=Role.NONE, stance_min_dma=0, hold_dma=0)
    )
    configured(peer, no_quad_r)
    assert_ack(peer.set_phase(Phase.STAND_UP), Code.DISARMED, Detail.PHASE)
    assert_ack(peer.arm(True), Code.ACK)  # seated stimulation needs no quadriceps
    assert_ack(peer.set_phase(Phase.STAND_UP), Code.NOT_CONFIGURED, Detail.ROLE)


def test_stand_up_needs_the_peronei_off(peer: HostPeer) -> None:
    configured(peer)
    assert_ack(peer.arm(True), Code.ACK)
    assert_ack(peer.set_channel(PERONEAL_L, 20.0, 300, 50.0), Code.ACK)  # seated: allowed
    assert_ack(peer.set_phase(Phase.STAND_UP), Code.PHASE_RULE, Detail.CURRENT, PERONEAL_L)
    assert_ack(peer.set_channel(PERONEAL_L, 0.0, 300, 50.0), Code.ACK)
    assert_ack(peer.set_phase(Phase.STAND_UP), Code.ACK)


def test_a_swing_waits_until_the_other_peroneal_output_is_0(peer: HostPeer) -> None:
    base = walking_config()
    slow = with_record(base, replace(base.record(PERONEAL_L), max_fall_ma_per_s=10))
    configured(peer, slow)
    standing(peer)
    assert_ack(peer.set_phase(Phase.SWING_LEFT), Code.ACK)
    assert_ack(peer.set_channel(PERONEAL_L, 30.0, 300, 50.0), Code.ACK)
    assert peer.wait_for(delivering(PERONEAL_L, 300), 1.0) is not None
    assert_ack(peer.set_phase(Phase.STANCE), Code.ACK)  # demand 0, output falls at 10 mA/s
    # detail_channel: the peroneal still on.
    assert_ack(peer.set_phase(Phase.SWING_RIGHT), Code.PHASE_RULE, Detail.CURRENT, PERONEAL_L)
    start = peer.mark()
    time.sleep(0.2)
    falling = pulses(peer.frames[start:], PERONEAL_L)
    assert falling and 0 < falling[-1][1] < 300


def test_a_ceiling_under_a_standing_output_is_refused(peer: HostPeer) -> None:
    configured(peer)
    standing(peer)
    start = peer.mark()
    # "Ceilings": standing, a ceiling below the channel's output is refused; it
    # would cut the output at once, past the stored rates.
    assert_ack(peer.set_ceiling(QUAD_L, 45.0), Code.PHASE_RULE, Detail.CEILING, QUAD_L)
    time.sleep(0.15)
    train = pulses(peer.frames[start:], QUAD_L)
    assert train and all(current > 450 for _, current in train), "nothing changed"


def test_link_loss_while_seated_cuts_the_outputs_and_disarms(peer: HostPeer) -> None:
    configured(peer)
    assert_ack(peer.arm(True), Code.ACK)
    assert_ack(peer.set_channel(PERONEAL_L, 20.0, 300, 50.0), Code.ACK)
    assert peer.wait_for(delivering(PERONEAL_L, 200), 1.0) is not None
    start = peer.mark()
    peer.heartbeats_enabled = False
    status = peer.wait_status(lambda s: s["host_link_ok"] == 0, 0.3 + WALL_MARGIN_S + 0.5, start)
    assert status is not None
    assert (status.signals["state"], status.signals["phase"]) == (State.DISARMED, Phase.STANDBY)
    assert not [
        f for f in peer.since(start, "DeviceStatus") if f.signals["state"] == State.FALLBACK_HOLD
    ]
    after = peer.mark()
    time.sleep(0.2)
    assert not [f for f in peer.since(after, "PulseSync") if f.signals["current_ma"]]


def challenge_for(host_nonce: int) -> Callable[[Received], bool]:
    def match(frame: Received) -> bool:
        return frame.name == "SessionChallenge" and frame.signals["host_nonce"] == host_nonce

    return match


def test_the_device_answers_session_less_frames_whatever_their_counter(peer: HostPeer) -> None:
    # The page applies the receiver rule to session-less streams at both ends;
    # the device does not judge a host's session-less counters: a Connect or a
    # session-less command that repeats or goes back is answered as new. That
    # is what a new host starting its counters at 0 needs (see the report).
    for counter, nonce in ((5, 0x1111), (5, 0x2222), (3, 0x3333)):
        start = peer.mark()
        word = _word("Connect", host_nonce=nonce, protocol_version=3)
        peer.send_message(0x0F0, seal(0x0F0, word, counter, None))
        answer = peer.wait_for(challenge_for(nonce), 1.0, start)
        assert answer is not None, f"no challenge for counter {counter}"
    for counter in (9, 9, 8):
        start = peer.mark()
        peer.send_message(0x103, seal(0x103, _word("Arm", armed=1), counter, None))
        ack = peer.wait_ack(0x103, counter, 1.0, start)
        assert ack is not None and ack.code == Code.NOT_CONNECTED


def test_host_link_lost_flag_stays_set_since_power_on(peer: HostPeer) -> None:
    configured(peer)
    start = peer.mark()
    peer.heartbeats_enabled = False
    lost = peer.wait_status(
        lambda s: bool(s["error_flags"] & ErrorFlag.HOST_LINK_LOST),
        0.3 + WALL_MARGIN_S + 0.5,
        start,
    )
    assert lost is not None
    peer.heartbeats_enabled = True
    start = peer.mark()
    peer.connect()
    status = peer.wait_status(lambda s: s["host_link_ok"] == 1, 1.0, start)
    assert status is not None
    assert status.signals["error_flags"] & ErrorFlag.HOST_LINK_LOST


def test_the_host_declares_the_device_lost_without_new_status(peer: HostPeer) -> None:
    peer.connect()
    start = peer.mark()
    assert peer.wait_status(lambda s: True, 1.0, start) is not None
    assert not peer.device_lost()
    peer.deaf = True
    time.sleep(0.4)  # the page's device timeout is 250 ms
    assert peer.device_lost()
    peer.deaf = False
    start = peer.mark()
    assert peer.wait_status(lambda s: True, 1.0, start) is not None
    assert not peer.device_lost()
