"""How far a device stream can have advanced while the host did not hear it:
the bound on the host's catch-up after a one-way outage (hal/e2e.py).

Why time and not only the CRC: a fixed error pattern (a stuck bit in a
controller mailbox, a gateway buffer or a driver) that makes one frame verify
256·k frames ahead makes the next frame verify 256·k ahead too, because the
CRC is linear. Holding the value until the next frame confirms it cannot tell
that from a real outage; the clock can. A stream that arrived at 20 frames/s
and was last heard 60 ms ago cannot be 300 frames further on.

The bound is one-sided: a stream may send fewer frames than its pace says (it
paused: no pulses while the device fell back), never many more than its pace
over the last 5 s or the last second, whichever is higher (a pause of a
second or more restarts the measurement). A stream whose
pace rose during the outage beyond the margin is not caught up and stays lost
for the rest of the session (nothing reconnects for one stream); the host sees
a lost stream, never wrong data.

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
# The pace is also measured over the last second, and the larger of the two
# is taken: a stream that sped up (a stand-up after calibration) must not be
# judged by the seconds before.
RECENT_NS = 1_000_000_000
# A stream not read for this long starts its pace afresh when it is read
# again: a pause (no pulses while seated) is not its pace.
PAUSE_NS = 1_000_000_000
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
# An arrival that does not move the stream counts only if its counter byte is
# 1..ARRIVAL_STEP past the last one counted (as a stream's own frames are,
# with a stuck bit or without): random or replayed frames injected on the id
# mostly are not, and must not push the stream's bound past its own frames.
ARRIVAL_STEP = 4


@dataclass
class StreamPace:
    """One bound device stream's frames heard: time and freshness."""

    # Used while the pace is unknown (fewer than MIN_SPAN_NS of samples):
    # the most frames per second one stream of this link can carry.
    ceiling_hz: float
    _samples: deque[tuple[int, int]] = field(default_factory=deque)
    _last: tuple[int, int] | None = None
    # frames of the stream that arrived since it was last read and did not
    # move it (failed, or verified stale or duplicate): each was sent, so the
    # stream is at least this far on
    arrived: int = 0
    _arrived_low: int | None = None

    def missed(self, low: int) -> int:
        """A frame of the stream that did not move it, counter byte ``low``."""
        if self._arrived_low is None:
            self.arrived, self._arrived_low = 1, low
        else:
            step = (low - self._arrived_low) & 0xFF
            if 1 <= step <= ARRIVAL_STEP:
                self.arrived += step
                self._arrived_low = low
        return self.arrived

    def heard(self, now_ns: int, freshness: int) -> None:
        if self._last is not None and now_ns - self._last[0] >= PAUSE_NS:
            self._samples.clear()
        self._last = now_ns, freshness
        self.arrived, self._arrived_low = 0, None
        if not self._samples or now_ns - self._samples[-1][0] >= SAMPLE_SPACING_NS:
            self._samples.append((now_ns, freshness))
        while len(self._samples) > 2 and now_ns - self._samples[1][0] >= WINDOW_NS:
            self._samples.popleft()

    def frames_per_s(self) -> float | None:
        if self._last is None or not self._samples:
            return None
        t1, f1 = self._last
        rates = []
        for t0, f0 in (self._samples[0], self._recent_sample(t1)):
            if t1 - t0 >= MIN_SPAN_NS and f1 > f0:
                rates.append((f1 - f0) / ((t1 - t0) / 1e9))
        return max(rates) if rates else None

    def _recent_sample(self, t1: int) -> tuple[int, int]:
        """The newest sample at least RECENT_NS before ``t1`` (else the oldest)."""
        chosen = self._samples[0]
        for sample in self._samples:
            if t1 - sample[0] < RECENT_NS:
                break
            chosen = sample
        return chosen

    def may_catch_up(self) -> bool:
        """A stream never read whose frames keep arriving and failing has no
        outage to catch up from: its frames are corrupt (a bit wrong from its
        first frame) or injected, and a catch-up would use them."""
        return self._last is not None or self.arrived < LOST_PLACE

    def min_new(self, now_ns: int, since_ns: int) -> int:
        """How far on a new reading of the stream's next frame must be: past
        every frame that arrived and did not move it, once that is more than
        the 127 frames within which the stream cannot have lost its place
        (below it a stuck bit cannot verify: the rebuilt high bits are right,
        the error is the bit alone, and HD 4 sees it). Capped by what the
        stream can have sent in the time it was not read; and only arrivals
        whose counter bytes follow on count (``missed``): frames injected on
        the id (replays, other sessions' frames) delay a stream's recovery by
        a few frames at most."""
        if self.arrived < LOST_PLACE:
            return 1  # every frame in the common case: no pace computed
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
