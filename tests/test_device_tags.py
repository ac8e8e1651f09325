"""Device-to-host tags (protocol 3): the device follows every bound frame
with its DeviceAuthenticator, and the host reads the frame only with that tag
(hal/device_tags.py holds it, hal/link_verifier.py checks it). Driven here in
simulated time, through the link's receive path with no wire: a node on the
link that forges, replays or strips the device's frames moves nothing, and
the owner's real traffic is read as before."""

from __future__ import annotations

import logging

import pytest

from hal.auth import STREAM_HEARTBEATS, VIRTUAL_DEVICE_KEY, SessionKey
from hal.catalog import load_catalog
from hal.device_tags import HELD_MAX, TAG_WAIT_NS, TagHold
from hal.e2e import seal
from hal.host_link import HostLink
from hal.protocol import DEVICE_TO_HOST, SESSIONLESS, UNTAGGED_DEVICE_FRAMES, NackCode
from tests.firmware_driver import Driver
from tests.test_e2e_catch_up import _NoWire

SESSION = 0x5EED1234
KEY = SessionKey.derive(VIRTUAL_DEVICE_KEY, SESSION, 7)
MS = 1_000_000
catalog = load_catalog()
STATUS = catalog.frame_id("DeviceStatus")
TAG_ID = catalog.frame_id("DeviceAuthenticator")
LIVE = {"state": 1, "phase": 2, "battery_pct": 80, "host_link_ok": 1}
Frame = tuple[int, bytes]


def _link() -> HostLink:
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY, check_device_tags=True)  # type: ignore[arg-type]
    link.adopt_session(SESSION, 0, {STATUS: 500}, key=KEY)
    return link


def _status(freshness: int, session: int | None = SESSION, battery_pct: int = 80) -> Frame:
    fid, packed = catalog.pack("DeviceStatus", {**LIVE, "battery_pct": battery_pct})
    return fid, seal(fid, packed, freshness, session)


def _tag(frame: Frame, freshness: int, key: SessionKey = KEY, tag: int | None = None) -> Frame:
    """The DeviceAuthenticator the device sends after ``frame``."""
    value = key.device_tag(*frame, freshness) if tag is None else tag
    fid, packed = catalog.pack("DeviceAuthenticator", {"tagged_id": frame[0], "tag": value})
    return fid, seal(fid, packed, frame[1][1])


def test_the_owners_tagged_status_is_read_only_once_its_tag_arrives() -> None:
    link = _link()
    frame = _status(501)
    assert link.receive(*frame, 0) is None
    assert link.receive_view().position(STATUS) == 500 and link.last_status is None
    msg = link.receive(*_tag(frame, 501), 0)
    assert msg is not None and msg.name == "DeviceStatus" and msg.counter == 501
    assert link.receive_view().position(STATUS) == 501 and link.last_status == msg
    assert link.counters["frames_rx"] == 1


def test_a_forged_status_is_dropped_counted_and_logged(caplog: pytest.LogCaptureFixture) -> None:
    """A node that saw everything seals the CRC right (session id, freshness)
    but has no key: its tag fails, its battery reading moves nothing."""
    link = _link()
    forged = _status(501, battery_pct=3)
    with caplog.at_level(logging.ERROR, logger="hal.host_link"):
        assert link.receive(*forged, 0) is None
        assert link.receive(*_tag(forged, 501, tag=0x12345678), 0) is None
    assert link.counters["device_tag_failures"] == 1
    assert link.receive_view().position(STATUS) == 500 and link.last_status is None
    assert "device frame 0x081: tag does not verify" in caplog.text
    # The owner's own next status is read as ever.
    genuine = _status(501)
    link.receive(*genuine, 0)
    assert link.receive(*_tag(genuine, 501), 0) is not None


