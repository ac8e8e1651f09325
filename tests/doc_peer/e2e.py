"""The message layer's E2E check and the receiver rule (docs/protocol.md, "Message layer").

Byte 0 is CRC-8/AUTOSAR over the E2E input, byte 1 the low byte of the
freshness. Bound to a session, the input is the session-less one (data ID,
bytes 1-7) followed by one word that never travels: the session id XOR the
freshness' bits 8-31.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

from tests.doc_peer.codec import crc8_autosar

FRESHNESS_MASK = 0xFFFFFFFF
# The page's catch-up after an outage: `last + delta + 256·k` for k = 0…4.
MAX_EXTRA_WRAPS = 4
# "Up to 4 held values are kept per stream."
MAX_HELD = 4


def e2e_input(frame_id: int, body: bytes, session_id: int | None, freshness: int) -> bytes:
    """`body` is message bytes 1-7 (counter byte first)."""
    if len(body) != 7:
        raise ValueError(f"E2E body must be message bytes 1-7, got {len(body)} bytes")
    transmitted = frame_id.to_bytes(2, "little") + body
    if session_id is None:
        return transmitted
    # The same 9 bytes as session-less, then one 32-bit word: the session id
    # XOR the freshness' bits 8-31, little-endian: 13 bytes.
    word = (session_id ^ ((freshness >> 8) & 0xFFFFFF)) & 0xFFFFFFFF
    return transmitted + word.to_bytes(4, "little")


def seal(frame_id: int, signals_word: int, freshness: int, session_id: int | None) -> bytes:
    """The 8-byte message: `signals_word` holds the signals in bits 16-63."""
    word = (signals_word & ~0xFFFF) | ((freshness & 0xFF) << 8)
    body = word.to_bytes(8, "little")[1:]
    crc = crc8_autosar(e2e_input(frame_id, body, session_id, freshness))
    return bytes([crc]) + body


def verifies(frame_id: int, message: bytes, session_id: int | None, freshness: int) -> bool:
    if session_id is not None and (freshness & 0xFF) != message[1]:
        return False
    return crc8_autosar(e2e_input(frame_id, message[1:], session_id, freshness)) == message[0]


def claims_session(frame_id: int, message: bytes, session_id: int) -> bool:
    """Whether a session-less EmergencyStop also verifies bound to
    `session_id` (page, Sessions 8: freshness bits 8-31 taken as 0, its
    counter byte the low byte). Its CRC is 8 bits, so 1 in 256 do, and the
    device then reports the stop as the owner's: `estop_by_owner` is "a
    claim: the CRC is no proof" (page, Authenticator)."""
    return verifies(frame_id, message, session_id, message[1])


class Verdict(Enum):
    NEW = "new"
    DUPLICATE = "duplicate"
    STALE = "stale"
    FAILED = "failed"  # the CRC did not verify with the rebuilt freshness
    # Found by the catch-up after an outage: "held, not used" (the frame is
    # dropped; the stream's next frame must confirm the value).
    HELD = "held"


@dataclass(frozen=True)
class Judgement:
    verdict: Verdict
    freshness: int | None
    lost: int = 0


def _anything(_freshness: int) -> bool:
    return True


