"""Byte streams with the small part of pyserial's interface the framing uses
(``read``, ``write``, ``in_waiting``, ``close``), for the device side of a pty
or a TCP connection, where there is a file descriptor and no pyserial port."""

from __future__ import annotations

import errno
import fcntl
import os
import select
import struct
import termios
from typing import Protocol


class ByteStream(Protocol):
    @property
    def in_waiting(self) -> int: ...

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def close(self) -> None: ...


class FdStream:
    """Non-blocking writes (a device must never stall because nobody reads its
    output: unread bytes beyond the OS buffer are dropped and counted) and reads
    that wait at most ``timeout_s`` for the first byte."""

    def __init__(self, fd: int, timeout_s: float = 0.001) -> None:
        self.fd = fd
        self.timeout_s = timeout_s
        self.dropped_bytes = 0
        self.closed = False
        os.set_blocking(fd, False)

    @property
    def in_waiting(self) -> int:
        try:
            buf = fcntl.ioctl(self.fd, termios.FIONREAD, b"\0\0\0\0")
        except OSError:
            return 0
        return int(struct.unpack("i", buf)[0])

    def read(self, size: int = 1) -> bytes:
        if self.closed:
            return b""
        ready, _, _ = select.select([self.fd], [], [], self.timeout_s)
        if not ready:
            return b""
        try:
            return os.read(self.fd, max(size, 1))
        except BlockingIOError:
            return b""
        except OSError as exc:
            # EIO: the pty's other side is closed (host not attached yet).
            if exc.errno == errno.EIO:
                return b""
            raise

    def write(self, data: bytes) -> int:
        try:
            written = os.write(self.fd, data)
        except BlockingIOError:
            written = 0
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EPIPE, errno.ECONNRESET):
                raise
            written = 0
        # Frames are written whole or not at all by design of the caller's
        # buffer sizes; a short write leaves a partial frame that the peer's
        # decoder drops at the next delimiter.
        self.dropped_bytes += len(data) - written
        return written

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            os.close(self.fd)


def read_available(stream: ByteStream) -> bytes:
    """Whatever the stream holds now, else wait (up to its timeout) for one byte."""
    waiting = stream.in_waiting
    return stream.read(waiting if waiting > 0 else 1)
