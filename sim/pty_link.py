"""Pseudo-terminal pairs for the virtual device: the device keeps the master,
the host opens the slave path like any serial port."""

from __future__ import annotations

import contextlib
import os
import tty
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


def open_raw(path: str) -> int:
    """Open an existing pty (the device's) as a peer would, raw."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    return fd
