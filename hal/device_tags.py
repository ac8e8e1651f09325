"""The host's hold of device frames until their tags arrive (protocol 3,
device to host): a bound device frame is followed by its DeviceAuthenticator
(hal/auth.py), and the host reads the frame only with that tag, so a node on
the link that forges the device's telemetry moves nothing.

Single-threaded and without I/O, like the verifier it feeds
(hal/link_verifier.py): ``offer`` takes each frame as it arrives and returns
the frames to judge now, each with the tag it came with (None: none came).

* A frame of the device that may be bound is held (while the session has a
  key). Its tag releases it: the newest held frame of that id and counter
  byte, since the device sends the tag right after its frame (an older
  one with the same id and counter is another session's, or a copy whose
  own tag came already). Older held frames wait on: a link that delays or
  reorders frames (the fault campaigns) brings their tags after a newer
  frame's, and giving them up then lost acks.
* A tag in hand is matched before anything is given up for lateness: the
  wait is for a tag that has not come, never for one that the host read
  late (a receiver descheduled between a frame and its tag on a loaded
  machine read the ack, then its tag over ``TAG_WAIT_NS`` later, and
  dropped the ack: the conformance suite's lost acks).
* A frame whose tag has not come within ``TAG_WAIT_NS`` is released without
  one: a session-less frame (the device's statuses once it ended the
  session, the session-less ack of an EmergencyStop) is still read as one,
  a bound frame is dropped (hal/link_verifier.py counts it). No frame the
  host uses waits for that (a bound frame goes with its tag, a
  session-less one is read at once, below), so the window costs no
  latency and is long enough for a device descheduled between its two
  writes.
* A frame that verifies session-less is judged at once too (without a tag),
  so a session-less frame is not delayed; if a tag then comes for it, it is
  judged again with it (a bound frame whose CRC verifies session-less too,
  1 in 256). Released without a tag after that, it is not judged again.
* A tag that comes before its frame (a bus that sends by priority: 0x0F6
  wins over a status's id; a link that reorders) is kept, at most
  ``EARLY_MAX`` of them for ``TAG_WAIT_NS``: its frame, when it comes, is
  judged with it at once, and is held as well, judged, so that a tag
  coming after it still releases it (a node that sent a wrong tag first
  must not take the frame with it).
* At most ``HELD_MAX`` frames are held: a flood of forged frames pushes the
  oldest out (released without a tag), never grows the hold."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from hal.catalog import Catalog
from hal.counters import Count
from hal.e2e import intact

# The tag follows its frame at once; this covers a device descheduled
# between its two writes on a loaded machine. Only frames that will be
# dropped anyway wait it out (see the module doc), so it is generous.
TAG_WAIT_NS = 500_000_000
HELD_MAX = 32
EARLY_MAX = 4


@dataclass(frozen=True)
class Release:
    """A frame to judge now: ``tag`` the one its DeviceAuthenticator carried."""

    frame_id: int
    data: bytes
    arrived_ns: int
    tag: int | None = None
    # EmgSamples (hal/emg_tags.py): the freshness its verified batch tag
    # covers it at; ``batch_dropped``: the first frame of a batch given up.
    batch_freshness: int | None = None
    batch_dropped: bool = False


@dataclass(frozen=True)
class _Held:
    frame_id: int
    data: bytes
    arrived_ns: int
    judged: bool  # already judged without a tag (it verified session-less)


@dataclass(frozen=True)
class _Early:
    tagged_id: int
    counter: int
    tag: int
    arrived_ns: int


@dataclass(frozen=True)
class Offered:
    """What one frame did: the frames to judge, and the counters to bump."""

    releases: tuple[Release, ...] = ()
    counts: tuple[Count, ...] = ()


class TagHold:
    def __init__(self, catalog: Catalog) -> None:
        self.catalog = catalog
        self.tag_id = catalog.frame_id("DeviceAuthenticator")
        self._held: deque[_Held] = deque()
        self._early: deque[_Early] = deque(maxlen=EARLY_MAX)

    def held(self) -> int:
        return len(self._held)

    def offer(self, frame_id: int, data: bytes, now_ns: int, hold: bool) -> Offered:
        """One frame from the device. ``hold``: the session has a key and the
        frame may be bound (the verifier's ``holds``); a DeviceAuthenticator
        is taken only then."""
        counts: list[Count] = []
        if frame_id == self.tag_id and hold:
            releases: list[Release] = []
            if len(data) != 8 or not intact(frame_id, data):
                counts.append(Count.E2E_CRC_ERRORS)
            else:
                releases.extend(self._match(data, now_ns, counts))
            # Only now what waited too long: this tag may be the one it waited for.
            releases.extend(self._expired(now_ns))
            return Offered(tuple(releases), tuple(counts))
        releases = self._expired(now_ns)
        if not hold:
            releases.append(Release(frame_id, bytes(data), now_ns))
            return Offered(tuple(releases), tuple(counts))
        judged = len(data) == 8 and intact(frame_id, data)
        if judged:
            releases.append(Release(frame_id, bytes(data), now_ns))
        early = self._early_tag(frame_id, data[1] if len(data) > 1 else -1)
        if early is not None:
            releases.append(Release(frame_id, bytes(data), now_ns, early.tag))
            judged = True
        self._held.append(_Held(frame_id, bytes(data), now_ns, judged))
        while len(self._held) > HELD_MAX:
            counts.append(Count.DEVICE_TAG_HOLD_OVERFLOWS)
            releases.extend(self._untagged(self._held.popleft()))
        return Offered(tuple(releases), tuple(counts))

    def _match(self, data: bytes, now_ns: int, counts: list[Count]) -> list[Release]:
        """The held frame this DeviceAuthenticator releases, with its tag."""
        msg = self.catalog.unpack(self.tag_id, data, data[1])
        tagged_id, tag = int(msg.signals["tagged_id"]), int(msg.signals["tag"])
        for i in range(len(self._held) - 1, -1, -1):
            held = self._held[i]
            if held.frame_id == tagged_id and held.data[1] == data[1]:
                del self._held[i]
                return [Release(held.frame_id, held.data, held.arrived_ns, tag)]
        counts.append(Count.DEVICE_TAGS_WITHOUT_FRAME)
        self._early.append(_Early(tagged_id, data[1], tag, now_ns))
        return []

    def _early_tag(self, frame_id: int, counter: int) -> _Early | None:
        for early in reversed(self._early):
            if early.tagged_id == frame_id and early.counter == counter:
                self._early.remove(early)
                return early
        return None

    def expire(self, now_ns: int) -> tuple[Release, ...]:
        """The frames whose tag did not come in time (the receiver calls it
        when the line is idle, so a last frame is not held for ever)."""
        return tuple(self._expired(now_ns))

    def clear(self) -> tuple[Release, ...]:
        """Every held frame, released without a tag."""
        out: list[Release] = []
        self._early.clear()
        while self._held:
            out.extend(self._untagged(self._held.popleft()))
        return tuple(out)

    def _expired(self, now_ns: int) -> list[Release]:
        out: list[Release] = []
        while self._early and now_ns - self._early[0].arrived_ns > TAG_WAIT_NS:
            self._early.popleft()
        while self._held and now_ns - self._held[0].arrived_ns > TAG_WAIT_NS:
            out.extend(self._untagged(self._held.popleft()))
        return out

    @staticmethod
    def _untagged(held: _Held) -> list[Release]:
        if held.judged:
            return []
        return [Release(held.frame_id, held.data, held.arrived_ns)]
