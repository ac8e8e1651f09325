"""Sessions and freshness: a frame in, a verified command or a drop reason out.

Every frame that passed the transport's check comes in here with the device
time. An EmergencyStop is honoured whenever intact; Connect and SessionOpen
open a session only with the challenge the device chose; heartbeats keep the
owner's session alive; a command runs only if it is new in the owner's
command stream (a retry gets the identical ack, anything else is counted
and dropped, or refused in words a peer can read).

Protocol 3: a bound frame (SessionOpen, every heartbeat and command) is
kept aside until its Authenticator arrives, and is used only if the tag
verifies under the session key at the full freshness the device rebuilt
(hal/auth.py). A frame whose tag fails is dropped, counted
(``auth_failures``) and logged, rate-limited; it moves no stream and does
not end the session: if the owner's own frames stop verifying, its heartbeat
timeout ends it as for a lost link.

When the heartbeat timeout ends a session, the device's first statuses after
it (session-less, host link down) carry a DeviceAuthenticator under the
ended session's key, at the next freshness values of that session's
DeviceStatus stream: the owner's host believes the end only so (or once it
heard no bound status for its device timeout), so a node on the link cannot
end the host's session with forged session-less statuses."""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from hal.auth import STREAM_COMMANDS, STREAM_HEARTBEATS, SessionKey, join_nonce
from hal.e2e import FRESHNESS_MASK, Freshness, intact, rebuild, seal
from hal.guard_log import GuardLog
from hal.protocol import (
    BATCH_TAGGED_DEVICE_FRAMES,
    HOST_TO_DEVICE,
    PROTOCOL_VERSION,
    UNTAGGED_DEVICE_FRAMES,
    EStopSource,
    NackCode,
    NackField,
)
from hal.sequence import Verdict
from sim.device.data import Signals, Tx
from sim.device.emg_batches import EmgBatches
from sim.device.kernel import Nack
from sim.device.pairing import PairingRefused
from sim.device.session import (
    COMMAND_STREAM,
    HEARTBEAT_STREAM,
    Challenge,
    DeviceSession,
    StoredCommand,
    new_challenge,
)
from sim.errors import SimError

if TYPE_CHECKING:
    from sim.device.firmware import Firmware

# Frame ids in the command range: an unknown one from the session owner is
# answered UNSUPPORTED instead of vanishing.
COMMAND_ID_RANGE = range(0x100, 0x180)
# Bound frames kept aside for their tag: a forger's frames sent between the
# owner's frame and its Authenticator must not push the owner's out.
UNTAGGED_KEPT = 8
# Statuses tagged after the device ended a session by its heartbeat timeout:
# the host needs two (hal/link_verifier.py); two more for a lost one.
END_TAGGED_STATUSES = 4
# Challenges alive at once (one per host nonce): more hosts than a link ever
# has, with their retries (a host's retried Connect may carry a new nonce).
MAX_CHALLENGES = 16
log = logging.getLogger(__name__)


class FrameNotAuthentic(SimError):
    """A bound frame whose tag did not verify (raised only to be logged)."""


@dataclass
class EndTold:
    """A session the heartbeat timeout ended, whose end the device tags."""

    session: DeviceSession
    statuses_left: int = END_TAGGED_STATUSES


@dataclass(frozen=True)
class Untagged:
    frame_id: int
    data: bytes
    # The session it was kept for (None: a SessionOpen, kept before any).
    # Its tag is checked only in that session: a heartbeat of the owner's
    # can arrive before the owner's CloseSession is verified and its tag
    # after, and that is no tag failure (tests/test_tag_after_session.py).
    session_id: int | None = None


