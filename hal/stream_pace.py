"""How far a device stream can have advanced while the host did not hear it:
the bound on the host's catch-up after a one-way outage (hal/e2e.py).

Why time and not only the CRC: a fixed error pattern (a stuck bit in a
controller mailbox, a gateway buffer or a driver) that makes one frame verify
256·k frames ahead makes the next frame verify 256·k ahead too, because the
CRC is linear. Holding the value until the next frame confirms it cannot tell
that from a real outage; the clock can. A stream that arrived at 20 frames/s
and was last heard 60 ms ago cannot be 300 frames further on.

The bound is one-sided: a stream may send fewer frames than its pace says (it
paused: no pulses while the device fell back), never many more. A stream whose
pace rose during the outage beyond the margin is not caught up and stays lost
until the session is opened again; the host sees that as a lost stream (safe),
never as wrong data.

The bound is two-sided in one way: the frames that arrived and failed were
sent, so a reading that puts the stream behind their count is refused (a
stuck bit of the counter byte can read 240 frames back: 16 − 256)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

# The pace is measured over the last seconds the stream was heard, from
# samples at least this far apart (a short window would take one burst of
# status-on-change for the stream's rate, a long one an old rate).
SAMPLE_SPACING_NS = 250_000_000
WINDOW_NS = 5_000_000_000
MIN_SPAN_NS = 500_000_000
# Margin on the measured pace: the device's clock against ours (well under
# 1 %), frames sent at once on a change, a stimulation frequency raised by a
# fifth during the outage. Why not more: with the host's 4 epochs (a
# candidate at most 1 279 past its last value) a stuck bit that verifies one
# epoch (256 frames) ahead of a stream at a steady pace would need
# 256 + t <= 1.2 t + 16 (t >= 1 200 frames) and t + 256 <= 1 279 (t <= 1 023)
# at once: it is never used. At a margin of 1.25 it could be, for t in
# 960..1 023.
PACE_MARGIN = 1.2
# frames after which a stream's rebuilt high bits can be wrong
LOST_PLACE = 128
SLACK_FRAMES = 16


@dataclass
class StreamPace:
    """One bound device stream's frames heard: time and freshness."""

    # Used while the pace is unknown (fewer than MIN_SPAN_NS of samples):
    # the most frames per second one stream of this link can carry.
    ceiling_hz: float
    _samples: deque[tuple[int, int]] = field(default_factory=deque)
    _last: tuple[int, int] | None = None
    # frames of the stream that arrived since it was last heard and failed
    # every reading: each was sent, so the stream is at least this far on
    arrived: int = 0

    def missed(self) -> int:
        self.arrived += 1
        return self.arrived

    def heard(self, now_ns: int, freshness: int) -> None:
        self._last = now_ns, freshness
        self.arrived = 0
        if not self._samples or now_ns - self._samples[-1][0] >= SAMPLE_SPACING_NS:
            self._samples.append((now_ns, freshness))
        while len(self._samples) > 2 and now_ns - self._samples[1][0] >= WINDOW_NS:
            self._samples.popleft()

    def frames_per_s(self) -> float | None:
        if self._last is None or not self._samples:
            return None
        t0, f0 = self._samples[0]
        t1, f1 = self._last
        if t1 - t0 < MIN_SPAN_NS or f1 <= f0:
            return None
        return (f1 - f0) / ((t1 - t0) / 1e9)

    def min_new(self, now_ns: int, since_ns: int) -> int:
        """How far on a new reading of the stream's next frame must be: past
        every frame that arrived and failed, once that is more than the 127
        frames within which the stream cannot have lost its place (below it
        a stuck bit cannot verify: the rebuilt high bits are right, the error
        is the bit alone, and HD 4 sees it). Capped by what the stream can
        have sent in the time it was not read: frames beyond that were
        injected (replays, other sessions' frames), and a replayer between
        the device's frames, which are read at their pace, changes nothing."""
        failed = min(self.arrived, self.max_ahead(now_ns, since_ns) - SLACK_FRAMES)
        return failed + 1 if failed >= LOST_PLACE else 1

    def max_ahead(self, now_ns: int, since_ns: int) -> int:
        """Frames the stream can have sent since it was last heard (since
        ``since_ns``, the session's start, if it never was)."""
        last_ns = self._last[0] if self._last is not None else since_ns
        silent_s = max(now_ns - last_ns, 0) / 1e9
        rate = self.frames_per_s()
        rate = self.ceiling_hz if rate is None else min(rate * PACE_MARGIN, self.ceiling_hz)
        return math.ceil(silent_s * rate) + SLACK_FRAMES
