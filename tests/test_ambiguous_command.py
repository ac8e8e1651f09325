"""A command that verifies session-less too and would skip commands (some
were lost) is ambiguous: the device refuses it and the owner's stream does
not move (docs/protocol.md, "Which reading wins"). It used to be refused
session-less only, which a host following the page never reads in a
session: the host timed out, retried the identical frame (ambiguous again)
and timed out. Now the device answers it bound, BAD_SESSION, and the host
re-seals it under its next freshness."""

from __future__ import annotations

import itertools

import pytest

import sim.device.sessions
from hal.auth import VIRTUAL_DEVICE_KEY
from hal.catalog import load_catalog
from hal.counters import LinkCounters
from hal.e2e import intact, seal
from hal.entropy import Entropy
from hal.errors import CommandTimeout
from hal.host_link import HostLink, LinkTiming
from hal.protocol import NackCode, NackField
from hal.transport import Frame
from sim.device.session import Challenge
from tests.firmware_driver import Driver, deliver

catalog = load_catalog()
SEQUENCE_ID = catalog.frame_id("SetSequence")
ACK_ID = catalog.frame_id("CommandAck")


def set_sequence(offset_us: int) -> bytes:
    """SetSequence channel 1 at ``offset_us``, unsealed (signals bytes 2..7:
    channel bits 0-2, offset bits 3-19, as the catalog packs it)."""
    return bytes(2) + (1 | offset_us << 3).to_bytes(6, "little")


def ambiguous_case(freshness: int) -> tuple[int, int]:
    """A session id and a SetSequence offset whose frame, sealed for that
    session at ``freshness``, verifies session-less too (for half of the
    session ids 1 in 128 frames do, for the other half none)."""
    for session_id, offset in itertools.product(range(0x1000_0001, 0x1000_0100), range(4000)):
        if intact(SEQUENCE_ID, seal(SEQUENCE_ID, set_sequence(offset), freshness, session_id)):
            return session_id, offset
    raise AssertionError("no ambiguous case found")


def fix_challenge(monkeypatch: pytest.MonkeyPatch, session_id: int) -> None:
    def fixed(host_nonce: int, now_us: int, entropy: Entropy) -> Challenge:
        return Challenge(session_id, host_nonce, now_us)

    monkeypatch.setattr(sim.device.sessions, "new_challenge", fixed)


def test_the_device_answers_an_ambiguous_command_bound_and_applies_nothing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sid, offset = ambiguous_case(2)
    fix_challenge(monkeypatch, sid)
    d = Driver()
    assert d.open_session() == sid
    assert d.session is not None
    d.session.next_tx("commands")  # command 1 lost on the way: the next skips it
    assert catalog.pack("SetSequence", {"channel": 1, "offset_us": offset})[1] == set_sequence(
        offset
    )
    out = d.send(d.frame("SetSequence", {"channel": 1, "offset_us": offset}))
    acks = [tx.frame for tx in out if tx.frame[0] == ACK_ID]
    assert len(acks) == 2
    bound, sessionless = acks
    # The owner reads the first (its ack stream's next freshness, 1), a host
    # without a session the second, as any session-less command's refusal.
    assert intact(ACK_ID, bound[1], sid, 1)
    owner_reads = catalog.unpack(*bound, 1, True).signals
    assert (owner_reads["code"], owner_reads["detail"], owner_reads["acked_seq"]) == (
        NackCode.BAD_SESSION,
        NackField.MESSAGE,
        2,
    )
    assert catalog.decode(*sessionless).signals["code"] == NackCode.NOT_OWNER
    assert d.fw.channels[1].offset_us == 0, "nothing applied"
    # Re-sealed under the next freshness it gets through.
    assert d.cmd("SetSequence", channel=1, offset_us=offset) is NackCode.ACK
    assert d.fw.channels[1].offset_us == offset


