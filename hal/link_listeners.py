"""Who the host link tells: telemetry listeners (every accepted device
frame but acks and challenges), link listeners (the device's liveness),
session listeners (a session opened, the device ended it) and command
listeners (every command's outcome).

A listener that raises is counted and logged, rate-limited, and never stops
the thread that told it (python-can's Notifier and canopen do the same)."""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from hal.catalog import Decoded
from hal.counters import Count, LinkCounters
from hal.errors import CommandRejected, CommandTimeout
from hal.guard_log import GuardLog
from hal.link_clock import NsClock

Listener = Callable[[Decoded, int], None]
LinkListener = Callable[[bool], None]
SessionListener = Callable[[bool], None]


@dataclass(frozen=True)
class CommandRecord:
    """One command exchange as the session record keeps it."""

    name: str
    signals: dict[str, float | int]
    seq: int
    outcome: str  # "ack", "nack", "timeout"
    code: str  # NackCode name ("ACK" for an ack, "" for a timeout)
    field: str  # NackField name a NACK is about
    sent_ns: int  # host monotonic clock
    done_ns: int


CommandListener = Callable[[CommandRecord], None]


class LinkListeners:
    def __init__(self, counters: LinkCounters, clock: NsClock, log: logging.Logger) -> None:
        """``log``: the link's logger (hal.host_link's: what log configs filter on)."""
        self._counters = counters
        self._clock = clock
        self._listener_guard = GuardLog(log, "a link listener")
        self._command_guard = GuardLog(log, "a command listener")
        self._listeners: list[Listener] = []
        self._link_listeners: list[LinkListener] = []
        self._session_listeners: list[SessionListener] = []
        self._command_listeners: list[CommandListener] = []

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        self._listeners.append(listener)
        return lambda: self._listeners.remove(listener)

    def on_link_change(self, listener: LinkListener) -> None:
        self._link_listeners.append(listener)

    def on_session_change(self, listener: SessionListener) -> None:
        self._session_listeners.append(listener)

    def on_command(self, listener: CommandListener) -> None:
        self._command_listeners.append(listener)

    def guarded(self, call: Callable[[], object]) -> None:
        """``call()``; what it raises is counted (``listener_errors``) and logged."""
        try:
            call()
        except Exception:
            # One subscriber's bug must not cost the link, and is logged,
            # not only counted.
            self._counters.bump(Count.LISTENER_ERRORS)
            self._listener_guard.failed()

    def tell_telemetry(self, msg: Decoded, now_ns: int) -> None:
        for listener in list(self._listeners):
            self.guarded(lambda listener=listener: listener(msg, now_ns))  # type: ignore[misc]

    def tell_link(self, alive: bool) -> None:
        for listener in list(self._link_listeners):
            self.guarded(lambda listener=listener: listener(alive))  # type: ignore[misc]

    def tell_session(self, open_: bool) -> None:
        for listener in list(self._session_listeners):
            self.guarded(lambda listener=listener: listener(open_))  # type: ignore[misc]

    def tell_command(
        self, name: str, signals: Mapping[str, float | int], seq: int, sent_ns: int, result: object
    ) -> None:
        """A command's outcome: ``result`` its ack, or the CommandRejected
        or CommandTimeout it raised."""
        if not self._command_listeners:
            return
        if isinstance(result, CommandRejected):
            outcome, code, fld = "nack", result.code.name, result.field.name
        elif isinstance(result, CommandTimeout):
            outcome, code, fld = "timeout", "", ""
        else:
            outcome, code, fld = "ack", "ACK", ""
        record = CommandRecord(name, dict(signals), seq, outcome, code, fld, sent_ns, self._clock())
        for listener in list(self._command_listeners):
            try:
                listener(record)
            except Exception:
                self._counters.bump(Count.COMMAND_LISTENER_ERRORS)
                self._command_guard.failed(name)
