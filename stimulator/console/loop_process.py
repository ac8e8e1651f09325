"""The host loop as a child process of the console, spoken to over its
JSON-lines IPC (control/ipc.py). Every line it prints goes to the session
record first and then to the page; the console never sits between the loop
and the device, so the loop and the device's stops work with the console
closed or crashed.

It runs in a session of its own (a Ctrl-C typed at the console is the
console's to handle: the console forwards it, and the loop sits a standing
patient down before it leaves) and with a parent-death SIGTERM
(stimulator.runtime.lifetime), so it never outlives the console."""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from control.ipc_commands import Command, Stop, encode_command
from hal import ipc_messages as wire
from stimulator.runtime import lifetime
from stimulator.safe_output import TRACEBACKS_ENV

log = logging.getLogger(__name__)
# A message as the console keeps it: the loop's JSON object (hal.ipc_messages
# checked it against its type), or one the console makes (loop_exit, bench).
Message = dict[str, Any]


class LoopLines:
    """The loop's stdout, line by line: each line is checked against its
    message type (hal.ipc_messages) and handed on as the JSON object it came
    as (channel keys as strings, as the record and the page keep them),
    without the wire's version. A line that is not a message is counted,
    logged and dropped: nothing the loop prints stops the reader, and with
    it the record and the page."""

    def __init__(self, on_message: Callable[[Message], None]) -> None:
        self._on_message = on_message
        self.malformed = 0

    def feed(self, line: str) -> wire.Message | None:
        try:
            obj = wire.parse(line)
            typed = wire.decode_object(obj)
        except wire.IpcMessageError as exc:
            self.malformed += 1
            log.warning("dropped a line from the host loop: %s", exc)
            return None
        assert isinstance(obj, dict)  # decode_object checked it
        self._on_message({k: v for k, v in obj.items() if k != "v"})
        return typed


class LoopProcess:
    def __init__(
        self,
        link: str,
        hardware: Path,
        patient: Path,
        program: Path,
        emg: str | None,
        on_message: Callable[[Message], None],
        stderr: IO[str] | None = None,
        extra_args: tuple[str, ...] = (),
    ) -> None:
        argv = [
            sys.executable,
            "-m",
            "stimulator.runtime.loop_main",
            "--link",
            link,
            "--hardware",
            str(hardware),
            "--patient",
            str(patient),
            "--program",
            str(program),
        ]
        if emg:
            argv += ["--emg", emg]
        argv += list(extra_args)
        self.argv = argv
        self._on_message = on_message
        self.proc: subprocess.Popen[str] = lifetime.spawn(
            argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=stderr if stderr is not None else subprocess.DEVNULL,
            # Its stderr is the session's loop log (device-logs/loop-*.log),
            # read by whoever investigates: a guard's traceback is kept there,
            # not cut to the one line a terminal gets.
            env={**os.environ, TRACEBACKS_ENV: "1"},
            text=True,
            bufsize=1,
            # Its own session: a Ctrl-C meant for the console must not reach
            # the loop that is holding a patient up (the console forwards it).
            start_new_session=True,
        )
        self.ready = threading.Event()
        self.ended = threading.Event()
        self._lines = LoopLines(on_message)
        self._send_lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, name="loop-reader", daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def malformed(self) -> int:
        """Lines from the loop that were not a message (logged and dropped)."""
        return self._lines.malformed

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if isinstance(self._lines.feed(line), wire.Ready):
                self.ready.set()
        self.ended.set()
        self._on_message({"type": "loop_exit", "returncode": self.proc.wait()})

    def send(self, cmd: Command) -> bool:
        """False if the loop is gone (nothing to command)."""
        with self._send_lock:
            if self.proc.poll() is not None or self.proc.stdin is None:
                return False
            try:
                self.proc.stdin.write(encode_command(cmd))
                self.proc.stdin.flush()
            except (BrokenPipeError, OSError):
                return False
            return True

    def end(self, signum: int) -> None:
        """Ask the loop to end its session (it sits a standing patient down first)."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.proc.pid, signum)

    def wait_ended(self, timeout_s: float) -> bool:
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return False
        self._reader.join(timeout=2)
        return True

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(timeout=2)

    def stop(self, timeout_s: float = 10.0) -> None:
        self.send(Stop())
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            self.proc.wait(timeout=5)
        self._reader.join(timeout=2)
