"""The host link's command pipeline: a command sealed for the session and
followed by its Authenticator, sent and re-sent until its ack comes or the
retries run out, re-sealed when the device found it ambiguous; the commands
waiting for acks, matched by the receiver; an e-stop that never queues
behind a command in progress.

One command exchange at a time (``queue``): a command waits for the one in
progress. The table of commands waiting for acks has its own lock, held
only to add, find or remove one."""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass

from hal.auth import STREAM_COMMANDS, SessionKey
from hal.catalog import Decoded
from hal.counters import Count
from hal.e2e import Freshness, intact, seal
from hal.errors import CommandRejected, CommandTimeout
from hal.latency_trace import mark
from hal.link_clock import wait_event
from hal.link_parts import LinkParts
from hal.link_sender import authenticator
from hal.protocol import NackCode, NackField


@dataclass
class _Pending:
    frame_id: int
    seq: int
    done: threading.Event
    ack: Decoded | None = None
    # The frame verifies session-less too: a bound BAD_SESSION may be the
    # device's answer that it is ambiguous (a frame that does not can never
    # be, so such an ack is another frame's: a stranger's with our number).
    may_be_ambiguous: bool = False


def resealable(name: str, session: Freshness | None) -> bool:
    """A command bound to a session on the command stream (not SessionOpen,
    whose freshness is 0, nor EmergencyStop, honoured whatever it carries)."""
    return session is not None and name not in ("SessionOpen", "EmergencyStop")


def rejection(command: str, ack: Decoded, channel: int | None) -> CommandRejected:
    """The CommandRejected a NACK means (an unknown code reads as BAD_VALUE)."""
    code = int(ack.signals["code"])
    detail = int(ack.signals["detail"])
    detail_channel = int(ack.signals.get("detail_channel", 0)) or None
    try:
        nack = NackCode(code)
    except ValueError:
        nack = NackCode.BAD_VALUE
    try:
        fld = NackField(detail)
    except ValueError:
        fld = NackField.NONE
    return CommandRejected(command, nack, fld, channel if channel is not None else detail_channel)


