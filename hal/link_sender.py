"""What the host link puts on the line: a frame (a port that went away is a
lost frame, counted, never an exception mid-exchange) and the Authenticator
that follows a bound frame (hal/auth.py)."""

from __future__ import annotations

import logging

from hal.auth import SessionKey
from hal.catalog import Catalog
from hal.counters import Count, LinkCounters
from hal.e2e import seal
from hal.guard_log import GuardLog
from hal.transport import FrameTransport

log = logging.getLogger(__name__)


def authenticator(
    catalog: Catalog, frame_id: int, data: bytes, stream: int, freshness: int, key: SessionKey
) -> tuple[int, bytes]:
    """The Authenticator frame for one bound frame: its id, its counter
    byte and the tag over it at its full freshness (hal/auth.py)."""
    auth_id, packed = catalog.pack(
        "Authenticator",
        {"tagged_id": frame_id, "tag": key.tag(frame_id, data, stream, freshness)},
    )
    return auth_id, seal(auth_id, packed, data[1])


class FrameSender:
    """The one way the link's parts send: the handshake, the commands and the heartbeat."""

    def __init__(self, transport: FrameTransport, counters: LinkCounters) -> None:
        self._transport = transport
        self._counters = counters
        # Logged as well as counted: a write that times out (a device that
        # stopped reading for 100 ms) is a lost heartbeat or command.
        self._guard = GuardLog(log, f"sending to {getattr(transport, 'description', 'the link')}")

    def send(self, frame: tuple[int, bytes]) -> None:
        try:
            self._transport.send(*frame)
        except OSError:
            # The port went away (device unplugged or dead): an attempt that
            # failed, like a lost frame; the caller gets CommandTimeout, never
            # an OSError mid-loop.
            self._counters.bump(Count.TX_ERRORS)
            self._guard.failed(f"frame 0x{frame[0]:03X}")

    def send_all(self, frames: list[tuple[int, bytes]]) -> None:
        """Frames that go together (a bound frame and its Authenticator) in
        one write where the line takes it: the device reads both in one poll
        instead of holding the frame a poll longer for its tag."""
        send_frames = getattr(self._transport, "send_frames", None)
        if send_frames is None or len(frames) < 2:
            for frame in frames:
                self.send(frame)
            return
        try:
            send_frames(frames)
        except OSError:
            self._counters.bump(Count.TX_ERRORS)
            self._guard.failed(f"frame 0x{frames[0][0]:03X} and its tag")
