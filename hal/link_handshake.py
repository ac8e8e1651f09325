"""Opening a session: Connect (session-less) with the low bits of a fresh
host nonce, the device's single-use challenge for it, then SessionOpen
sealed for that challenge under the session key derived from the pairing
key, the challenge and the nonce (hal/auth.py). A refusal of our Connect
(another host's session is live, another protocol version) is a
CommandRejected; no answer, a CommandTimeout."""

from __future__ import annotations

import threading
from dataclasses import dataclass

from hal.auth import CONNECT_NONCE_BITS, SessionKey, new_host_nonce, split_nonce
from hal.catalog import Decoded
from hal.counters import Count
from hal.e2e import Freshness
from hal.entropy import SYSTEM_ENTROPY, Entropy
from hal.errors import CommandRejected, CommandTimeout, NotPaired
from hal.link_clock import wait_event
from hal.link_commands import CommandPipeline, rejection
from hal.link_parts import LinkParts
from hal.protocol import PROTOCOL_VERSION, NackCode


@dataclass
class _ChallengeWait:
    nonce: int
    done: threading.Event
    challenge: int | None = None
    refusal: Decoded | None = None
    counter: int = -1  # our Connect's alive counter: a refusal must name it


class Handshake:
    def __init__(
        self, parts: LinkParts, commands: CommandPipeline, entropy: Entropy = SYSTEM_ENTROPY
    ) -> None:
        self._p = parts
        self._commands = commands
        self._entropy = entropy
        self._connect_id = parts.catalog.frame_id("Connect")
        self._challenge_wait: _ChallengeWait | None = None

    def connect(self, pairing_key: bytes | None, description: str) -> Decoded:
        """Open a session with the device on ``description`` (the
        transport's, for the errors): the SessionOpen ack."""
        if pairing_key is None:
            raise NotPaired(f"this host is not paired with the device on {description}")
        with self._commands.queue:
            nonce = new_host_nonce(self._entropy)
            challenge, nonce = self._hello(nonce)
            session = Freshness(challenge)
            key = SessionKey.derive(pairing_key, challenge, nonce)
            signals = {"host_nonce_hi": split_nonce(nonce)[1]}
            # The device's ack is sealed for the session it opens: check
            # frames against it while it is being opened.
            self._p.session.begin_opening(challenge, key)
            try:
                ack = self._commands.exchange(
                    "SessionOpen", signals, 1 + self._p.timing.max_retries, 1, session, key=key
                )
            except CommandRejected as exc:
                self._p.session.end_opening()
                if exc.code is NackCode.NOT_PAIRED:
                    raise NotPaired(
                        f"the device on {description} refused this host's "
                        "pairing key (not paired with it, or re-keyed since)"
                    ) from exc
                raise
            except BaseException:
                self._p.session.end_opening()
                raise
            self._p.session.open(session, key=key)
        self._p.listeners.tell_session(True)
        return ack

    def _hello(self, nonce: int) -> tuple[int, int]:
        """Connect until the device answers with a challenge for our nonce
        (its low 16 bits travel in Connect; each retry draws them afresh,
        so the nonce the key is derived from is the answered one's)."""
        attempts = 1 + self._p.timing.max_retries
        for attempt in range(attempts):
            if attempt:
                self._p.counters.bump(Count.RETRIES)
            if attempt:
                nonce = (nonce & ~0xFFFF) | self._entropy.randbits(CONNECT_NONCE_BITS)
            wait = _ChallengeWait(split_nonce(nonce)[0], threading.Event())
            frame_id, packed = self._p.catalog.pack(
                "Connect", {"host_nonce": wait.nonce, "protocol_version": PROTOCOL_VERSION}
            )
            frame = frame_id, self._p.session.seal_sessionless(frame_id, packed)
            wait.counter = frame[1][1]
            self._challenge_wait = wait
            self._p.sender.send(frame)
            answered = wait_event(wait.done, self._p.timing.ack_timeout_s, self._p.clock)
            self._challenge_wait = None
            # A challenge for our nonce wins over a refusal: on a shared bus
            # another node's refused Connect may carry our counter byte too.
            if answered and wait.challenge is not None:
                return wait.challenge, nonce
            if wait.refusal is not None:
                raise rejection("Connect", wait.refusal, None)
        self._p.counters.bump(Count.ACK_TIMEOUTS)
        raise CommandTimeout(f"Connect: no challenge after {attempts} attempt(s)")

    def on_challenge(self, msg: Decoded) -> None:
        """A SessionChallenge: taken only if it is for our nonce."""
        wait = self._challenge_wait
        if wait is not None and int(msg.signals["host_nonce"]) == wait.nonce:
            wait.challenge = int(msg.signals["challenge"])
            wait.done.set()

    def on_ack(self, msg: Decoded) -> bool:
        """A CommandAck while our Connect waits: whether it was about a
        Connect (ours refused, or another node's: counted unmatched)."""
        wait = self._challenge_wait
        if wait is None or int(msg.signals["acked_id"]) != self._connect_id:
            return False
        if int(msg.signals["acked_seq"]) != wait.counter:
            # another node's Connect refused (a second host, a v1 peer)
            self._p.counters.bump(Count.UNMATCHED_ACKS)
            return True
        wait.refusal = msg
        wait.done.set()
        return True