class Sessions:
    def __init__(self, fw: Firmware) -> None:
        self.fw = fw
        self.sessionless = Freshness()
        # Challenges offered and not used yet, by the host_nonce they answer:
        # a Connect never voids another host's (see connect).
        self.challenges: dict[int, Challenge] = {}
        self.closing = False  # CloseSession acked: the session ends once its ack is sealed
        self.after_ack: list[Tx] = []  # frames a command answers with, after its ack
        self.untagged: deque[Untagged] = deque(maxlen=UNTAGGED_KEPT)
        self.end_told: EndTold | None = None
        self.auth_guard = GuardLog(log, "frame authentication")
        self.emg_batches = EmgBatches(fw.catalog)

    # ------------------------------------------------------------ sealing
    def seal(self, name: str, signals: Signals) -> Tx:
        """Seal for the owner's session if there is one, else session-less;
        a bound frame carries its DeviceAuthenticator (hal/auth.py)."""
        session = self.fw.session
        if session is None:
            tx = self.fw.pack.seal(name, signals, self.sessionless)
            told = self.end_told
            if told is None or name != "DeviceStatus" or not self.tags_frames(told.session, tx):
                return tx
            told.statuses_left -= 1
            if told.statuses_left <= 0:
                self.end_told = None
            # The ended session's status stream goes on for the tag alone.
            freshness = told.session.freshness.next_tx(tx.frame[0])
            return self.with_tag(told.session, tx, freshness)
        tx = self.fw.pack.seal(name, signals, session.freshness)
        freshness = (session.freshness.peek_tx(tx.frame[0]) - 1) & FRESHNESS_MASK
        if tx.name in BATCH_TAGGED_DEVICE_FRAMES and self.tags_batches(session, tx):
            tick_us = self.fw.clock.last_tick_us  # sealed in the tick that sampled it
            return self.emg_batches.add(session, tx, freshness, 0 if tick_us is None else tick_us)
        if not self.tags_frames(session, tx):
            return tx
        return self.with_tag(session, tx, freshness)

    def tags_frames(self, session: DeviceSession, tx: Tx) -> bool:
        """Whether ``tx`` gets a tag under ``session`` (none: no key, the v2
        baseline of ``--accept-untagged``, a model run that packs nothing)."""
        return not (
            session.key is None
            or self.fw.context.accept_untagged
            or len(tx.frame[1]) != 8
            or tx.name in UNTAGGED_DEVICE_FRAMES
        )

    def tags_batches(self, session: DeviceSession, tx: Tx) -> bool:
        """Whether ``tx`` (EmgSamples) goes in a batch its tag covers
        (sim/device/emg_batches.py): as ``tags_frames``, one tag per batch."""
        return not (session.key is None or self.fw.context.accept_untagged or len(tx.frame[1]) != 8)

    def with_tag(self, session: DeviceSession, tx: Tx, freshness: int) -> Tx:
        """``tx`` with its DeviceAuthenticator under ``session``'s key at ``freshness``."""
        frame_id, data = tx.frame
        assert session.key is not None
        auth_id, packed = self.fw.catalog.pack(
            "DeviceAuthenticator",
            {"tagged_id": frame_id, "tag": session.key.device_tag(frame_id, data, freshness)},
        )
        return replace(tx, tag_frame=(auth_id, seal(auth_id, packed, data[1])))

    def sealed_sessionless(self, name: str, signals: Signals) -> Tx:
        return self.fw.pack.seal(name, signals, self.sessionless)

    def ack(
        self,
        frame_id: int,
        seq: int,
        code: NackCode,
        fld: NackField = NackField.NONE,
        channel: int | None = None,
        sessionless: bool = False,
    ) -> Tx:
        signals = {
            "acked_id": frame_id,
            "acked_seq": seq & 0xFF,
            "code": int(code),
            "detail": int(fld),
            "detail_channel": channel or 0,
        }
        return (
            self.sealed_sessionless("CommandAck", signals)
            if sessionless
            else self.seal("CommandAck", signals)
        )

    # ------------------------------------------------------------ frame entry
    def receive(self, frame_id: int, data: bytes, now_us: int, tagged: bool = False) -> list[Tx]:
        """One frame; ``tagged``: its Authenticator verified (bound frames
        are used only so)."""
        fw = self.fw
        if len(data) != 8:
            fw.count("length_errors")
            return []
        if not fw.catalog.is_known(frame_id):
            if not tagged and self.awaits_tag(frame_id, data, COMMAND_STREAM):
                return []
            return self.unknown(frame_id, data, now_us)
        name = fw.catalog.name_of(frame_id)
        if name not in HOST_TO_DEVICE:
            fw.count("wrong_direction")
            return []
        if name == "EmergencyStop":
            return self.emergency_stop_frame(frame_id, data, now_us)
        if name == "Connect":
            return self.connect(frame_id, data, now_us)
        if name == "Pair":
            return self.pair(frame_id, data, now_us)
        if name == "Authenticator":
            return self.authenticator(frame_id, data, now_us)
        if name == "SessionOpen":
            return self.session_open(frame_id, data, now_us, tagged)
        stream = HEARTBEAT_STREAM if name == "HostHeartbeat" else COMMAND_STREAM
        if not tagged and self.awaits_tag(frame_id, data, stream):
            return []
        if name == "HostHeartbeat":
            self.heartbeat(frame_id, data, now_us)
            return []
        return self.command(frame_id, data, now_us)

    # ------------------------------------------------------ authentication
    def awaits_tag(self, frame_id: int, data: bytes, stream: str) -> bool:
        """A frame that verifies bound for the owner's session waits for its
        tag; anything else goes on to be refused or counted as before."""
        session = self.fw.session
        if session is None or self.fw.context.accept_untagged:
            return False
        verdict, freshness = rebuild(session.freshness.last_rx(stream), data[1])
        if verdict is Verdict.STALE or not intact(frame_id, data, session.session_id, freshness):
            # A stale one is only counted and dropped: no tag is needed for that.
            return False
        self.untagged.append(Untagged(frame_id, bytes(data), session.session_id))
        return True

    def authenticator(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        fw = self.fw
        if not intact(frame_id, data):
            fw.count("e2e_crc_errors")
            return []
        msg = fw.catalog.unpack(frame_id, data, data[1])
        tagged_id, tag = int(msg.signals["tagged_id"]), int(msg.signals["tag"])
        session = fw.session
        opening = fw.catalog.is_known(tagged_id) and fw.catalog.name_of(tagged_id) == "SessionOpen"
        # A frame kept for a session that has ended since waits for nothing:
        # its tag is not checked (the owner's, or a replay: neither is used).
        kept_for = None if opening or session is None else session.session_id
        self.forget_ended_sessions_frames()
        candidates = [
            u
            for u in reversed(self.untagged)
            if u.frame_id == tagged_id and u.data[1] == data[1] and u.session_id == kept_for
        ]
        if not candidates or (session is None and not opening):
            fw.count("tags_without_frame")
            return []
        if opening:
            return self.open_tagged(candidates[0], tag, now_us)
        assert session is not None
        for untagged in candidates:
            if session.key is None:
                break
            name = fw.catalog.name_of(tagged_id) if fw.catalog.is_known(tagged_id) else ""
            stream = HEARTBEAT_STREAM if name == "HostHeartbeat" else COMMAND_STREAM
            _, freshness = rebuild(session.freshness.last_rx(stream), untagged.data[1])
            tag_stream = STREAM_HEARTBEATS if stream == HEARTBEAT_STREAM else STREAM_COMMANDS
            if session.key.verify(tagged_id, untagged.data, tag_stream, freshness, tag):
                self.untagged.remove(untagged)
                return self.receive(tagged_id, untagged.data, now_us, tagged=True)
        self.not_authentic(tagged_id, now_us)
        return []

    def forget_ended_sessions_frames(self) -> None:
        """Drop the frames kept for a session that is no longer the live one."""
        session = self.fw.session
        live = session.session_id if session is not None else None
        kept = [u for u in self.untagged if u.session_id is None or u.session_id == live]
        if len(kept) != len(self.untagged):
            self.untagged = deque(kept, maxlen=UNTAGGED_KEPT)

    def not_authentic(self, frame_id: int, now_us: int) -> None:
        """Dropped, counted and logged (rate-limited: a forger's flood must
        not flood the log); no stream moves, the session lives on."""
        self.fw.count("auth_failures")
        try:
            raise FrameNotAuthentic(f"frame 0x{frame_id:03X}: tag does not verify")
        except FrameNotAuthentic:
            self.auth_guard.failed(f"at {now_us} us")

    def open_tagged(self, untagged: Untagged, tag: int, now_us: int) -> list[Tx]:
        """SessionOpen's tag, under the key derived from the pairing key,
        the challenge on offer and the host's nonce."""
        fw = self.fw
        frame_id, data = untagged.frame_id, untagged.data
        self.untagged.remove(untagged)
        offered = self.sealed_for_offered(frame_id, data, now_us)
        if fw.session is not None or not offered:
            return self.session_open(frame_id, data, now_us, tagged=False)
        pairing_key = fw.pairing.key
        msg = fw.catalog.unpack(frame_id, data, 0, True)
        # More than one challenge may check out under the CRC (1 in 256 per
        # pair): the tag tells which host's it is.
        for challenge in offered:
            nonce = join_nonce(challenge.host_nonce, int(msg.signals["host_nonce_hi"]))
            key = SessionKey.derive(pairing_key, challenge.value, nonce) if pairing_key else None
            if key is not None and key.verify(frame_id, data, STREAM_COMMANDS, 0, tag):
                return self.open(frame_id, data, challenge.value, key, now_us)
        # The challenges it was sealed for are spent: every guess at the key
        # costs a Connect, and none is answered while a session is open.
        for challenge in offered:
            self.challenges.pop(challenge.host_nonce, None)
        if pairing_key:
            self.not_authentic(frame_id, now_us)
        fw.count("nacks_sent")
        why = "unpaired" if not pairing_key else "key"
        fw.log_event(now_us, "nack", command="SessionOpen", code="NOT_PAIRED", field=why)
        return [self.ack(frame_id, 0, NackCode.NOT_PAIRED, NackField.PAIRING, sessionless=True)]

    def sealed_for_offered(self, frame_id: int, data: bytes, now_us: int) -> list[Challenge]:
        """The live challenges this SessionOpen's CRC was sealed for."""
        return [
            c
            for c in self.challenges.values()
            if c.valid(c.value, now_us) and intact(frame_id, data, c.value, 0)
        ]

    def pair(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        fw = self.fw
        if not intact(frame_id, data):
            fw.count("e2e_crc_errors")
            return []
        msg = fw.catalog.unpack(frame_id, data, data[1])
        try:
            fw.pairing.step(int(msg.signals["step"]), int(msg.signals["data"]), now_us)
        except PairingRefused as refused:
            fw.count("nacks_sent")
            fw.log_event(
                now_us, "nack", command="Pair", code=refused.code.name, field=refused.field.name
            )
            return [self.ack(frame_id, data[1], refused.code, refused.field, sessionless=True)]
        return [self.ack(frame_id, data[1], NackCode.ACK, sessionless=True)]

    def expire(self, now_us: int) -> None:
        """A tick: the owner's heartbeat timeout, the offered challenge's life."""
        fw = self.fw
        session = fw.session
        timeout_ms = fw.heartbeat_timeout_ms + fw.faults.link_loss_delay_ms
        if session is not None and session.expired(now_us, timeout_ms):
            fw.stops.end_session(now_us, "host_link_lost")
            self.end_told = EndTold(session)
        self.prune_challenges(now_us)

    def prune_challenges(self, now_us: int) -> None:
        for nonce, offered in list(self.challenges.items()):
            if not offered.valid(offered.value, now_us):
                del self.challenges[nonce]

    def unknown(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        session = self.fw.session
        if session is not None and frame_id in COMMAND_ID_RANGE:
            check = session.freshness.check(frame_id, data, COMMAND_STREAM)
            if check.verdict is Verdict.NEW:
                self.fw.log_event(now_us, "nack", command=f"0x{frame_id:03X}", code="UNSUPPORTED")
                return [self.remember(frame_id, data, self.unsupported(frame_id, data))]
        self.fw.count("unknown_ids")
        return []

    def unsupported(self, frame_id: int, data: bytes) -> Tx:
        self.fw.count("nacks_sent")
        return self.ack(frame_id, data[1], NackCode.UNSUPPORTED, NackField.MESSAGE)

    def remember(self, frame_id: int, data: bytes, ack: Tx) -> Tx:
        if self.fw.session is not None:
            self.fw.session.last_command = StoredCommand(
                frame_id, bytes(data), ack.frame, ack.tag_frame
            )
        return ack

    def emergency_stop_frame(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        # Honoured whenever intact, from anyone, duplicate or stale: stopping
        # twice is safe, and it never waits behind another command's retries.
        fw = self.fw
        session = fw.session
        owner = session is not None and intact(frame_id, data, session.session_id, data[1])
        if not owner and not intact(frame_id, data):
            fw.count("e2e_crc_errors")
            return []
        msg = fw.catalog.unpack(frame_id, data, data[1], owner)
        raw = int(msg.signals["source"])
        try:
            source = EStopSource(raw)
        except ValueError:
            source = EStopSource.UNSPECIFIED
        fw.stops.estop(source, now_us, by_owner=owner)
        return [self.ack(frame_id, data[1], NackCode.ACK, sessionless=not owner)]

    def connect(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        fw = self.fw
        if not intact(frame_id, data):
            fw.count("e2e_crc_errors")
            return []
        msg = fw.catalog.unpack(frame_id, data, data[1])
        version = int(msg.signals["protocol_version"])
        if version != PROTOCOL_VERSION:
            fw.log_event(now_us, "nack", command="Connect", code="BAD_VALUE", version=version)
            fw.count("nacks_sent")
            return [
                self.ack(
                    frame_id,
                    data[1],
                    NackCode.BAD_VALUE,
                    NackField.PROTOCOL_VERSION,
                    sessionless=True,
                )
            ]
        if fw.session is not None:
            fw.count("refused_connects")
            return [
                self.ack(frame_id, data[1], NackCode.NOT_OWNER, NackField.MESSAGE, sessionless=True)
            ]
        nonce = int(msg.signals["host_nonce"])
        # Bound to the host (its nonce), not replaced by anyone's Connect: a
        # second host spamming Connect used to void the first's challenge
        # before its SessionOpen arrived, for as long as it kept at it. The
        # same nonce gets the same challenge again (a retried Connect); a
        # new one a challenge of its own, while fewer than MAX_CHALLENGES
        # are alive (each lives 1 s: a flood of nonces delays newcomers, it
        # never voids a challenge already given).
        self.prune_challenges(now_us)
        offered = self.challenges.get(nonce)
        if offered is None:
            if len(self.challenges) >= MAX_CHALLENGES:
                fw.count("refused_connects")
                fw.log_event(now_us, "nack", command="Connect", code="NOT_OWNER", field="CHALLENGE")
                return [
                    self.ack(
                        frame_id, data[1], NackCode.NOT_OWNER, NackField.CHALLENGE, sessionless=True
                    )
                ]
            offered = self.challenges[nonce] = new_challenge(nonce, now_us, fw.context.entropy)
            fw.log_event(now_us, "challenge", host_nonce=nonce)
        return [
            self.sealed_sessionless(
                "SessionChallenge", {"host_nonce": nonce, "challenge": offered.value}
            )
        ]

    def session_open(
        self, frame_id: int, data: bytes, now_us: int, tagged: bool = False
    ) -> list[Tx]:
        """Sealed for the challenge on offer (the session id), freshness 0;
        kept aside for its tag (``open_tagged``)."""
        fw = self.fw
        if data[1] != 0:
            fw.count("e2e_crc_errors")
            return []

        def refuse(code: NackCode, fld: NackField) -> list[Tx]:
            fw.count("nacks_sent")
            fw.log_event(now_us, "nack", command="SessionOpen", code=code.name, field=fld.name)
            return [self.ack(frame_id, 0, code, fld, sessionless=True)]

        if fw.session is not None:
            if intact(frame_id, data, fw.session.session_id, 0):
                # The owner's retry of its own SessionOpen (the ack was lost).
                last = fw.session.last_command
                if last is not None and last.data == bytes(data):
                    fw.count("duplicates")
                    return [Tx("CommandAck", {}, last.ack_frame, last.ack_tag)]
            return refuse(NackCode.NOT_OWNER, NackField.MESSAGE)
        if not self.sealed_for_offered(frame_id, data, now_us):
            # No challenge on offer, an expired one, or sealed for another.
            return refuse(NackCode.BAD_SESSION, NackField.CHALLENGE)
        if not tagged:
            self.untagged.append(Untagged(frame_id, bytes(data)))
        return []

    def open(
        self, frame_id: int, data: bytes, challenge: int, key: SessionKey, now_us: int
    ) -> list[Tx]:
        fw = self.fw
        # Single use, and the others would open nothing now (NOT_OWNER): a
        # host that comes after this session asks again.
        self.challenges.clear()
        self.end_told = None
        fw.session = DeviceSession(challenge, now_us, now_us, key)
        fw.emg_mask = fw.emg_rate_hz = 0  # a new session asks for its own stream
        fw.log_event(now_us, "session_open", session=f"{challenge:08x}", state=fw.state.name)
        ack = self.ack(frame_id, 0, NackCode.ACK)
        return [self.remember(frame_id, data, ack)]

    def heartbeat(self, frame_id: int, data: bytes, now_us: int) -> None:
        fw = self.fw
        session = fw.session
        if session is None:
            fw.count("heartbeats_without_session")
            return
        check = session.freshness.check(frame_id, data, HEARTBEAT_STREAM)
        if check.verdict is None:
            # Another session's, a corrupt one, or one from long ago: never alive.
            fw.count("foreign_frames")
            return
        if check.verdict is not Verdict.NEW:
            fw.count(f"heartbeat_{check.verdict.value}")
            return
        if check.lost:
            fw.count("lost_heartbeats", check.lost)
        session.heard(now_us)

    def command(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        fw = self.fw
        session = fw.session
        if session is not None:
            # A frame that verifies session-less too and would skip commands
            # is ambiguous: another host's session-less command that happens
            # to verify bound (1 in 256) must not run as the owner's, nor move
            # the owner's stream past its genuine commands.
            check = session.freshness.check(
                frame_id, data, COMMAND_STREAM, max_lost=0 if intact(frame_id, data) else None
            )
            if check.verdict is Verdict.NEW:
                ack = self.remember(
                    frame_id, data, self.execute(frame_id, data, check.freshness, now_us)
                )
                if self.closing:
                    # The ack went out sealed for the session; now it ends.
                    self.closing = False
                    fw.stops.end_session(now_us, "session_closed")
                after, self.after_ack = self.after_ack, []
                return [ack, *after]
            if check.verdict is Verdict.DUPLICATE:
                last = session.last_command
                if last is not None and last.frame_id == frame_id and last.data == bytes(data):
                    fw.count("duplicates")
                    return [Tx("CommandAck", {}, last.ack_frame, last.ack_tag)]
                fw.count("stale")  # same number, other content: not a retry
                return []
            if check.verdict is Verdict.STALE:
                fw.count("stale")
                fw.log_event(now_us, "stale_dropped", frame_id=frame_id, seq=check.freshness)
                return []
            if check.verdict is None and intact(frame_id, data) and self.skips(frame_id, data):
                return self.ambiguous(frame_id, data, now_us)
        if intact(frame_id, data):
            # A command without a session: refused in words a peer can read.
            code = NackCode.NOT_OWNER if session is not None else NackCode.NOT_CONNECTED
            fw.count("nacks_sent")
            fw.count("commands_without_session")
            name = fw.catalog.name_of(frame_id)
            fw.log_event(now_us, "nack", command=name, code=code.name, field="MESSAGE")
            return [self.ack(frame_id, data[1], code, NackField.MESSAGE, sessionless=True)]
        fw.count("foreign_frames")
        return []

    def skips(self, frame_id: int, data: bytes) -> bool:
        """Whether this frame verifies bound as a new command that skips some."""
        session = self.fw.session
        assert session is not None
        verdict, value = rebuild(session.freshness.last_rx(COMMAND_STREAM), data[1])
        return verdict is Verdict.NEW and intact(frame_id, data, session.session_id, value)

    def ambiguous(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        """A command that verifies both bound (skipping commands) and
        session-less: not applied, the owner's stream does not move. Called
        once the owner's tag for it verified (a host without a session sends
        no tag, so its ambiguous command goes unanswered and its retry under
        its next counter is answered). Answered twice: bound BAD_SESSION
        (detail message) for the owner, who re-seals it under its next
        freshness (docs/protocol.md, "Which reading wins"), and session-less
        NOT_OWNER for a host without a session, as any session-less command.
        An owner that read only the session-less refusal would never learn
        why its command went unanswered: it timed out, retried the identical
        frame and timed out again."""
        fw = self.fw
        fw.count("ambiguous_commands")
        fw.count("commands_without_session")  # refused as one too, as before
        fw.count("nacks_sent")
        name = fw.catalog.name_of(frame_id)
        fw.log_event(now_us, "nack", command=name, code="BAD_SESSION", field="MESSAGE")
        return [
            self.ack(frame_id, data[1], NackCode.BAD_SESSION, NackField.MESSAGE),
            self.ack(frame_id, data[1], NackCode.NOT_OWNER, NackField.MESSAGE, sessionless=True),
        ]

    def execute(self, frame_id: int, data: bytes, freshness: int, now_us: int) -> Tx:
        fw = self.fw
        try:
            msg = fw.catalog.unpack(frame_id, data, freshness, True)
        except ValueError:
            fw.count("decode_errors")
            return self.ack(frame_id, data[1], NackCode.BAD_VALUE, NackField.MESSAGE)
        try:
            fw.commands.apply(msg, now_us)
        except Nack as nack:
            fw.count("nacks_sent")
            fw.log_event(
                now_us,
                "nack",
                command=msg.name,
                code=nack.code.name,
                field=nack.field.name,
                channel=nack.channel or 0,
            )
            return self.ack(frame_id, data[1], nack.code, nack.field, nack.channel)
        fw.count("commands_applied")
        return self.ack(frame_id, data[1], NackCode.ACK)
