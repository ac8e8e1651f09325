"""The host link's session state, read and swapped under one lock: the
verifier (what the receiver has heard, hal/link_verifier.py), the bound
device frames waiting for their tags (hal/device_tags.py), the counters this
end seals with (session-less and the session's) and the session key.

The handshake opens the session here, the receiver judges frames against it
and learns here that the device ended it, the commands and the heartbeat
seal with it: each of them through one call that takes the lock, so the
session a frame is sealed for and the one frames are read for change at once."""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass

from hal.auth import SessionKey
from hal.catalog import Catalog
from hal.device_tags import Offered, Release, TagHold
from hal.e2e import Freshness, seal
from hal.emg_tags import EmgBatchGate
from hal.link_clock import NsClock
from hal.link_verifier import STATUS_TIMEOUT_NS, Accepted, Dropped, LinkVerifier, ReceiveView

COMMAND_STREAM = "commands"
HEARTBEAT_STREAM = "heartbeats"


@dataclass(frozen=True)
class Judged:
    """The verifier's verdict on one frame, and whether it ended the session."""

    verdict: Accepted | Dropped
    ended_session: bool


@dataclass(frozen=True)
class SealedHeartbeat:
    data: bytes
    freshness: int
    key: SessionKey | None  # None: no Authenticator follows it


class LinkSession:
    """One host's session with one device: none, opening, open, closing.

    ``check_tags`` False: bound device frames are read by their CRC alone
    (a bench's baseline without tags); ``send_tags`` False: this end's
    bound frames carry no Authenticator (``key_to_send`` is None)."""

    def __init__(
        self,
        catalog: Catalog,
        max_stream_rate_hz: float,
        clock: NsClock,
        send_tags: bool,
        check_tags: bool,
        status_timeout_ns: int = STATUS_TIMEOUT_NS,
    ) -> None:
        self._clock = clock
        self._send_tags = send_tags
        self._check_tags = check_tags
        self._lock = threading.Lock()
        self._verifier = LinkVerifier(
            catalog, max_stream_rate_hz, clock(), status_timeout_ns=status_timeout_ns
        )
        self._tag_hold = TagHold(catalog)
        # EmgSamples and their batch tags, while the session has a key
        self._emg_gate = EmgBatchGate(catalog)
        self._tx_sessionless = Freshness()
        self._tx: Freshness | None = None
        self._key: SessionKey | None = None
        self.session_id: int | None = None
        self.session_lost = False
        # when the device last ended our session (monotonic ns; None: never)
        self.session_ended_ns: int | None = None

    # ------------------------------------------------------------- reading
    @property
    def tx(self) -> Freshness | None:
        """The session this end seals for (None: no session)."""
        return self._tx

    @property
    def key_to_send(self) -> SessionKey | None:
        """The key this end's bound frames are tagged under (None: untagged)."""
        return self._key if self._send_tags else None

    @property
    def next_command_freshness(self) -> int:
        tx = self._tx
        return 0 if tx is None else tx.peek_tx(COMMAND_STREAM)

    def view(self) -> ReceiveView:
        with self._lock:
            return self._verifier.view()

    def stream_rate_hz(self, frame_id: int) -> float | None:
        with self._lock:
            return self._verifier.stream_rate_hz(frame_id)

    # ----------------------------------------------------------- lifecycle
    def begin_opening(self, challenge: int, key: SessionKey) -> None:
        """The device's SessionOpen ack is sealed for the session it opens:
        check frames against it while it is being opened."""
        with self._lock:
            self._verifier.begin_opening(challenge, key if self._check_tags else None)

    def end_opening(self) -> None:
        with self._lock:
            self._verifier.end_opening()

    def open(
        self,
        session: Freshness,
        started_ns: int | None = None,
        positions: Mapping[int, int] | None = None,
        key: SessionKey | None = None,
    ) -> None:
        """The session this end seals for and reads for, at once."""
        assert session.session_id is not None
        with self._lock:
            self._key = key
            started = self._clock() if started_ns is None else started_ns
            self._verifier.open_session(
                session.session_id, started, positions, key if self._check_tags else None
            )
            self._emg_gate.clear()
            self._tx, self.session_id, self.session_lost = session, session.session_id, False

    def set_closing(self, closing: bool) -> None:
        """We are closing the session: what follows the ack comes session-less."""
        with self._lock:
            self._verifier.set_closing(closing)

    def end(self, lost: bool = False, closing_done: bool = False) -> None:
        """Ended by us: no session to seal for or read for. ``lost``: say so
        (``session_lost``) as when the device ended it; ``closing_done``:
        and the close is over."""
        with self._lock:
            self._verifier.end_session()
            self._emg_gate.clear()
            self._tx, self.session_id, self._key = None, None, None
            if lost:
                self.session_lost = True
            if closing_done:
                self._verifier.set_closing(False)

    # ------------------------------------------------------------- receive
    def offer(self, frame_id: int, data: bytes, now_ns: int) -> Offered:
        """One device frame to the tag hold: what to judge now."""
        with self._lock:
            key = self._verifier.session_key
            if key is not None and self._emg_gate.takes(frame_id, data):
                last = self._verifier.last_read(self._emg_gate.emg_id)
                return self._emg_gate.offer(frame_id, data, now_ns, key, last)
            return self._tag_hold.offer(frame_id, data, now_ns, self._verifier.holds(frame_id))

    def expire(self, now_ns: int) -> tuple[Release, ...]:
        with self._lock:
            return self._tag_hold.expire(now_ns) + self._emg_gate.expire(now_ns)

    def judge(self, release: Release) -> Judged:
        with self._lock:
            verdict = self._verifier.accept(
                release.frame_id,
                release.data,
                release.arrived_ns,
                release.tag,
                release.batch_freshness,
                release.batch_dropped,
            )
            ended = isinstance(verdict, Accepted) and verdict.ended_session is not None
            if ended:
                # The verifier dropped the session the frame was judged in:
                # stop sealing for it in the same step.
                self._tx, self.session_id, self.session_lost = None, None, True
                self._key = None
                self.session_ended_ns = self._clock()
        return Judged(verdict, ended)

    # ---------------------------------------------------------------- send
    def seal_sessionless(self, frame_id: int, packed: bytes) -> bytes:
        with self._lock:
            return self._tx_sessionless.seal(frame_id, packed)

    def seal_command(
        self, name: str, frame_id: int, packed: bytes, session: Freshness | None
    ) -> tuple[bytes, int]:
        """A command's frame sealed for ``session`` (None: session-less) and its counter."""
        with self._lock:
            if name == "EmergencyStop":
                # Its own alive counter (never judged) and, with a session,
                # the session bound in: the device reports whose stop it was.
                counter = self._tx_sessionless.next_tx(frame_id)
                sid = session.session_id if session is not None else None
                return seal(frame_id, packed, counter, sid), counter
            if session is None:
                counter = self._tx_sessionless.next_tx(frame_id)
                return seal(frame_id, packed, counter), counter
            counter = session.next_tx(COMMAND_STREAM)
            return seal(frame_id, packed, counter, session.session_id), counter

    def seal_heartbeat(self, session: Freshness, frame_id: int, packed: bytes) -> SealedHeartbeat:
        with self._lock:
            freshness = session.peek_tx(HEARTBEAT_STREAM)
            data = session.seal(frame_id, packed, HEARTBEAT_STREAM)
            return SealedHeartbeat(data, freshness, self.key_to_send)