def test_a_frame_whose_tag_never_comes_is_dropped_after_the_window() -> None:
    link = _link()
    assert link.receive(*_status(501), 0) is None
    link.release_held(TAG_WAIT_NS // 2)
    assert link.counters["device_tags_missing"] == 0
    link.release_held(TAG_WAIT_NS + 1)
    assert link.counters["device_tags_missing"] == 1
    assert link.receive_view().position(STATUS) == 500 and link.last_status is None


def test_a_hosts_tag_or_another_sessions_never_verifies_as_the_devices() -> None:
    """Direction and session are in the tag input: the owner's heartbeat tag
    over the same bytes, or the device's tag under another session's key,
    is refused."""
    link = _link()
    frame = _status(501)
    reflected = KEY.tag(*frame, STREAM_HEARTBEATS, 501)
    other = SessionKey.derive(VIRTUAL_DEVICE_KEY, SESSION ^ 1, 7)
    for tag in (reflected, other.device_tag(*frame, 501)):
        link.receive(*frame, 0)
        assert link.receive(*_tag(frame, 501, tag=tag), 0) is None
    assert link.counters["device_tag_failures"] == 2
    assert link.receive_view().position(STATUS) == 500


def test_a_replayed_device_frame_with_its_recorded_tag_is_dropped() -> None:
    link = _link()
    recorded = [(_status(f), _tag(_status(f), f)) for f in range(501, 504)]
    for frame, tag in recorded:
        link.receive(*frame, 0)
        assert link.receive(*tag, 0) is not None
    for frame, tag in recorded:
        link.receive(*frame, MS)
        assert link.receive(*tag, MS) is None
    assert link.counters["duplicates"] + link.counters["stale"] == 3
    assert link.counters["frames_rx"] == 3 and link.receive_view().position(STATUS) == 503


def _link_down(counter: int) -> Frame:
    """A session-less DeviceStatus with the host link down: the device saying
    it ended the session (or a forger saying so for it)."""
    fid, packed = catalog.pack("DeviceStatus", {**LIVE, "host_link_ok": 0})
    return fid, seal(fid, packed, counter)


@pytest.mark.parametrize("forged", [2, 20])
def test_forged_session_less_statuses_do_not_end_the_session(forged: int) -> None:
    """A node on the link seals session-less statuses with the host link
    down (a CRC anyone can compute), bare or with a guessed tag: while the
    device's bound statuses still come, none ends the host's session."""
    link = _link()
    t_ns = 0
    for i in range(forged):
        frame = _link_down(40 + i)
        link.receive(*frame, t_ns)
        if i % 2:
            link.receive(*_tag(frame, 501 + i, tag=0x5EED0000 + i), t_ns)
        t_ns += 10 * MS
        if i % 5 == 4:  # the device's own bound status, every 50 ms
            genuine = _status(501 + i // 5)
            link.receive(*genuine, t_ns)
            assert link.receive(*_tag(genuine, 501 + i // 5), t_ns) is not None
    assert link.has_session and link.counters["sessions_lost"] == 0
    assert link.counters["unbound_in_session"] >= forged


def test_the_devices_tagged_end_statuses_end_the_session() -> None:
    """The device tags its first statuses after the end under the ended
    session's key, at the next values of the session's status stream: two
    end the session at once, whatever the host heard just before."""
    link = _link()
    for counter, freshness in ((40, 501), (41, 502)):
        frame = _link_down(counter)
        link.receive(*frame, 0)  # read at once without its tag: no evidence
        assert link.has_session
        link.receive(*_tag(frame, freshness), 0)
    assert not link.has_session and link.counters["sessions_lost"] == 1


def test_a_tag_of_another_freshness_or_key_is_no_end() -> None:
    """Only the ended session's key, just past its last bound status."""
    link = _link()
    other = SessionKey.derive(VIRTUAL_DEVICE_KEY, SESSION ^ 1, 7)
    for counter, freshness, key in ((40, 501, other), (41, 502, other), (42, 400, KEY)):
        frame = _link_down(counter)
        link.receive(*frame, 0)
        link.receive(*_tag(frame, freshness, key), 0)
    assert link.has_session


def test_untagged_end_statuses_count_once_bound_statuses_stopped() -> None:
    """A device that reset lost the session key and cannot tag: once no new
    bound status came for the device timeout (250 ms), its session-less
    statuses end the session as before."""
    link = _link()
    link.receive(*_link_down(0), 200 * MS)
    link.receive(*_link_down(1), 240 * MS)
    assert link.has_session, "the device's bound statuses stopped only 240 ms ago"
    link.receive(*_link_down(2), 260 * MS)
    assert link.has_session, "one credible status is not two"
    link.receive(*_link_down(3), 300 * MS)
    assert not link.has_session and link.counters["sessions_lost"] == 1


def test_a_flood_of_forged_frames_cannot_grow_the_hold() -> None:
    hold = TagHold(catalog)
    for i in range(10 * HELD_MAX):
        hold.offer(STATUS, _status(600 + i)[1], 0, hold=True)
    assert hold.held() == HELD_MAX


def test_without_a_key_nothing_is_held_and_a_tag_is_only_counted() -> None:
    """A v2 baseline (``send_tags`` False) or a bench's adopted session
    without a key reads frames by their CRC as before."""
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY)  # type: ignore[arg-type]
    link.adopt_session(SESSION, 0, {STATUS: 500})
    frame = _status(501)
    assert link.receive(*frame, 0) is not None
    assert link.receive(*_tag(frame, 501), 0) is None
    assert link.counters["device_tags_unchecked"] == 1


def test_every_bound_frame_the_device_sends_carries_its_tag() -> None:
    """The firmware's own output, read by a host link holding the session's
    key: every bound frame has its DeviceAuthenticator, and each is read."""
    d = Driver()
    challenge = d.open_session()
    d.advance(1000)
    assert d.cmd("SetSequence", channel=2, offset_us=0) is NackCode.ACK
    d.sent.clear()
    d.advance(300_000)
    assert d.code(d.send(d.frame("SetSequence", {"channel": 3, "offset_us": 0}))) is NackCode.ACK
    out = d.sent
    bound = [tx for tx in out if tx.name in DEVICE_TO_HOST - SESSIONLESS - UNTAGGED_DEVICE_FRAMES]
    assert {tx.name for tx in bound} >= {"DeviceStatus", "ChannelStatus", "CommandAck"}
    assert all(tx.tag_frame is not None for tx in bound)
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY, check_device_tags=True)  # type: ignore[arg-type]
    link.adopt_session(challenge, 0, key=d.keys[challenge])
    read = 0
    for tx in bound:
        assert tx.tag_frame is not None
        assert link.receive(*tx.frame, 0) is None
        read += link.receive(*tx.tag_frame, 0) is not None
    assert read == len(bound) and link.counters["device_tag_failures"] == 0


def _ack(freshness: int, session: int | None = SESSION) -> Frame:
    fid, packed = catalog.pack(
        "CommandAck",
        {"acked_id": catalog.frame_id("SetPhase"), "acked_seq": 3, "code": 0},
    )
    return fid, seal(fid, packed, freshness, session)


def test_an_ack_whose_tag_the_host_reads_late_is_still_used() -> None:
    """The conformance suite's lost acks: on a loaded machine the receiver
    read the owner's ack, was descheduled, and read its tag (already on the
    line) over the window later; the hold gave the ack up as tag-less before
    it looked at the tag in hand, and the command was retried until it timed
    out. A tag that comes releases its frame however late it is read."""
    link = _link()
    ack = _ack(1)
    assert link.receive(*ack, 0) is None
    msg = link.receive(*_tag(ack, 1), TAG_WAIT_NS + 50 * MS)
    assert msg is not None and msg.name == "CommandAck" and msg.counter == 1
    assert link.counters["device_tags_missing"] == 0
    assert link.counters["device_tags_without_frame"] == 0


def test_a_tag_releases_the_newest_held_frame_of_its_id_and_counter() -> None:
    """An older frame with the same id and counter byte (a session-less one
    read at once and kept for a tag that never comes, another session's)
    must not take the owner's tag: the device sends it right after its own
    frame, the newest."""
    link = _link()
    fid, packed = catalog.pack("DeviceStatus", LIVE)
    older = (fid, seal(fid, packed, 501 & 0xFF))  # session-less, same counter byte
    link.receive(*older, 0)
    genuine = _status(501)
    link.receive(*genuine, MS)
    msg = link.receive(*_tag(genuine, 501), MS)
    assert msg is not None and msg.counter == 501
    assert link.receive_view().position(STATUS) == 501
    assert link.counters["device_tag_failures"] == 0


def test_a_tag_that_comes_before_its_frame_still_releases_it() -> None:
    """On a bus that sends by priority (0x0F6 wins over 0x081), or a link
    that reorders, the tag can overtake its frame: the frame is read with it."""
    link = _link()
    frame = _status(501)
    assert link.receive(*_tag(frame, 501), 0) is None
    msg = link.receive(*frame, MS)
    assert msg is not None and msg.counter == 501
    assert link.receive_view().position(STATUS) == 501


def test_a_wrong_tag_sent_before_the_frame_does_not_take_it() -> None:
    """A node that sends a forged tag ahead of the owner's frame costs one
    failed check; the device's own tag, right after the frame, still reads it."""
    link = _link()
    frame = _status(501)
    link.receive(*_tag(frame, 501, tag=0x0BAD0BAD), 0)
    assert link.receive(*frame, MS) is None
    assert link.counters["device_tag_failures"] == 1
    msg = link.receive(*_tag(frame, 501), MS)
    assert msg is not None and msg.counter == 501


def test_the_device_tags_its_first_statuses_after_a_heartbeat_timeout() -> None:
    """The firmware's side: after its heartbeat timeout the device's first
    four statuses (session-less, host link down) carry a DeviceAuthenticator
    under the ended session's key at the next values of that session's
    status stream; later ones, and those after a CloseSession, none."""
    d = Driver()
    challenge = d.open_session()
    d.advance(300_000)
    d.advance(600_000, heartbeat_every_us=None)  # the host went silent
    statuses = [tx for tx in d.sent if tx.name == "DeviceStatus"]
    bound = [tx for tx in statuses if int(tx.signals["host_link_ok"])]
    after = statuses[len(bound) :]
    assert len(after) > 5 and not any(int(tx.signals["host_link_ok"]) for tx in after)
    key = d.keys[challenge]
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY, check_device_tags=True)  # type: ignore[arg-type]
    link.adopt_session(challenge, 0, key=key)
    for tx in bound:
        assert tx.tag_frame is not None
        link.receive(*tx.frame, 0)
        assert link.receive(*tx.tag_frame, 0) is not None
    last = link.receive_view().position(STATUS)
    assert last is not None
    for k, tx in enumerate(after[:4], start=1):
        assert tx.tag_frame is not None
        tag = int(catalog.unpack(TAG_ID, tx.tag_frame[1], tx.tag_frame[1][1]).signals["tag"])
        assert key.verify_device(*tx.frame, last + k, tag)
    assert all(tx.tag_frame is None for tx in after[4:])
    # Read by the host holding the session: the first two tagged end it.
    for tx in after[:2]:
        assert tx.tag_frame is not None
        link.receive(*tx.frame, 0)
        link.receive(*tx.tag_frame, 0)
    assert not link.has_session and link.counters["sessions_lost"] == 1
    # A session the host closed ends untagged: the host knows already.
    d.sent.clear()
    d.open_session(nonce=2)
    assert d.cmd("CloseSession", reason=0) is NackCode.ACK
    d.advance(200_000, heartbeat_every_us=None)
    closed = [tx for tx in d.sent if tx.name == "DeviceStatus" and not tx.signals["host_link_ok"]]
    assert closed and all(tx.tag_frame is None for tx in closed)