class Wire:
    """The host's frames straight into the firmware and its answers straight
    back to the host (synchronously, no threads, the device's clock still:
    the test is about the answer, not the timing); frames of ``lose_id`` are
    lost on the way; ``extra`` frames reach the device ahead of each of ours."""

    description = "wire"

    def __init__(self, driver: Driver) -> None:
        self.driver = driver
        self.counters = LinkCounters()
        self.link: HostLink | None = None
        self.lose_id: int | None = None
        self.extra: list[Frame] = []  # other nodes' frames, each ahead of ours

    def send(self, frame_id: int, data: bytes) -> None:
        if frame_id == self.lose_id:
            return
        out = [tx for frame in self.extra for tx in self.driver.send(frame)]
        out += self.driver.send((frame_id, bytes(data)))
        if self.link is not None:
            for tx in out:
                deliver(self.link, tx)

    def recv(self, timeout_s: float) -> Frame | None:
        return None

    def wire_bits(self, payload_len: int) -> int:
        return 0

    def close(self) -> None:
        pass


def host_on_a_wire(
    monkeypatch: pytest.MonkeyPatch,
) -> tuple[int, int, Driver, Wire, HostLink]:
    """Our host in a session whose command 2 (with ``offset``) is ambiguous."""
    sid, offset = ambiguous_case(2)
    fix_challenge(monkeypatch, sid)
    d = Driver()
    wire = Wire(d)
    link = HostLink(
        wire, LinkTiming(ack_timeout_s=0.001, max_retries=2), pairing_key=VIRTUAL_DEVICE_KEY
    )
    wire.link = link
    link.connect()
    return sid, offset, d, wire, link


def test_our_host_reseals_an_ambiguous_command_and_it_is_applied(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sid, offset, d, wire, link = host_on_a_wire(monkeypatch)
    assert link.session_id == sid and link.next_command_freshness == 1
    wire.lose_id = catalog.frame_id("SetCeiling")
    with pytest.raises(CommandTimeout):  # lost every time: its effect is unknown
        link.command("SetCeiling", {"channel": 1, "ceiling_ma": 50})
    wire.lose_id = None
    assert link.next_command_freshness == 2
    ack = link.command("SetSequence", {"channel": 1, "offset_us": offset})
    assert int(ack.signals["code"]) == NackCode.ACK
    assert link.counters["reseals"] == 1 and link.next_command_freshness == 4
    assert d.fw.channels[1].offset_us == offset
    assert d.fw.counts["ambiguous_commands"] == 1


def test_the_refusal_of_a_strangers_ambiguous_command_with_our_number_is_not_ours(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A stranger's session-less command that also verifies bound, with our
    pending command's number: in protocol 2 the device refused it bound
    (BAD_SESSION naming our number), and our host had to know that a frame
    of its own that does not verify session-less can never be ambiguous. In
    protocol 3 the stranger's frame waits for a tag that never comes: it is
    neither applied nor answered bound, and ours, tagged, is applied."""
    sid, offset, d, wire, link = host_on_a_wire(monkeypatch)
    wire.lose_id = catalog.frame_id("SetCeiling")
    with pytest.raises(CommandTimeout):
        link.command("SetCeiling", {"channel": 1, "ceiling_ma": 50})
    wire.lose_id = None
    ours = next(
        o
        for o in range(offset + 1, 100_000)
        if not intact(SEQUENCE_ID, seal(SEQUENCE_ID, set_sequence(o), 2, sid))
    )
    # The stranger's frame reaches the device just before ours, with our number.
    wire.extra = [(SEQUENCE_ID, seal(SEQUENCE_ID, set_sequence(offset), 2))]
    ack = link.command("SetSequence", {"channel": 1, "offset_us": ours})
    assert int(ack.signals["code"]) == NackCode.ACK
    assert d.fw.channels[1].offset_us == ours
    assert d.fw.counts.get("ambiguous_commands", 0) == 0
    assert link.counters["reseals"] == 0
    bound_refusals = [
        tx
        for tx in d.sent
        if tx.frame[0] == ACK_ID
        and intact(ACK_ID, tx.frame[1], sid, tx.frame[1][1])
        and catalog.unpack(*tx.frame, tx.frame[1][1], True).signals["code"] == NackCode.BAD_SESSION
    ]
    assert bound_refusals == [], "nothing answered the stranger's frame in our session"
