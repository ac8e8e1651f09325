"""The host's receive path as a pure verifier (hal/link_verifier.py): one
frame in, ``Accepted`` or ``Dropped(reason)`` out, no I/O, no thread.

The hostile-peer findings it was hardened against are pinned through the
link in tests/test_e2e_attack*.py and tests/test_e2e_catch_up.py; here the
verifier's own contract, and two properties over random frames: a frame
that is dropped never changes the session state (which session, where each
stream was last read), and one that is accepted moves its own stream only."""

from __future__ import annotations

import dataclasses
import logging

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.auth import VIRTUAL_DEVICE_KEY
from hal.catalog import load_catalog
from hal.counters import TRAFFIC
from hal.e2e import seal
from hal.host_link import HostLink
from hal.link_verifier import Accepted, Dropped, DropReason, LinkVerifier, ReceiveView
from hal.protocol import DEVICE_TO_HOST, SESSIONLESS
from tests.test_e2e_catch_up import _NoWire

SESSION = 0x5EED1234
OTHER_SESSION = 0x0BAD5EED
MS = 1_000_000
catalog = load_catalog()
STATUS = catalog.frame_id("DeviceStatus")
BOUND = sorted(DEVICE_TO_HOST - SESSIONLESS)
LIVE = {"state": 1, "phase": 2, "battery_pct": 80, "host_link_ok": 1}


def _verifier(positions: dict[int, int] | None = None) -> LinkVerifier:
    verifier = LinkVerifier(catalog, 4000.0, 0)
    verifier.open_session(SESSION, 0, positions)
    return verifier


def _status(freshness: int, session: int | None = SESSION, link_ok: int = 1) -> tuple[int, bytes]:
    fid, packed = catalog.pack("DeviceStatus", {**LIVE, "host_link_ok": link_ok})
    return fid, seal(fid, packed, freshness, session)


def _state(view: ReceiveView) -> ReceiveView:
    """The session state a frame may change only by being accepted: the
    catch-up values held for confirmation are left out (holding one is what
    a dropped frame that found one does, by design: hal/e2e.py)."""
    return dataclasses.replace(view, held=())


# ---------------------------------------------------------------- contract
def test_drop_reasons_are_the_link_counters_of_drops() -> None:
    """Each reason is counted under its value, and none is a traffic counter
    (tests/test_e2e_catch_up.py sums the drops as the counters not in TRAFFIC)."""
    assert len({r.value for r in DropReason}) == len(DropReason)
    assert not {r.value for r in DropReason} & TRAFFIC


def test_a_new_bound_status_is_accepted_and_moves_its_stream() -> None:
    verifier = _verifier({STATUS: 500})
    verdict = verifier.accept(*_status(503), 0)
    assert isinstance(verdict, Accepted)
    assert (verdict.message.name, verdict.message.counter, verdict.lost) == ("DeviceStatus", 503, 2)
    assert verdict.message.bound and verdict.ended_session is None
    assert verifier.view().position(STATUS) == 503


def test_each_kind_of_bad_frame_is_dropped_for_its_reason() -> None:
    verifier = _verifier({STATUS: 500})
    set_channel = catalog.frame_id("SetChannel")
    cases = {
        DropReason.UNKNOWN_ID: (0x7FE, bytes(8)),
        DropReason.WRONG_DIRECTION: (set_channel, seal(set_channel, bytes(8), 1, SESSION)),
        DropReason.LENGTH: (STATUS, _status(501)[1][:7]),
        DropReason.DUPLICATE: _status(500),
        DropReason.STALE: _status(499),
        DropReason.CRC: _status(501, OTHER_SESSION),
    }
    for reason, frame in cases.items():
        before = verifier.view()
        assert verifier.accept(*frame, 0) == Dropped(reason), reason
        assert verifier.view() == before, reason


def test_two_session_less_end_statuses_in_a_row_end_the_session() -> None:
    verifier = _verifier({STATUS: 100})
    first = verifier.accept(*_status(10, None, link_ok=0), 0)
    assert first == Dropped(DropReason.UNBOUND_IN_SESSION)
    # A repeat of the first is no second: a duplicate, counted under both.
    again = verifier.accept(*_status(10, None, link_ok=0), 0)
    assert again == Dropped(DropReason.UNBOUND_IN_SESSION, also=DropReason.DUPLICATE)
    assert verifier.session_id == SESSION
    ended = verifier.accept(*_status(11, None, link_ok=0), 0)
    assert isinstance(ended, Accepted) and ended.ended_session == SESSION
    assert verifier.session_id is None and verifier.view().position(STATUS) is None
    assert verifier.view().sessionless_position(STATUS) == 11


def test_an_outage_is_caught_up_on_its_second_frame_as_a_resync() -> None:
    verifier = _verifier()
    pulse = catalog.frame_id("PulseSync")
    fid, packed = catalog.pack("PulseSync", {}, strict=False)
    for freshness in range(101):
        assert isinstance(verifier.accept(fid, seal(fid, packed, freshness, SESSION), 0), Accepted)
    at = 7_000 * MS
    assert verifier.accept(fid, seal(fid, packed, 800, SESSION), at) == Dropped(
        DropReason.RESYNC_HELD
    )
    assert verifier.view().held == ((pulse, (800,)),)
    back = verifier.accept(fid, seal(fid, packed, 801, SESSION), at + 10 * MS)
    assert isinstance(back, Accepted) and back.resynced and back.lost == 700
    assert verifier.view().position(pulse) == 801 and verifier.view().held == ()


