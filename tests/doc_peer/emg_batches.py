"""docs/protocol.md "EMG batches", as the page gives it: the batch tag over
a run of EmgSamples, and the host rule that reads EmgSamples only once
their batch's DeviceAuthenticator verifies. Written from the page's text:
nothing here comes from the product's code."""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise

from tests.doc_peer.auth import cmac_aes
from tests.doc_peer.e2e import verifies

EMG_ID = 0x600
DEVICE_AUTH_ID = 0x0F6
# "The device closes it at 8 frames"; "held (at most 32, ...)"; "up to 4
# epochs of 256 further".
BATCH_FRAMES = 8
HELD_MAX = 32
EXTRA_EPOCHS = 4


def batch_tag_input(session_id: int, frame_id: int, frames: list[bytes], last_fresh: int) -> bytes:
    """`"FESb" | session id:u32le | frame id:u16le | count:u8 | the count
    frames' 8 bytes each, in the order sent | freshness of the last frame:u32le`."""
    return (
        b"FESb"
        + session_id.to_bytes(4, "little")
        + frame_id.to_bytes(2, "little")
        + bytes([len(frames)])
        + b"".join(frames)
        + (last_fresh & 0xFFFFFFFF).to_bytes(4, "little")
    )


def batch_tag(key: bytes, session_id: int, frames: list[bytes], last_fresh: int) -> int:
    data = batch_tag_input(session_id, EMG_ID, frames, last_fresh)
    return int.from_bytes(cmac_aes(key, data)[:4], "little")


def tag_of(message: bytes) -> tuple[int, int]:
    """(tagged_id, tag) of a DeviceAuthenticator message: the catalog's
    `tagged_id` bits 16-31, `tag` bits 32-63 (the peer's own catalog leaves
    0x0F6 out: it read device frames by their CRC until the EMG batches)."""
    word = int.from_bytes(message, "little")
    return (word >> 16) & 0xFFFF, (word >> 32) & 0xFFFFFFFF


@dataclass
class BatchReader:
    """The page's host rule for one session: ``frame`` holds an EmgSamples,
    ``tag`` returns the (freshness, message) pairs a DeviceAuthenticator for
    0x600 lets the host read (empty: it verified no run)."""

    key: bytes
    session_id: int
    last: int | None = None  # freshness of the last EmgSamples read
    held: list[bytes] = field(default_factory=list)

    def frame(self, message: bytes) -> None:
        self.held.append(message)
        del self.held[:-HELD_MAX]

    def tag(self, message: bytes) -> list[tuple[int, bytes]]:
        _, value = tag_of(message)
        counter = message[1]
        ends = [i for i, m in enumerate(self.held) if m[1] == counter]
        if not ends:
            return []
        end = ends[-1]  # the newest with the tag's counter byte
        for count in range(min(BATCH_FRAMES, end + 1), 0, -1):
            run = self.held[end - count + 1 : end + 1]
            if any((b[1] - a[1]) % 256 != 1 for a, b in pairwise(run)):
                continue
            for last in self._last_values(counter):
                first = last - count + 1
                if self.last is not None and first <= self.last:
                    continue
                if not all(
                    verifies(EMG_ID, m, self.session_id, first + k) for k, m in enumerate(run)
                ):
                    continue
                if batch_tag(self.key, self.session_id, run, last) == value:
                    # "held frames older than it are given up"
                    del self.held[: end + 1]
                    self.last = last
                    return [(first + k, m) for k, m in enumerate(run)]
        return []

    def _last_values(self, counter: int) -> list[int]:
        """ "the nearest new value its counter byte stands for, or up to 4
        epochs of 256 further"."""
        if self.last is None:
            base = counter
        else:
            delta = (counter - self.last) % 256
            base = self.last + (delta if delta else 256)
        return [base + 256 * k for k in range(EXTRA_EPOCHS + 1)]
