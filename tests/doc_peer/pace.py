"""Our host's bound on every reading by the stream's own pace (docs/protocol.md, "Message layer").

The page, after the catch-up: the hold alone cannot tell an outage from a
fixed error pattern (a stuck bit that makes frame F verify 256·k on makes F+1
verify 256·k on too), so

* a catch-up candidate may be no further past `last` than
  1.2 × the stream's measured frames/s × the time since it was last read + 16
  (4 000 frames/s while its pace is unknown);
* once more than 127 of the stream's frames have arrived and failed since it
  was last read, any new reading, the ordinary one too, must be at least that
  many frames on.

The page does not say how the pace is measured; this peer's choice (its own,
not the page's): frames/s over the stream's readings of the last
PACE_WINDOW_NS, and at least the two latest (freshness advanced / time
between the first and the latest of them, at the peer's clock), known once
those readings span PACE_MIN_SPAN_NS.
Nor does it say what "past `last`" and "since it was last read" mean for a
stream with no frame yet in the session; here: freshness + 1 frames (the
stream starts at 0), counted from the session's start.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

PACE_FACTOR = 1.2
PACE_SLACK_FRAMES = 16
UNKNOWN_PACE_PER_S = 4000.0
# More than this many failed arrivals since the last reading and every new
# reading must be at least that many frames on.
ARRIVALS_FREE = 127
PACE_WINDOW_NS = 2_000_000_000
PACE_MIN_SPAN_NS = 500_000_000
NS_PER_S = 1_000_000_000


@dataclass
class StreamPace:
    """One bound stream's pace: its readings' times, and the frames that failed since the last."""

    # When the stream was last read (the session's start before its first reading).
    read_ns: int
    failed_arrivals: int = 0
    _readings: deque[tuple[int, int]] = field(default_factory=deque)

    def per_second(self) -> float | None:
        """The measured frames/s, or None while it is unknown."""
        if len(self._readings) < 2:
            return None
        (t0, f0), (t1, f1) = self._readings[0], self._readings[-1]
        if t1 - t0 < PACE_MIN_SPAN_NS:
            return None
        return (f1 - f0) * NS_PER_S / (t1 - t0)

    def catch_up_reach(self, now_ns: int) -> float:
        """How far past `last` a catch-up candidate may be, in frames."""
        pace = self.per_second()
        if pace is None:
            pace = UNKNOWN_PACE_PER_S
        return PACE_FACTOR * pace * max(0, now_ns - self.read_ns) / NS_PER_S + PACE_SLACK_FRAMES

    def admits(self, distance: int, now_ns: int, *, catch_up: bool) -> bool:
        """May a reading `distance` frames past `last` be used (or, caught up, held)?"""
        if self.failed_arrivals > ARRIVALS_FREE and distance < self.failed_arrivals:
            return False
        return not catch_up or distance <= self.catch_up_reach(now_ns)

    def read(self, freshness: int, now_ns: int) -> None:
        """A new reading of the stream."""
        self.read_ns = now_ns
        self.failed_arrivals = 0
        self._readings.append((now_ns, freshness))
        # The window keeps the two latest readings whatever their age: across
        # an outage the pace is then the one through it.
        while len(self._readings) > 2 and now_ns - self._readings[0][0] > PACE_WINDOW_NS:
            self._readings.popleft()

    def failed(self) -> None:
        """A frame of the stream arrived and gave no reading."""
        self.failed_arrivals += 1


def distance_past(last: int | None, freshness: int) -> int:
    """Frames from `last` to `freshness`; with no `last`, the stream's freshness + 1."""
    return freshness + 1 if last is None else freshness - last
