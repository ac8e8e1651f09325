"""A TCP listening socket that looks like a serial line to the device: one
host connection at a time, the way a serial-to-Ethernet bridge behaves.

A new connection replaces the old one (a restarted host) only while the
device has no owner session (``session_open``); during a session it is
accepted and closed at once, so the second client reads a closed connection
and the owner keeps its session (docs/protocol.md, TCP). Replacing it
silently cut the owner off mid-session, for any local program that
connected."""

from __future__ import annotations

import errno
import fcntl
import select
import socket
import struct
import termios
from collections.abc import Callable


class TcpServerStream:
    def __init__(
        self,
        host: str,
        port: int,
        timeout_s: float = 0.001,
        session_open: Callable[[], bool] = lambda: False,
    ) -> None:
        self.server = socket.create_server((host, port), reuse_port=False)
        self.server.setblocking(False)
        self.address: tuple[str, int] = self.server.getsockname()[:2]
        self.timeout_s = timeout_s
        self.conn: socket.socket | None = None
        self.connections = 0
        self.refused = 0  # connections closed at once: a session was open
        self.session_open = session_open
        # Bytes read from the connection ahead of ``read`` (_still_connected)
        self._backlog = bytearray()

    def _accept(self) -> None:
        try:
            conn, _ = self.server.accept()
        except BlockingIOError:
            return
        if self.conn is not None and self.session_open() and self._still_connected():
            self.refused += 1
            conn.close()
            return
        if self.conn is not None:
            self.conn.close()
        self._backlog.clear()  # the bytes of a host that went away
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn = conn
        self.connections += 1

    def _still_connected(self) -> bool:
        """Whether the present host has not closed its connection: a host
        that went away just before the next one connected has its end of
        stream queued behind its last bytes, which are read (and kept for
        ``read``) to find it."""
        assert self.conn is not None
        while True:
            try:
                chunk = self.conn.recv(4096)
            except (BlockingIOError, InterruptedError):
                return True
            except OSError:
                return False
            if not chunk:
                return False
            self._backlog.extend(chunk)

    @property
    def in_waiting(self) -> int:
        if self._backlog:
            return len(self._backlog)
        if self.conn is None:
            return 0
        try:
            buf = fcntl.ioctl(self.conn.fileno(), termios.FIONREAD, b"\0\0\0\0")
        except OSError:
            return 0
        return int(struct.unpack("i", buf)[0])

    def read(self, size: int = 1) -> bytes:
        if self._backlog:
            data = bytes(self._backlog[: max(size, 1)])
            del self._backlog[: len(data)]
            return data
        watch: list[socket.socket] = [self.server]
        if self.conn is not None:
            watch.append(self.conn)
        ready, _, _ = select.select(watch, [], [], self.timeout_s)
        if self.server in ready:
            self._accept()
            return b""
        if self.conn is None or self.conn not in ready:
            return b""
        try:
            data = self.conn.recv(max(size, 1))
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:  # the host went away
            self.conn.close()
            self.conn = None
        return data

    def write(self, data: bytes) -> int:
        if self.conn is None:
            return 0
        try:
            return self.conn.send(data)
        except BlockingIOError:
            return 0
        except OSError as exc:
            if exc.errno in (errno.EPIPE, errno.ECONNRESET):
                self.conn.close()
                self.conn = None
                return 0
            raise

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.server.close()
