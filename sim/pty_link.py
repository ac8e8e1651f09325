"""Pseudo-terminal pairs for the virtual device: the device keeps the master,
the host opens the slave path like any serial port."""

from __future__ import annotations

import contextlib
import errno
import os
import termios
import tty
from collections.abc import Callable
from dataclasses import dataclass


@dataclass
class PtyPair:
    master_fd: int
    slave_fd: int
    slave_path: str

    def close(self) -> None:
        for fd in (self.master_fd, self.slave_fd):
            with contextlib.suppress(OSError):
                os.close(fd)


def open_pty() -> PtyPair:
    master, slave = os.openpty()
    # Raw before anyone attaches: a cooked pty would echo the host's frames back
    # to it and translate CR/LF inside binary frames.
    tty.setraw(slave)
    # The device holds the slave open too, so the pty survives host restarts
    # (no hang-up, no EIO) and the host can reconnect to the same path.
    return PtyPair(master, slave, os.ttyname(slave))


def reset_line_speed(fd: int) -> None:
    """Put a pty's line speed back to B38400 once a client has set another.

    A pty keeps the last client's speed (B460800 for a RehaStim 2 client) but
    drops its parity bit; the next client's open (pyserial: the same speed
    with PARENB) is then refused by the kernel with EINVAL, so an emulator
    could serve one client only. From B38400 the same settings are accepted,
    and the speed of a pty means nothing, so resetting it under a connected
    client changes nothing for that client."""
    attrs = termios.tcgetattr(fd)
    if attrs[4] == attrs[5] == termios.B38400:
        return
    attrs[4] = attrs[5] = termios.B38400
    attrs[2] = (attrs[2] & ~termios.CBAUD) | termios.B38400
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


def open_raw(path: str) -> int:
    """Open an existing pty (the device's) as a peer would, raw."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    return fd


def nonblocking_reader(stream: object) -> Callable[[int], bytes] | None:
    """For a stream on a non-blocking descriptor (hal.streams.FdStream, the
    device's pty master): a read of at most n bytes that does not wait for
    input and asks nothing first (b"" when nothing is there, or the host's
    side is closed): one syscall where in_waiting + read take three. On a
    pty, FIONREAD takes the termios lock for writing and select() waits for
    the tty flush worker, each measured holding the device loop 65-100 ms
    while that kernel worker's CPU was taken (hal.framing.FrameReceiver).
    None for a stream without a descriptor."""
    fd = getattr(stream, "fd", None)
    if not isinstance(fd, int) or os.get_blocking(fd):
        return None

    def read_nowait(n: int) -> bytes:
        if getattr(stream, "closed", False):
            return b""
        try:
            return os.read(fd, n)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:  # no host attached to the pty (yet)
                return b""
            raise

    return read_nowait
