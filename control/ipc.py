"""The host loop's IPC: JSON lines over the loop process's stdin/stdout.

Commands (stdin, one JSON object per line): the typed, versioned commands of
``control.ipc_commands`` (estop, reset, status, arm, disarm, set_ceiling,
press, stop).

When stdin closes (the console went away) the loop does *not* stop a standing
patient: it carries on with the walker's controls and stops, and leaves once
the patient is seated.

Output (stdout, one JSON object per line, the typed messages of
``hal.ipc_messages``, which owns their wire form): {"type": "ready", ...} once the
device is programmed and armed; {"type": "event", ...} for every loop event
(transitions, refusals, supervisor corrections, faults); {"type": "status",
...} on request; {"type": "error", "detail": ...} for a command that could
not be parsed (nothing else happens); {"type": "done", "stats": ...} at exit; and, for the
session record, {"type": "command", ...} for every command's outcome,
{"type": "telemetry", ...} at 20 Hz, {"type": "mwave", ...} per pulse with EMG.

A malformed line is reported and ignored: the loop never stops for it.
Sending never blocks the loop and never encodes on its thread: messages go as
objects to a writer thread that encodes and writes them (each line flushed).
Record lines (ready, event, command, status, error, done) are never dropped;
the stream lines (telemetry, pulse, mwave) go through a bounded queue and are
the ones dropped, and counted (``dropped``), when the reader falls behind or
stops reading: back-pressure falls on telemetry, never on the record."""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import IO

from control.ipc_commands import Command, IpcError, OwnerGone, parse_command
from control.realtime import helper_thread
from hal.deadline import Deadline
from hal.guard_log import GuardLog
from hal.ipc_messages import STREAM_TYPES, Error, Message, encode

log = logging.getLogger(__name__)


class _Flush:
    """The marker a flush queues behind the record lines."""


_FLUSH = _Flush()


class StdioIpc:
    def __init__(self, inp: IO[str] | IO[bytes], out: IO[str], max_backlog: int = 20_000) -> None:
        self.inp = inp
        self.out = out
        self.dropped = 0
        self.write_errors = 0
        # Record lines wait in an unbounded queue (a session makes a few per
        # second); stream lines in a bounded one, first to go.
        self._record: queue.SimpleQueue[Message | _Flush] = queue.SimpleQueue()
        self._stream: queue.Queue[Message] = queue.Queue(maxsize=max_backlog)
        self._ready = threading.Event()
        self._flushed = threading.Event()
        self._writer = helper_thread("loop-ipc-out", self._write)
        self._writer.start()

    def send(self, message: Message) -> None:
        """Hand a message to the writer; the caller must not change its
        objects afterwards (they are encoded later, on the writer's thread)."""
        if message.message_type in STREAM_TYPES:
            try:
                self._stream.put_nowait(message)
            except queue.Full:
                self.dropped += 1
        else:
            self._record.put(message)
        self._ready.set()

    def _next(self) -> Message | _Flush | None:
        try:
            return self._record.get_nowait()
        except queue.Empty:
            pass
        try:
            return self._stream.get_nowait()
        except queue.Empty:
            return None

    def _write(self) -> None:
        while True:
            item = self._next()
            if item is None:
                self._ready.wait(0.05)
                self._ready.clear()
                continue
            if isinstance(item, _Flush):
                self._flushed.set()
                continue
            try:
                self.out.write(encode(item))
                self.out.flush()
            except (OSError, ValueError):
                self.write_errors += 1  # the reader is gone; keep draining

    def flush(self, timeout_s: float = 2.0) -> None:
        """Wait until every record line sent so far is written (at exit, in
        tests); stream lines queued before it are written first too."""
        deadline = Deadline(timeout_s)
        while not self._stream.empty() and not deadline.expired:
            time.sleep(0.005)
        self._flushed.clear()
        self._record.put(_FLUSH)
        self._ready.set()
        self._flushed.wait(deadline.remaining_s())

    def _decoded(self, raw: str | bytes) -> str | None:
        """A line of the command pipe as text; a line that is not UTF-8 is
        refused with an Error (None), and the pipe goes on. The loop's stdin
        decodes with ``surrogateescape`` (loop_main), so a bad byte arrives
        as a lone surrogate, not as an error that ends the reading."""
        try:
            if isinstance(raw, bytes):
                return raw.decode("utf-8")
            raw.encode("utf-8")  # a lone surrogate: a byte that was not UTF-8
            return raw
        except (UnicodeDecodeError, UnicodeEncodeError) as exc:
            why = f"{exc.reason} at {exc.start}"
            self.send(Error(f"a command line that is not UTF-8 ({why}): refused"))
            log.warning("refused a command line that is not UTF-8: %r", raw[:80])
            return None

    def serve(self, handle: Callable[[Command], None]) -> threading.Thread:
        guard = GuardLog(log, "a loop command handler")

        def reader() -> None:
            try:
                for raw in self.inp:
                    line = self._decoded(raw)
                    if line is None or not line.strip():
                        continue
                    try:
                        handle(parse_command(line))
                    except IpcError as exc:
                        self.send(Error(str(exc)))
                    except Exception as exc:
                        # A bug in a handler must not take the command channel
                        # (and with it the console's e-stop) down.
                        self.send(Error(f"command failed: {exc!r}"))
                        guard.failed(line.strip()[:80])
            except Exception as exc:
                # The pipe itself failed (a read error; on a text stream, an
                # undecodable byte): nothing more comes from it, which is the
                # console gone, said in the log, not a reader thread that dies
                # and leaves the loop without its owner's commands unnoticed.
                log.warning(
                    "the console's command pipe failed (%r): taken as the console gone", exc
                )
            handle(OwnerGone())  # stdin closed: the console went away

        thread = helper_thread("loop-ipc", reader)
        thread.start()
        return thread
