"""EMG per batch (protocol 3, device to host): the device tags its
EmgSamples one batch at a time, and the host reads them only once the
batch's tag verifies, so a node on the link that forges the gated EMG
(the M-wave the controller and the fatigue monitor read) moves nothing.

Why a batch, not a tag per frame: EMG is the largest stream, and a tag per
EmgSamples would double it past what a CAN bus carries (docs/protocol.md,
"Bus budget"). Why per stream, not per channel: every EmgSamples, whatever
its channel, is one freshness stream (its frame id), so a batch is a run of
consecutive freshness values the host can check for gaps, and two streamed
channels fill a batch in half the time (half the latency).

The rule, both ends (docs/protocol.md, "EMG batches"):

* The device closes a batch at ``BATCH_FRAMES`` frames, once its first
  frame is ``BATCH_MAX_US`` old, and at the end of the stream or of the
  session, and sends one DeviceAuthenticator for it: ``tagged_id`` 0x600,
  counter byte the last frame's byte 1, tag ``SessionKey.batch_tag``
  (hal/auth.py: the session id, the frame id, the count, every frame's 8
  bytes in order, the last frame's full freshness).
* The host (``EmgBatchGate``, single-threaded and without I/O like the
  tag hold it sits beside, hal/device_tags.py) holds EmgSamples until a
  batch tag. The batch it tries is the run of held frames that ends at the
  newest one with the tag's counter byte, the longest first (at most
  ``BATCH_FRAMES``): consecutive counter bytes, each frame's CRC intact for
  the session at its freshness, all of them new on the stream, and then the
  CMAC. A batch that verifies is released, each frame with its freshness
  (hal/link_verifier.py reads it there and nowhere else); held frames
  older than it are given up (a batch whose tag never came, or a forger's).
* A tag that verifies nothing releases nothing and gives nothing up: a
  forged DeviceAuthenticator for 0x600 costs the owner nothing, the owner's
  own tag may still follow. Held frames are given up whole when their tag
  has not come within ``WAIT_NS``, when a verified batch after them shows
  they will never verify, or when more than ``HELD_MAX`` are held (a flood):
  the first frame of each such group counts one ``emg_batches_dropped``,
  each frame one ``device_tags_missing`` (logged, rate-limited). None of
  them moves the stream's freshness or the assembler's sample index.
* The honest cost: a frame injected into the middle of a real batch (or one
  real frame lost or corrupted on the line) fails the whole batch: its up
  to 8 real frames are lost, counted, and the next batch is read as ever
  (the assembler counts the gap as lost frames, with its true indices).

Without a session key (a protocol-2 baseline bench, ``check_device_tags``
False) the gate is not used and EmgSamples are read by their CRC, as before."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from itertools import pairwise

from hal.auth import SessionKey
from hal.catalog import Catalog
from hal.counters import Count
from hal.device_tags import Offered, Release
from hal.e2e import intact, rebuild
from hal.sequence import Verdict

BATCH_FRAMES = 8
BATCH_MAX_US = 20_000
# The tag follows its batch at once (BATCH_MAX_US at most after its first
# frame); only frames that will be given up anyway wait this out.
WAIT_NS = 500_000_000
HELD_MAX = 4 * BATCH_FRAMES
EARLY_MAX = 2
# A one-way outage may lose this many epochs of 256 EMG frames (the
# verifier's TELEMETRY_RESYNC_EPOCHS): the batch's CRCs pick the epoch
# before any CMAC runs.
RESYNC_EPOCHS = 4


@dataclass(frozen=True)
class _Held:
    data: bytes
    arrived_ns: int


@dataclass(frozen=True)
class _Early:
    counter: int
    tag: int
    arrived_ns: int


class EmgBatchGate:
    def __init__(self, catalog: Catalog) -> None:
        self.catalog = catalog
        self.emg_id = catalog.frame_id("EmgSamples")
        self.tag_id = catalog.frame_id("DeviceAuthenticator")
        self._held: deque[_Held] = deque()
        self._early: deque[_Early] = deque(maxlen=EARLY_MAX)

    def held(self) -> int:
        return len(self._held)

    def takes(self, frame_id: int, data: bytes) -> bool:
        """Whether this frame is the gate's: an EmgSamples, or an intact
        DeviceAuthenticator for EmgSamples (any other goes to the tag hold)."""
        if frame_id == self.emg_id:
            return True
        return (
            frame_id == self.tag_id
            and len(data) == 8
            and intact(frame_id, data)
            and int(self.catalog.unpack(frame_id, data, data[1]).signals["tagged_id"])
            == self.emg_id
        )

    def offer(
        self, frame_id: int, data: bytes, now_ns: int, key: SessionKey, last: int | None
    ) -> Offered:
        """One frame the gate ``takes``. ``key``: the session's; ``last``: the
        freshness of the last EmgSamples the session read (None: none yet)."""
        counts: list[Count] = []
        releases = self._expired(now_ns)
        if frame_id == self.emg_id:
            self._held.append(_Held(bytes(data), now_ns))
            if len(self._held) > HELD_MAX:
                counts.append(Count.DEVICE_TAG_HOLD_OVERFLOWS)
                releases.extend(self._give_up(len(self._held) - HELD_MAX))
            early = self._early_tag(data[1] if len(data) > 1 else -1)
            if early is not None:
                released = self._try(early.counter, early.tag, key, last)
                if released is not None:
                    releases.extend(released)
                else:
                    counts.append(Count.DEVICE_TAG_FAILURES)
            return Offered(tuple(releases), tuple(counts))
        msg = self.catalog.unpack(self.tag_id, data, data[1])
        counter, tag = data[1], int(msg.signals["tag"])
        if not any(h.data[1:2] == bytes([counter]) for h in self._held):
            # Before its last frame (a bus that sends by priority: 0x0F6
            # wins over 0x600): kept, tried when that frame comes.
            counts.append(Count.DEVICE_TAGS_WITHOUT_FRAME)
            self._early.append(_Early(counter, tag, now_ns))
            return Offered(tuple(releases), tuple(counts))
        released = self._try(counter, tag, key, last)
        if released:
            releases.extend(released)
        else:
            counts.append(Count.DEVICE_TAG_FAILURES)
        return Offered(tuple(releases), tuple(counts))

    def _try(
        self, counter: int, tag: int, key: SessionKey, last: int | None
    ) -> list[Release] | None:
        """The batch this tag verifies, released (and what it shows will
        never verify, given up); None if it verifies none."""
        held = list(self._held)
        end = max(
            (i for i, h in enumerate(held) if len(h.data) == 8 and h.data[1] == counter), default=-1
        )
        if end < 0:
            return None
        for count in range(min(BATCH_FRAMES, end + 1), 0, -1):
            run = held[end - count + 1 : end + 1]
            if any(len(h.data) != 8 for h in run):
                continue
            if any((b.data[1] - a.data[1]) & 0xFF != 1 for a, b in pairwise(run)):
                continue
            for last_value in self._candidates(last, counter):
                first = last_value - count + 1
                if last is not None and first <= last:
                    continue
                if not all(
                    intact(self.emg_id, h.data, key.session_id, first + k)
                    for k, h in enumerate(run)
                ):
                    continue
                frames = tuple(h.data for h in run)
                if key.verify_batch(self.emg_id, frames, last_value, tag):
                    out = self._give_up(end - count + 1)
                    for k in range(count):
                        h = self._held.popleft()
                        out.append(
                            Release(self.emg_id, h.data, h.arrived_ns, batch_freshness=first + k)
                        )
                    return out
        return None

    @staticmethod
    def _candidates(last: int | None, counter: int) -> list[int]:
        """The full freshness values the last frame's counter byte may stand
        for: the nearest new one, then one epoch further each."""
        verdict, value = rebuild(last, counter)
        base = value if verdict is Verdict.NEW else value + 256
        return [base + 256 * k for k in range(RESYNC_EPOCHS + 1)]

    def _early_tag(self, counter: int) -> _Early | None:
        for early in reversed(self._early):
            if early.counter == counter:
                self._early.remove(early)
                return early
        return None

    def _give_up(self, n: int) -> list[Release]:
        """The oldest ``n`` held frames, released to be dropped: the first
        counts the batch (hal/link_verifier.py)."""
        out: list[Release] = []
        for k in range(min(n, len(self._held))):
            h = self._held.popleft()
            out.append(Release(self.emg_id, h.data, h.arrived_ns, batch_dropped=k == 0))
        return out

    def _expired(self, now_ns: int) -> list[Release]:
        while self._early and now_ns - self._early[0].arrived_ns > WAIT_NS:
            self._early.popleft()
        n = 0
        for h in self._held:
            if now_ns - h.arrived_ns <= WAIT_NS:
                break
            n += 1
        return self._give_up(n)

    def expire(self, now_ns: int) -> tuple[Release, ...]:
        """The frames whose batch tag did not come in time (the receiver
        calls it when the line is idle)."""
        return tuple(self._expired(now_ns))

    def clear(self) -> None:
        """The session changed: what is held was another session's stream,
        which nothing reads any more (not counted, as the tag hold's)."""
        self._early.clear()
        self._held.clear()
