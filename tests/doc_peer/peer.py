"""A protocol-3 host peer, written from docs/protocol.md alone.

It reaches the device over the serial framing (a pty, or TCP through
pyserial's `socket://` URL) or an SLCAN adapter (links.py). One reader thread
verifies and judges every device frame (the receiver rule, the catch-up after
an outage with its held values and our host's pace bound, "Which reading
wins", Sessions 7a); one heartbeat thread sends HostHeartbeat while a session
is open. Commands are sent one at a time, sealed for the session on the
shared command stream, each followed by its Authenticator ("Authentication"),
and matched to their CommandAck by (`acked_id`, `acked_seq`); a missing ack
makes the peer re-send the identical frame (and its Authenticator) up to
`max_retries` times; a bound BAD_SESSION for a frame that verifies
session-less too makes it re-seal the command under its next freshness.
Pairing (`pair`, `unpair`) is the page's "Pairing" table.

Its collaborators, one job each: session.py holds the session, its stream
numbers and the Authenticator; inbox.py verifies, judges and keeps the
device's frames. The peer sends, waits and runs the two threads.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from types import TracebackType

import serial

from tests.doc_peer import pairing
from tests.doc_peer.auth import STREAM_COMMANDS, STREAM_HEARTBEATS, VIRTUAL_DEVICE_KEY, session_key
from tests.doc_peer.catalog import (
    BY_NAME,
    NOT_ON_COMMAND_STREAM,
    PROTOCOL_VERSION,
    Code,
    Detail,
    pack_signals,
)
from tests.doc_peer.codec import crc32c
from tests.doc_peer.e2e import seal, verifies
from tests.doc_peer.inbox import ESTOP_ID, SESSION_END_STATUSES, Counters, Inbox, Received
from tests.doc_peer.links import Link, open_link
from tests.doc_peer.safety_image import chunks
from tests.doc_peer.session import AUTH_ID, PeerError, PeerSession, authenticator

__all__ = [
    "AUTH_ID",
    "DEVICE_TIMEOUT_S",
    "ESTOP_ID",
    "PAIR_ID",
    "SESSION_END_STATUSES",
    "Ack",
    "AckTimeout",
    "Counters",
    "HostPeer",
    "PeerError",
    "Received",
    "SessionRefused",
    "authenticator",
    "pulses",
    "unwrap_us",
]

# The page: the host declares the device lost after this long without a new DeviceStatus.
DEVICE_TIMEOUT_S = 0.25
REGION_SAFETY = 0
PAIR_ID = 0x0F5


@dataclass(frozen=True)
class Ack:
    acked_id: int
    acked_seq: int
    code: int
    detail: int
    detail_channel: int
    bound: bool
    message: bytes

    @classmethod
    def of(cls, frame: Received) -> Ack:
        s = frame.signals
        return cls(
            s["acked_id"],
            s["acked_seq"],
            s["code"],
            s["detail"],
            s["detail_channel"],
            frame.bound,
            frame.message,
        )

    @property
    def ok(self) -> bool:
        return self.code == Code.ACK

    def describe(self) -> str:
        return (
            f"ack of 0x{self.acked_id:03X} seq {self.acked_seq}: code {self.code}"
            f" detail {self.detail} channel {self.detail_channel}"
        )


class AckTimeout(PeerError):
    """No ack after every retry: the command's effect is unknown."""


class SessionRefused(PeerError):
    def __init__(self, ack: Ack) -> None:
        super().__init__(f"session refused: {ack.describe()}")
        self.ack = ack