def test_the_opening_session_reads_the_session_open_ack_and_becomes_the_session() -> None:
    ack = catalog.frame_id("CommandAck")
    _, packed = catalog.pack("CommandAck", {"acked_id": 0x0F2, "acked_seq": 0, "code": 0})
    verifier = LinkVerifier(catalog, 4000.0, 0)
    verifier.begin_opening(SESSION)
    verdict = verifier.accept(ack, seal(ack, packed, 0, SESSION), 0)
    assert isinstance(verdict, Accepted) and verdict.message.bound
    assert verifier.view().opening_position(ack) == 0
    verifier.open_session(SESSION, 0)
    view = verifier.view()
    assert view.opening_id is None and view.position(ack) == 0


# -------------------------------------------------------------- properties
@st.composite
def _frames(draw: st.DrawFn) -> tuple[int, bytes]:
    """A device frame near the streams' positions (genuine, repeated, stale,
    skipping ahead or an epoch on), of this session, another or none; its
    content any; sometimes a bit flipped or the bytes random."""
    kind = draw(st.sampled_from(["sealed", "sealed", "sealed", "flipped", "random"]))
    if kind == "random":
        frame_id = draw(st.sampled_from([catalog.frame_id(n) for n in BOUND] + [0x7FF]))
        return frame_id, draw(st.binary(min_size=8, max_size=8))
    name = draw(st.sampled_from(BOUND))
    frame_id, packed = catalog.pack(name, {}, strict=False)
    body = bytearray(packed)
    body[2:] = draw(st.binary(min_size=6, max_size=6))
    freshness = 1000 + draw(
        st.one_of(st.integers(-300, 300), st.sampled_from([256, 512, 1024, -256]))
    )
    session = draw(st.sampled_from([SESSION, SESSION, None, OTHER_SESSION]))
    data = seal(frame_id, body, freshness, session)
    if kind == "flipped":
        raw = bytearray(frame_id.to_bytes(2, "little") + data)
        bit = draw(st.integers(0, 16 + 64 - 1))
        raw[bit // 8] ^= 1 << (bit % 8)
        frame_id, data = min(int.from_bytes(raw[:2], "little"), 0x7FF), bytes(raw[2:])
    return frame_id, data


@settings(max_examples=120, deadline=None)
@given(
    frames=st.lists(_frames(), min_size=1, max_size=40),
    steps_ms=st.lists(st.integers(0, 2000), min_size=40, max_size=40),
)
def test_a_dropped_frame_never_changes_the_session_state(
    frames: list[tuple[int, bytes]], steps_ms: list[int]
) -> None:
    """Whatever arrives: a dropped frame leaves the session, and where every
    stream (bound, opening, session-less) was last read, as they were; an
    accepted one moves its own stream and no other (or ends the session)."""
    verifier = _verifier({catalog.frame_id(n): 1000 for n in BOUND})
    now = 0
    for (frame_id, data), step_ms in zip(frames, steps_ms, strict=False):
        now += step_ms * MS
        before = _state(verifier.view())
        verdict = verifier.accept(frame_id, data, now)
        after = _state(verifier.view())
        if isinstance(verdict, Dropped):
            assert after == before, (hex(frame_id), data.hex(), verdict)
            continue
        if verdict.ended_session is not None:
            assert after.session_id is None and before.session_id == verdict.ended_session
            return  # nothing bound is read any more
        moved = {fid for fid, _ in set(after.positions) ^ set(before.positions)}
        assert moved <= {frame_id}, (hex(frame_id), moved)
        assert after.sessionless_positions == before.sessionless_positions


@settings(max_examples=120, deadline=None)
@given(
    last=st.integers(0, 1 << 24),
    frame=_frames(),
)
def test_a_dropped_frame_never_moves_a_stream_from_any_position(
    last: int, frame: tuple[int, bytes]
) -> None:
    """The same from streams heard anywhere in their 32-bit freshness (the
    frames' values are near 1000: mostly another epoch, which must fail)."""
    verifier = _verifier({catalog.frame_id(n): last for n in BOUND})
    before = _state(verifier.view())
    verdict = verifier.accept(*frame, 3_600_000 * MS)
    if isinstance(verdict, Dropped):
        assert _state(verifier.view()) == before
    elif verdict.message.bound:
        assert verdict.message.counter == verifier.view().position(frame[0])
    else:  # a session-less e-stop ack, taken in a session: judged by its CRC alone
        assert _state(verifier.view()) == before


def test_the_link_counts_and_logs_a_drop_under_its_reason(caplog: pytest.LogCaptureFixture) -> None:
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY)  # type: ignore[arg-type]
    link.adopt_session(SESSION, 0, {STATUS: 500})
    with caplog.at_level(logging.DEBUG, logger="hal.host_link"):
        assert link.receive(*_status(499), 0) is None
        assert link.receive(*_status(501, OTHER_SESSION), 0) is None
    assert link.counters["stale"] == 1 and link.counters["e2e_crc_errors"] == 1
    logged = [r.getMessage() for r in caplog.records if r.name == "hal.host_link"]
    assert any("STALE" in m for m in logged) and any("CRC" in m for m in logged), logged
    assert link.receive(*_status(501), 0) is not None and link.counters["frames_rx"] == 1