@dataclass
class StreamReceiver:
    """Receiver rule for one stream at one end; `last` moves only on NEW.

    `peek*` judge without changing anything, `accept` commits a judgement:
    a peer that must choose between readings of one frame (bound, session-less,
    caught up) peeks first. `held` are the values found by the catch-up after
    an outage and not used yet (at most MAX_HELD, oldest first).
    """

    bound: bool
    last: int | None = None
    held: list[int] = field(default_factory=list)

    @property
    def _modulus(self) -> int:
        return 1 << 32 if self.bound else 256

    def peek(self, low: int, check: Callable[[int], bool]) -> Judgement:
        """The page's table; `check(freshness)` says whether the CRC verifies with it."""
        if self.last is None:
            candidate, verdict = low, Verdict.NEW
        else:
            delta = (low - self.last) % 256
            if delta == 0:
                candidate, verdict = self.last, Verdict.DUPLICATE
            elif delta <= 127:
                candidate, verdict = (self.last + delta) % self._modulus, Verdict.NEW
            else:
                candidate, verdict = (self.last - (256 - delta)) % self._modulus, Verdict.STALE
        if not check(candidate):
            return Judgement(Verdict.FAILED, None)
        return Judgement(verdict, candidate, self._lost(candidate, verdict))

    def outage_candidates(self, low: int) -> list[int]:
        """The catch-up's values, in the order they are tried (smallest first).

        The page: `last + delta + 256·k` for k = 0…4, every such value above
        `last` that was not already tried (so k = 0 only when delta is
        128-255, which the table read as stale), or `low + 256·k` when the
        stream had no frame yet in the session (k = 0 is the table's "no
        last" reading, already tried).
        """
        if not self.bound:
            return []
        if self.last is None:
            base, tried = low, {low}
        else:
            delta = (low - self.last) % 256
            base = self.last + delta
            tried = {self.last + delta} if 1 <= delta <= 127 else set()
        out = []
        for k in range(MAX_EXTRA_WRAPS + 1):
            value = base + 256 * k
            if value in tried or (self.last is not None and value <= self.last):
                continue
            if value < self._modulus:
                out.append(value)
        return out

    def peek_after_outage(
        self,
        low: int,
        check: Callable[[int], bool],
        admissible: Callable[[int], bool] = _anything,
    ) -> Judgement:
        """The page's catch-up after more than 127 lost frames: HELD if a value is found.

        Each candidate is one more 1/256 chance for a frame that is not of
        this stream at all to pass: call it only after the frame failed the
        rebuilt value and the session-less check. `admissible(freshness)`
        leaves out the values a host's own bounds refuse (see pace.py).
        """
        for candidate in self.outage_candidates(low):
            if admissible(candidate) and check(candidate):
                return Judgement(Verdict.HELD, candidate)
        return Judgement(Verdict.FAILED, None)

    def peek_confirmation(
        self,
        low: int,
        check: Callable[[int], bool],
        admissible: Callable[[int], bool] = _anything,
    ) -> Judgement:
        """NEW if the frame verifies against a held value by the table with delta 1-127.

        Any held value may be confirmed (the page); they are tried oldest first.
        """
        for held in self.held:
            delta = (low - held) % 256
            if not 1 <= delta <= 127:
                continue
            candidate = (held + delta) % self._modulus
            if admissible(candidate) and check(candidate):
                return Judgement(Verdict.NEW, candidate, self._lost(candidate, Verdict.NEW))
        return Judgement(Verdict.FAILED, None)

    def accept(self, judgement: Judgement) -> None:
        """Commit: NEW moves `last` and drops every held value; HELD keeps the value."""
        if judgement.freshness is None:
            return
        if judgement.verdict is Verdict.NEW:
            self.last = judgement.freshness
            self.held = []
        elif judgement.verdict is Verdict.HELD and judgement.freshness not in self.held:
            # A frame replayed again and again holds one value, not four.
            self.held = [*self.held, judgement.freshness][-MAX_HELD:]

    def judge(self, low: int, check: Callable[[int], bool]) -> Judgement:
        judgement = self.peek(low, check)
        self.accept(judgement)
        return judgement

    def judge_after_outage(self, low: int, check: Callable[[int], bool]) -> Judgement:
        """Confirm a held value, else look for a new one to hold (the frame is then dropped)."""
        judgement = self.peek_confirmation(low, check)
        if judgement.verdict is Verdict.FAILED:
            judgement = self.peek_after_outage(low, check)
        self.accept(judgement)
        return judgement

    def _lost(self, freshness: int, verdict: Verdict) -> int:
        if verdict is not Verdict.NEW or self.last is None:
            return 0
        return (freshness - self.last) % self._modulus - 1