class HostPeer:
    def __init__(
        self,
        port: str,
        *,
        ack_timeout_s: float = 0.1,
        max_retries: int = 2,
        heartbeat_period_s: float = 0.05,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        pairing_key: bytes = VIRTUAL_DEVICE_KEY,
    ) -> None:
        """`port`: a device address (links.open_link: `serial:PATH`,
        `serial:socket://HOST:PORT`, `can:slcan:PATH`, or a bare pty path).
        `clock_ns` is the clock of the pace bound (pace.py); a test may give its own.
        `pairing_key`: the key shared with the device (protocol 3, "Pairing")."""
        self.pairing_key = pairing_key
        self.last_session_open = b""
        # The page's "Timing defaults" table: what a host may be configured to.
        for name, value, low, high in (
            ("ack_timeout_s", ack_timeout_s, 0.005, 1.0),
            ("max_retries", max_retries, 0, 5),
            ("heartbeat_period_s", heartbeat_period_s, 0.010, 0.5),
        ):
            if not low <= value <= high:
                raise ValueError(f"HostPeer {name} = {value} outside the page's {low}-{high}")
        self.port = port
        self.ack_timeout_s = ack_timeout_s
        self.max_retries = max_retries
        self.heartbeat_period_s = heartbeat_period_s
        self._clock_ns = clock_ns
        self._cond = threading.Condition()
        self._session = PeerSession()
        # The receive path; `frames` and `counters` are its own objects, never replaced.
        self.inbox = Inbox(self._cond, self._session, clock_ns)
        self.frames: list[Received] = self.inbox.frames
        self.counters: Counters = self.inbox.counters
        # Every frame this peer wrote, in order: what any node on the link saw.
        self.sent: list[tuple[int, bytes]] = []
        self.heartbeats_enabled = True
        # Simulated one-way outages: frames read off the line and dropped,
        # all of them (`deaf`) or those of some message ids (`deaf_to`).
        self.deaf = False
        self.deaf_to: frozenset[int] = frozenset()
        # Simulated lost acks: this many CommandAck frames are dropped unread.
        self.drop_acks = 0
        self.last_heartbeat_sent_s: float | None = None
        # The reader found the link closed (TCP: the device closed our connection).
        self.link_closed = False

        self._link: Link | None = None
        self._write_lock = threading.Lock()
        self._command_lock = threading.Lock()
        # Held by the heartbeat thread for a whole beat (the frame and its
        # Authenticator): `beats_held` takes it so that no beat goes out
        # between two frames a test must keep adjacent.
        self._beat_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._t0 = time.monotonic()

    # -- lifecycle -------------------------------------------------------

    def open(self) -> HostPeer:
        self._link = open_link(self.port)
        self._stop.clear()
        self._threads = [
            threading.Thread(target=self._read_loop, name="peer-reader", daemon=True),
            threading.Thread(target=self._heartbeat_loop, name="peer-heartbeat", daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads = []
        if self._link is not None:
            self._link.close()
            self._link = None

    def __enter__(self) -> HostPeer:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- session ---------------------------------------------------------

    @property
    def session_id(self) -> int | None:
        with self._cond:
            return self._session.id

    def connect(
        self, host_nonce: int | None = None, protocol_version: int = PROTOCOL_VERSION
    ) -> int:
        """Connect -> SessionChallenge -> SessionOpen -> ACK; returns the session id."""
        nonce = secrets.randbelow(1 << 16) if host_nonce is None else host_nonce
        challenge = self.request_challenge(nonce, protocol_version)
        self.open_session(challenge, protocol_version)
        return challenge

    def request_challenge(
        self,
        host_nonce: int,
        protocol_version: int = PROTOCOL_VERSION,
        *,
        unused_too: bool = False,
    ) -> int:
        """Send Connect until a challenge (or a refusal) comes back.

        A retry is a *new* Connect (next alive counter) with the same nonce:
        the page gives it the same challenge while that one lives. The
        SessionChallenge is matched by its nonce, never by its counter (page,
        Sessions 7a); a refusal is taken only if its `acked_seq` is the
        counter byte of one of the Connects sent here, and a challenge for the
        nonce wins over it: after a refusal the peer still waits one ack
        timeout for a challenge (the refusal may be of another node's Connect
        that shared the counter byte). `unused_too`: the peer holds a session
        and plays another host here, whose answer is a session-less frame its
        own session does not use (see Received.used).
        """
        with self._cond:
            self._session.connect_nonce = host_nonce & 0xFFFF
        start = self.mark()
        sent: set[int] = set()

        def challenge(frame: Received) -> bool:
            return frame.name == "SessionChallenge" and frame.signals["host_nonce"] == host_nonce

        def answers(frame: Received) -> bool:
            return challenge(frame) or (
                frame.name == "CommandAck"
                and frame.signals["acked_id"] == 0x0F0
                and frame.signals["acked_seq"] in sent
            )

        for _ in range(1 + self.max_retries):
            with self._cond:
                counter = self._session.next_connect()
            word = pack_signals(
                BY_NAME["Connect"], {"host_nonce": host_nonce, "protocol_version": protocol_version}
            )
            sent.add(counter)
            self.send_message(0x0F0, seal(0x0F0, word, counter, None))
            answer = self.wait_for(answers, self.ack_timeout_s, start, unused_too=unused_too)
            if answer is None:
                self.counters.retries += 1
                continue
            if answer.name == "CommandAck":
                won = self.wait_for(challenge, self.ack_timeout_s, start, unused_too=unused_too)
                if won is None:
                    raise SessionRefused(Ack.of(answer))
                answer = won
            return answer.signals["challenge"]
        raise AckTimeout("no SessionChallenge for Connect")

    def open_session(self, challenge: int, protocol_version: int = PROTOCOL_VERSION) -> Ack:
        """SessionOpen sealed for the session whose id is the challenge,
        freshness 0, with bits 16-63 of a 64-bit nonce whose bits 0-15 the
        Connect carried, and its Authenticator under the session key.
        (`protocol_version` travels in Connect only since protocol 3.)"""
        nonce_hi = secrets.randbits(48)
        with self._cond:
            nonce = (nonce_hi << 16) | self._session.connect_nonce
            self.inbox.begin_session(challenge)
            self._session.key = session_key(self.pairing_key, challenge, nonce)
        word = pack_signals(BY_NAME["SessionOpen"], {"host_nonce_hi": nonce_hi})
        frame = seal(0x0F2, word, 0, challenge)
        self.last_session_open = frame
        with self._cond:
            auth = self._session.tagged(0x0F2, frame, STREAM_COMMANDS, 0)
        ack = self._exchange(0x0F2, 0, frame, auth)
        with self._cond:
            if ack.ok and ack.bound:
                self._session.confirmed = True
            else:
                self.inbox.end_session()
        if not (ack.ok and ack.bound):  # an ACK must be sealed for the new session
            raise SessionRefused(ack)
        return ack

    def close_session(self, reason: int = 0) -> Ack:
        ack = self.command("CloseSession", reason=reason)
        if ack.ok:
            with self._cond:
                self.inbox.end_session()
        return ack

    def adopt_session(self, session_id: int) -> None:
        """Hold `session_id` as opened and acked, without a handshake.

        For frames fed by hand through `receive` (no device): a test of the
        peer's own receiving rules.
        """
        with self._cond:
            self.inbox.begin_session(session_id)
            self._session.confirmed = True

    # -- commands --------------------------------------------------------

    def command(self, name: str, **raw: int) -> Ack:
        """Send one command of the command stream and wait for its ack (raw signal values)."""
        message = BY_NAME[name]
        if not message.host_to_device or name in NOT_ON_COMMAND_STREAM or name == "SessionOpen":
            raise ValueError(f"{name} is not a command of the command stream")
        word = pack_signals(message, raw)
        with self._command_lock:
            # "Which reading wins": a bound BAD_SESSION for a frame that
            # verifies session-less too says the device found it ambiguous;
            # the same command goes again under the next freshness (the
            # identical frame would be ambiguous again), max_retries + 1 times.
            for _ in range(self.max_retries + 2):
                with self._cond:
                    session_id = self._session.id
                    freshness = self._session.next_command()
                    frame = seal(message.frame_id, word, freshness, session_id)
                    auth = self._session.tagged(message.frame_id, frame, STREAM_COMMANDS, freshness)
                ack = self._exchange(message.frame_id, freshness & 0xFF, frame, auth)
                if not (_ambiguous_refusal(ack) and verifies(message.frame_id, frame, None, 0)):
                    return ack
                self.counters.reseals += 1
            return ack

    # -- pairing ("Pairing") ---------------------------------------------

    def pair(self, key: bytes) -> Ack:
        """Pair steps 0-4 (the key, then its commit), each acked session-less.

        Returns the first refusal, or the commit's ack; on ACK the peer
        uses `key` from its next session on.
        """
        ack = self.pair_steps(pairing.steps(key))
        if ack.ok:
            self.pairing_key = key
        return ack

    def pair_steps(self, steps: list[tuple[int, int]]) -> Ack:
        """Any Pair frames (step, data) in order: the first refusal or the last ack."""
        ack: Ack | None = None
        with self._command_lock:
            for step, data in steps:
                with self._cond:
                    counter = self._session.next_sessionless()
                word = pack_signals(BY_NAME["Pair"], {"step": step, "data": data})
                ack = self._exchange(PAIR_ID, counter, seal(PAIR_ID, word, counter, None))
                if not ack.ok:
                    return ack
        if ack is None:
            raise ValueError("no Pair step to send")
        return ack

    def unpair(self) -> Ack:
        return self.pair_steps([(pairing.STEP_UNPAIR, 0)])

    def reserve_command_freshness(self) -> int:
        """Take the next number of the session's command stream, for a hand-made frame."""
        with self._cond:
            return self._session.reserve_command()

    @property
    def heartbeat_freshness(self) -> int:
        """The freshness the session's next HostHeartbeat will carry."""
        with self._cond:
            return self._session.heartbeat_next

    def restore_command_freshness(self, freshness: int) -> None:
        """Give back the number last reserved: a hand-made frame the device did not use."""
        with self._cond:
            self._session.restore_command(freshness)

    def last_sent(self, frame_id: int) -> tuple[bytes, bytes]:
        """The last frame of `frame_id` this peer sent and the Authenticator sent for it."""
        with self._write_lock:
            sent = list(self.sent)
        for index in range(len(sent) - 1, -1, -1):
            if sent[index][0] != frame_id:
                continue
            frame = sent[index][1]
            for later_id, later in sent[index + 1 :]:
                if (
                    later_id == AUTH_ID
                    and later[1] == frame[1]
                    and later[2:4] == frame_id.to_bytes(2, "little")
                ):
                    return frame, later
            break
        raise PeerError(f"no tagged 0x{frame_id:03X} sent")

    def set_channel(
        self, channel: int, current_ma: float, pulse_width_us: int = 200, frequency_hz: float = 20.0
    ) -> Ack:
        return self.command(
            "SetChannel",
            channel=channel,
            current_ma=round(current_ma * 10),
            pulse_width_us=pulse_width_us,
            frequency_hz=round(frequency_hz * 10),
        )

    def set_ceiling(self, channel: int, ceiling_ma: float) -> Ack:
        return self.command("SetCeiling", channel=channel, ceiling_ma=round(ceiling_ma * 10))

    def arm(self, armed: bool) -> Ack:
        return self.command("Arm", armed=int(armed))

    def set_phase(self, phase: int) -> Ack:
        return self.command("SetPhase", phase=phase)

    def store_safety_config(self, image: bytes) -> Ack:
        """StoreBegin, one StoreWrite per 4 bytes, StoreCommit with the image's CRC-32C.

        Returns the first NACK, or the commit's ack.
        """
        ack = self.command("StoreBegin", region=REGION_SAFETY, length_bytes=len(image))
        if not ack.ok:
            return ack
        for index, data in enumerate(chunks(image)):
            ack = self.command("StoreWrite", region=REGION_SAFETY, chunk=index, data=data)
            if not ack.ok:
                return ack
        return self.command("StoreCommit", region=REGION_SAFETY, image_crc=crc32c(image))

    def emergency_stop(self, source: int, *, bound: bool = True, copies: int = 3) -> list[int]:
        """Send EmergencyStop `copies` times back to back; returns their counter bytes.

        Page, Sessions 8: our host sends it "3 times back to back, bound,
        session-less, bound" (more copies go on alternating). Without a
        session, or with `bound` False (the peer plays another host), every
        copy is session-less. Bound to the session a copy carries the session
        id and freshness bits 8-31 = 0; the counter byte is one alive counter
        for every copy (never judged by the device).
        """
        word = pack_signals(BY_NAME["EmergencyStop"], {"source": source})
        counters = []
        for copy in range(copies):
            with self._cond:
                counter = self._session.next_estop()
                session_id = self._session.id if bound and copy % 2 == 0 else None
            self.send_message(ESTOP_ID, seal(ESTOP_ID, word, counter, session_id))
            counters.append(counter)
        return counters

    def send_tagged(self, frame_id: int, frame: bytes, freshness: int) -> None:
        """A hand-made frame of the command stream and its Authenticator."""
        self.send_message(frame_id, frame)
        with self._cond:
            auth = self._session.tagged(frame_id, frame, STREAM_COMMANDS, freshness)
        if auth is not None:
            self.send_message(AUTH_ID, auth)

    def command_authenticator(self, frame_id: int, frame: bytes, freshness: int) -> bytes:
        """The Authenticator of a hand-made frame of the session's command stream."""
        with self._cond:
            auth = self._session.tagged(frame_id, frame, STREAM_COMMANDS, freshness)
        if auth is None:
            raise PeerError("no session: nothing to tag for")
        return auth

    def _exchange(self, frame_id: int, seq: int, frame: bytes, auth: bytes | None = None) -> Ack:
        start = self.mark()
        # A bound BAD_SESSION for a frame that does not verify session-less
        # answers another node's frame with the same number: ignored.
        sessionless_too = verifies(frame_id, frame, None, 0)

        def answers(r: Received) -> bool:
            return (
                r.name == "CommandAck"
                and r.signals["acked_id"] == frame_id
                and r.signals["acked_seq"] == seq
                and (sessionless_too or not _ambiguous_refusal(Ack.of(r)))
            )

        for _ in range(1 + self.max_retries):
            self.send_message(frame_id, frame)
            if auth is not None:
                self.send_message(AUTH_ID, auth)
            answer = self.wait_for(answers, self.ack_timeout_s, start)
            if answer is not None:
                return Ack.of(answer)
            self.counters.retries += 1
        raise AckTimeout(f"no ack for 0x{frame_id:03X} seq {seq}")

    def wait_ack(
        self,
        frame_id: int,
        seq: int,
        timeout_s: float,
        start: int = 0,
        *,
        unused_too: bool = False,
    ) -> Ack | None:
        answer = self.wait_for(
            lambda r: (
                r.name == "CommandAck"
                and r.signals["acked_id"] == frame_id
                and r.signals["acked_seq"] == seq
            ),
            timeout_s,
            start,
            unused_too=unused_too,
        )
        return None if answer is None else Ack.of(answer)

    # -- raw I/O ---------------------------------------------------------

    def send_message(self, frame_id: int, message: bytes) -> None:
        link = self._link
        if link is None:
            raise PeerError("peer is not open")
        with self._write_lock:
            link.send(frame_id, message)
            self.sent.append((frame_id, message))

    def _heartbeat_loop(self) -> None:
        word_message = BY_NAME["HostHeartbeat"]
        while not self._stop.wait(self.heartbeat_period_s):
            with self._beat_lock:
                with self._cond:
                    session_id = self._session.id
                    if session_id is None or not self.heartbeats_enabled:
                        continue
                    freshness = self._session.next_heartbeat()
                now = time.monotonic()
                host_time_ms = int((now - self._t0) * 1000) & 0xFFFFFFFF
                word = pack_signals(word_message, {"host_time_ms": host_time_ms})
                # Taken before the write: the device cannot have it earlier.
                self.last_heartbeat_sent_s = now
                try:
                    beat = seal(0x080, word, freshness, session_id)
                    self.send_message(0x080, beat)
                    with self._cond:
                        auth = self._session.tagged(0x080, beat, STREAM_HEARTBEATS, freshness)
                    if auth is not None:
                        self.send_message(AUTH_ID, auth)
                except (PeerError, serial.SerialException, OSError):
                    return

    @contextmanager
    def beats_held(self) -> Iterator[None]:
        """No heartbeat goes out inside: one already under way is finished
        first (its frame and its Authenticator), the next waits. The page's
        bound frames that await a tag include the owner's own heartbeats, so
        a test that places frames between a frame and its tag holds them."""
        with self._beat_lock:
            yield

    def _read_loop(self) -> None:
        link = self._link
        assert link is not None
        while not self._stop.is_set():
            try:
                frames = link.receive()
            except (serial.SerialException, OSError, TypeError):
                with self._cond:
                    self.link_closed = True
                    self._cond.notify_all()
                return
            for frame_id, payload in frames:
                if self.deaf or frame_id in self.deaf_to:
                    continue
                if frame_id == 0x020 and self.drop_acks > 0:
                    self.drop_acks -= 1
                    continue
                self.inbox.accept(frame_id, payload)

    def receive(self, frame_id: int, message: bytes) -> None:
        """Judge one deframed device frame, as the reader thread does."""
        self.inbox.accept(frame_id, message)

    # -- observation -----------------------------------------------------

    def mark(self) -> int:
        with self._cond:
            return len(self.frames)

    def wait_for(
        self,
        predicate: Callable[[Received], bool],
        timeout_s: float,
        start: int = 0,
        *,
        unused_too: bool = False,
    ) -> Received | None:
        """The first delivered frame from index `start` on that satisfies `predicate`.

        Only used frames (see Received.used) unless `unused_too`.
        """
        deadline = time.monotonic() + timeout_s
        index = start
        with self._cond:
            while True:
                while index < len(self.frames):
                    frame = self.frames[index]
                    index += 1
                    if (frame.used or unused_too) and predicate(frame):
                        return frame
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)

    def wait_status(
        self, predicate: Callable[[Mapping[str, int]], bool], timeout_s: float, start: int = 0
    ) -> Received | None:
        return self.wait_for(
            lambda r: r.name == "DeviceStatus" and predicate(r.signals), timeout_s, start
        )

    def device_lost(self, timeout_s: float = DEVICE_TIMEOUT_S) -> bool:
        """No new DeviceStatus (the device heartbeat) for `timeout_s`."""
        with self._cond:
            last = self.inbox.last_status_s
        return last is None or time.monotonic() - last > timeout_s

    def since(self, start: int, name: str) -> list[Received]:
        with self._cond:
            return [f for f in self.frames[start:] if f.name == name and f.used]

    def latest(self, name: str) -> Received | None:
        with self._cond:
            for frame in reversed(self.frames):
                if frame.name == name and frame.used:
                    return frame
        return None


def _ambiguous_refusal(ack: Ack) -> bool:
    """The device's bound answer to an ambiguous command ("Which reading wins")."""
    return ack.bound and ack.code == Code.BAD_SESSION and ack.detail == Detail.MESSAGE


def unwrap_us(stamps: list[int]) -> list[int]:
    """Unwrap 32-bit device microseconds by the shortest signed distance to the latest stamp."""
    out: list[int] = []
    for stamp in stamps:
        if not out:
            out.append(stamp)
            continue
        step = (stamp - out[-1]) % (1 << 32)
        if step >= 1 << 31:
            step -= 1 << 32
        out.append(out[-1] + step)
    return out


def pulses(frames: list[Received], channel: int) -> list[tuple[int, int]]:
    """(device time in us, unwrapped; current in 0.1 mA) of one channel's PulseSync reports."""
    mine = [f for f in frames if f.name == "PulseSync" and f.signals["channel"] == channel]
    times = unwrap_us([f.signals["device_time_us"] for f in mine])
    return [(t, f.signals["current_ma"]) for t, f in zip(times, mine, strict=True)]