class CommandPipeline:
    def __init__(self, parts: LinkParts) -> None:
        self._p = parts
        self._session_open_id = parts.catalog.frame_id("SessionOpen")
        # One command exchange at a time (emergency_stop does not queue here).
        self.queue = threading.Lock()
        self._pending_lock = threading.Lock()
        self._pending: dict[tuple[int, int], _Pending] = {}

    def command(self, name: str, signals: Mapping[str, float | int], strict: bool) -> Decoded:
        with self.queue:
            return self.exchange(
                name, signals, 1 + self._p.timing.max_retries, 1, self._p.session.tx, strict
            )

    def emergency_stop(self, source: int) -> Decoded:
        """Not queued: in a session the copies alternate bound and session-less."""
        return self.exchange(
            "EmergencyStop",
            {"source": source},
            1 + self._p.timing.max_retries,
            self._p.timing.estop_copies,
            self._p.session.tx,
        )

    def exchange(
        self,
        name: str,
        signals: Mapping[str, float | int],
        attempts: int,
        copies: int,
        session: Freshness | None,
        strict: bool = True,
        key: SessionKey | None = None,
    ) -> Decoded:
        """One command sealed for ``session`` (None: session-less), its
        ack, retried and re-sealed; the command listeners told its outcome.
        ``key``: the tags' key (the session's unless given: SessionOpen's
        is the session being opened)."""
        key = key if key is not None else self._p.session.key_to_send
        sent_ns = self._p.clock()
        counter = -1
        try:
            # A command the device found ambiguous (it verifies session-less
            # too and skips commands: earlier ones were lost) was not applied
            # and never will be under this freshness: re-seal it under the
            # next one, as the page says, at most ``attempts`` times.
            for _ in range(attempts if resealable(name, session) else 1):
                mark("h_command")
                frame_id, packed = self._p.catalog.pack(name, signals, strict)
                mark("h_packed", frame_id)
                data, counter = self._p.session.seal_command(name, frame_id, packed, session)
                frames = self._frames(name, frame_id, data, counter, copies, session, key)
                mark("h_sealed", frame_id)
                ambiguous = resealable(name, session) and intact(frame_id, data)
                ack = self._await_ack(name, frames, counter, attempts, ambiguous)
                if not (ambiguous and int(ack.signals["code"]) == NackCode.BAD_SESSION):
                    break
                self._p.counters.bump(Count.RESEALS)
            self._raise_nack(name, signals, ack)
        except (CommandRejected, CommandTimeout) as exc:
            self._p.listeners.tell_command(name, signals, counter, sent_ns, exc)
            raise
        self._p.listeners.tell_command(name, signals, counter, sent_ns, ack)
        return ack

    def _frames(
        self,
        name: str,
        frame_id: int,
        data: bytes,
        counter: int,
        copies: int,
        session: Freshness | None,
        key: SessionKey | None,
    ) -> list[tuple[int, bytes]]:
        """What one attempt sends, in order."""
        frames = [(frame_id, data)] * copies
        if name != "EmergencyStop" and session is not None and key is not None:
            # The device uses a bound frame only once its tag
            # verifies: a retry re-sends both, identical.
            tagged = authenticator(self._p.catalog, frame_id, data, STREAM_COMMANDS, counter, key)
            frames = [(frame_id, data), tagged] * copies
        if name == "EmergencyStop" and session is not None:
            # Every other copy session-less: the device honours that
            # one from anyone, so the stop still lands when the device
            # has already ended the session we believe we hold (a
            # stalled host, before two session-less statuses told it
            # so) or another host owns it.
            unbound = frame_id, seal(frame_id, data, counter)
            frames = [(frame_id, data) if i % 2 == 0 else unbound for i in range(max(copies, 2))]
        return frames

    def _await_ack(
        self,
        name: str,
        frames: list[tuple[int, bytes]],
        counter: int,
        attempts: int,
        may_be_ambiguous: bool = False,
    ) -> Decoded:
        frame_id = frames[0][0]
        key = (frame_id, counter & 0xFF)
        pending = _Pending(frame_id, counter, threading.Event(), None, may_be_ambiguous)
        with self._pending_lock:
            self._pending[key] = pending
        try:
            for attempt in range(attempts):
                if attempt:
                    self._p.counters.bump(Count.RETRIES)
                self._p.sender.send_all(frames)
                mark("h_written", frame_id)
                if wait_event(pending.done, self._p.timing.ack_timeout_s, self._p.clock):
                    mark("h_ack_woke", frame_id)
                    break
            else:
                self._p.counters.bump(Count.ACK_TIMEOUTS)
                raise CommandTimeout(
                    f"{name}: no ack after {attempts} attempt(s) of "
                    f"{self._p.timing.ack_timeout_s * 1000:.0f} ms"
                )
        finally:
            with self._pending_lock:
                self._pending.pop(key, None)
        ack = pending.ack
        assert ack is not None
        return ack

    def _raise_nack(self, name: str, signals: Mapping[str, float | int], ack: Decoded) -> None:
        if int(ack.signals["code"]) != NackCode.ACK:
            self._p.counters.bump(Count.NACKS)
            channel = signals.get("channel")
            raise rejection(name, ack, int(channel) if channel is not None else None)

    def on_ack(self, msg: Decoded) -> None:
        """A CommandAck from the receiver: to the command waiting for it, or
        counted as unmatched."""
        key = (int(msg.signals["acked_id"]), int(msg.signals["acked_seq"]))
        with self._pending_lock:
            pending = self._pending.get(key)
        if pending is None or (
            int(msg.signals["code"]) == NackCode.BAD_SESSION
            and msg.bound
            and not pending.may_be_ambiguous
            and pending.frame_id != self._session_open_id
        ):
            self._p.counters.bump(Count.UNMATCHED_ACKS)
            return
        pending.ack = msg
        pending.done.set()
        mark("h_ack_matched")
