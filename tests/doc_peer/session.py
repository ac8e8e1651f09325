"""The peer's session and its crypto: which session it holds, the numbers of
its streams, and the Authenticator of a bound frame (docs/protocol.md,
"Sessions" and "Authentication").

Not thread-safe on its own: the peer holds its one condition around every
call, the same lock its receive path (inbox.py) reads the session under.
"""

from __future__ import annotations

from tests.doc_peer.auth import tag
from tests.doc_peer.catalog import BY_NAME, pack_signals
from tests.doc_peer.e2e import seal

AUTH_ID = 0x0F4


class PeerError(RuntimeError):
    pass


def authenticator(tagged_id: int, counter: int, tag_value: int) -> bytes:
    """The Authenticator message: `tagged_id`, `tag`, counter byte = the
    tagged frame's byte 1, CRC session-less ("Authentication")."""
    word = pack_signals(BY_NAME["Authenticator"], {"tagged_id": tagged_id, "tag": tag_value})
    return seal(AUTH_ID, word, counter, None)


class PeerSession:
    """The session the peer holds (or none) and the counters of what it sends.

    Session-bound: the id, whether SessionOpen was acked, the session key, and
    the freshness of the command and heartbeat streams (SessionOpen is command
    0). Session-less: the alive counters of Connect, of commands sent without
    a session (Pair too) and of EmergencyStop, one byte each.
    """

    def __init__(self) -> None:
        self.id: int | None = None
        self.confirmed = False
        self.key: bytes | None = None
        # The last Connect's host_nonce (the 64-bit nonce's bits 0-15).
        self.connect_nonce = 0
        self.start_ns = 0
        self._command_next = 0
        self._heartbeat_next = 0
        self._connect_counter = 0
        self._sessionless_command_counter = 0
        self._estop_counter = 0

    def begin(self, session_id: int, start_ns: int) -> None:
        self.id = session_id
        self.confirmed = False
        self._command_next = 1  # SessionOpen is command 0
        self._heartbeat_next = 0
        self.start_ns = start_ns

    def clear(self) -> None:
        self.id = None
        self.confirmed = False

    @property
    def heartbeat_next(self) -> int:
        return self._heartbeat_next

    def next_heartbeat(self) -> int:
        freshness = self._heartbeat_next
        self._heartbeat_next += 1
        return freshness

    def next_command(self) -> int:
        """The next freshness of the session's command stream, or else the
        session-less command counter byte."""
        if self.id is None:
            return self.next_sessionless()
        freshness = self._command_next
        self._command_next += 1
        return freshness

    def reserve_command(self) -> int:
        if self.id is None:
            raise PeerError("no session: the command stream has no freshness")
        return self.next_command()

    def restore_command(self, freshness: int) -> None:
        if self._command_next != freshness + 1:
            raise PeerError(f"{freshness} is not the last number reserved")
        self._command_next = freshness

    def next_sessionless(self) -> int:
        counter = self._sessionless_command_counter
        self._sessionless_command_counter = (counter + 1) % 256
        return counter

    def next_connect(self) -> int:
        counter = self._connect_counter
        self._connect_counter = (counter + 1) % 256
        return counter

    def next_estop(self) -> int:
        counter = self._estop_counter
        self._estop_counter = (counter + 1) % 256
        return counter

    def tagged(self, frame_id: int, frame: bytes, stream: int, freshness: int) -> bytes | None:
        """The Authenticator message for a bound frame, or None without a session."""
        if self.key is None or self.id is None:
            return None
        return authenticator(
            frame_id, frame[1], tag(self.key, frame_id, frame, self.id, stream, freshness)
        )
