"""The console's stop input: an emergency-stop path from the console to the
device that does not go through the host loop (issue 25, docs/safety.md).

The console's STOP used to travel console → loop's stdin → loop → link: a
stalled loop (SIGSTOP, a stuck tick) held it, and the page said "sent" the
moment it was written to a pipe. A stop input is the path of its own:

* **Real hardware**: a wired stop input on the stimulator (a remote-stop
  connector in series with the device's own stop button, as machine e-stop
  chains are), driven by the console through a line it owns alone (a modem
  control line of a *second* USB-serial adapter, never the link's port, which
  the loop owns), with a feedback contact (the device's "outputs off,
  latched" signal) read back on a status line (CTS/DSR) as the confirmation.
  Independent of the link, so the same on serial and CAN.
* **The virtual stimulator** (``fes device --stop-input PATH``): the console
  owns the device's process, and the device process serves the input on a
  Unix socket: the simulated connector. A ``STOP`` line presses it (the
  device's stop circuit: reported like its own button, ``DEVICE_BUTTON``,
  stop category 0, latched until a reset) and the answer is the device's own
  state once the stop has taken effect on its thread: the feedback contact.

This module is the socket's two ends, with nothing of the device in it: the
device process hands :class:`StopInputServer` a ``press`` and a ``report``.

Wire format, one line per request and one JSON line per answer::

    STOP      press the input; answered once the device reports ESTOP with
              every output at 0, or after CONFIRM_S with what it reports then
    STATUS    the device's state; nothing pressed

    {"state": "ESTOP", "estop_source": "DEVICE_BUTTON", "max_output_ma": 0.0,
     "device_time_us": 123456, "pressed": true}

The socket is the console user's alone: created mode 0600 in a 0700
directory, and a peer of another uid is refused (SO_PEERCRED)."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import stat
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from hal.deadline import Deadline

CONFIRM_S = 0.25  # the device process's wait for its own stop to take effect
POLL_S = 0.0005  # the device's tick is 1 ms; its runner's poll 0.5 ms
MAX_LINE = 64


@dataclass(frozen=True)
class DeviceReport:
    """What the device says of itself on the stop input's feedback line."""

    state: str
    estop_source: str
    max_output_ma: float
    device_time_us: int

    @property
    def stopped(self) -> bool:
        """Latched in ESTOP with every output at 0: what STOP asks for."""
        return self.state == "ESTOP" and self.max_output_ma == 0.0


@dataclass(frozen=True)
class StopAnswer:
    """One request's outcome at the console's end: the device's report
    (None: no answer, ``why`` says why) and the round trip."""

    report: DeviceReport | None
    round_trip_ms: float
    why: str = ""

    @property
    def confirmed(self) -> bool:
        return self.report is not None and self.report.stopped


def press(path: str | Path, timeout_s: float) -> StopAnswer:
    """Press the stop input and wait (at most ``timeout_s``) for the device's
    confirmation. Never raises: a missing, dead or silent device is an
    unconfirmed answer with the reason."""
    return _ask(path, b"STOP\n", timeout_s)


def status(path: str | Path, timeout_s: float) -> StopAnswer:
    """The device's state over the stop input's feedback line (nothing pressed)."""
    return _ask(path, b"STATUS\n", timeout_s)


def _ask(path: str | Path, request: bytes, timeout_s: float) -> StopAnswer:
    t0 = time.monotonic_ns()

    def answer(report: DeviceReport | None, why: str = "") -> StopAnswer:
        return StopAnswer(report, (time.monotonic_ns() - t0) / 1e6, why)

    deadline = Deadline(timeout_s)
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
            sock.settimeout(max(deadline.remaining_s(), 0.001))
            sock.connect(str(path))
            sock.sendall(request)
            data = b""
            while not data.endswith(b"\n"):
                sock.settimeout(max(deadline.remaining_s(), 0.001))
                chunk = sock.recv(4096)
                if not chunk:
                    return answer(None, "the stop input closed without an answer")
                data += chunk
                if len(data) > 4096:
                    return answer(None, "the stop input's answer is too long")
    except TimeoutError:
        return answer(None, f"no answer from the device's stop input within {timeout_s:g} s")
    except OSError as exc:
        return answer(None, f"the device's stop input at {path}: {exc.strerror or exc}")
    try:
        raw = json.loads(data)
        report = DeviceReport(
            state=str(raw["state"]),
            estop_source=str(raw["estop_source"]),
            max_output_ma=float(raw["max_output_ma"]),
            device_time_us=int(raw["device_time_us"]),
        )
    except (ValueError, KeyError, TypeError):
        return answer(None, f"the stop input's answer is not a device report: {data[:80]!r}")
    return answer(report)


class StopInputServer:
    """The device's end: a thread serving the socket at ``path``.

    ``press`` is called on the serving thread and must only *request* the
    stop of the device's own thread (thread-safe, non-blocking); ``report``
    reads the device's state (called repeatedly until it says stopped)."""

    def __init__(
        self,
        path: str | Path,
        press: Callable[[], None],
        report: Callable[[], DeviceReport],
        confirm_s: float = CONFIRM_S,
    ) -> None:
        self.path = Path(path)
        self._press, self._report, self.confirm_s = press, report, confirm_s
        self.presses = 0
        self.refused = 0
        with contextlib.suppress(FileNotFoundError):
            if stat.S_ISSOCK(self.path.lstat().st_mode):
                self.path.unlink()  # a socket left by a device that was killed
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        # Connecting needs write permission: 0600 (and the peer's uid, below).
        self._sock.bind(str(self.path))
        os.chmod(self.path, 0o600)
        self._sock.listen(8)
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="stop-input", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._closed.is_set():
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return  # closed
            # A thread per request: a client that connects and says nothing
            # never holds up the next STOP.
            threading.Thread(target=self._one, args=(conn,), daemon=True).start()

    def _one(self, conn: socket.socket) -> None:
        with conn, contextlib.suppress(OSError):
            self._answer(conn)

    def _answer(self, conn: socket.socket) -> None:
        if not _same_user(conn):
            self.refused += 1
            return
        conn.settimeout(1.0)
        line = b""
        while not line.endswith(b"\n") and len(line) <= MAX_LINE:
            chunk = conn.recv(MAX_LINE)
            if not chunk:
                return
            line += chunk
        word = line.strip()
        if word == b"STOP":
            self.presses += 1
            self._press()
            report = self._report()
            deadline = Deadline(self.confirm_s)
            while not report.stopped and not deadline.expired:
                time.sleep(POLL_S)
                report = self._report()
            pressed = True
        elif word == b"STATUS":
            report, pressed = self._report(), False
        else:
            return
        conn.sendall((json.dumps({**asdict(report), "pressed": pressed}) + "\n").encode())

    def close(self) -> None:
        self._closed.set()
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
        self._thread.join(timeout=2.0)
        with contextlib.suppress(FileNotFoundError):
            if stat.S_ISSOCK(self.path.lstat().st_mode):
                self.path.unlink()


def _same_user(conn: socket.socket) -> bool:
    """The peer runs as this process's user (Linux: SO_PEERCRED; elsewhere
    the socket's 0600 mode in its 0700 directory is the check)."""
    peercred = getattr(socket, "SO_PEERCRED", None)
    if peercred is None:
        return True
    creds = conn.getsockopt(socket.SOL_SOCKET, peercred, struct.calcsize("3i"))
    _pid, uid, _gid = struct.unpack("3i", creds)
    return bool(uid == os.getuid())
