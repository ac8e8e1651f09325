"""Our host's bound on every reading by the stream's own pace (docs/protocol.md, "Message layer").

The page, after the catch-up: the hold alone cannot tell an outage from a
fixed error pattern (a stuck bit that makes frame F verify 256·k on makes F+1
verify 256·k on too), so

* a catch-up candidate may be no further past `last` than
  1.2 × the stream's pace × the time since it was last read + 16. The pace is
  the higher of its frames/s over the last 5 s and over the last second it
  was read; a stream not read for a second or more starts its pace afresh;
  while the pace is unknown (under 0.5 s of it), 4 000 frames/s;
* every frame of the stream that arrives and does not move it (it failed, or
  verified stale or duplicate) is *counted* if its counter byte is 1-4 past
  the last one counted. Once more than 127 are counted (and no more than the
  stream can have sent since it was last read), any new reading, the
  ordinary one too, must be at least that many frames on; a stream with no
  frame read yet counts from -1;
* a stream with no frame read yet whose frames keep arriving and failing
  (128 counted) is not caught up at all.

What the page leaves to the peer (its own choices, not the page's):

* both windows end at the stream's latest reading (the time since then is
  the outage the bound is about, not part of the pace); a window's frames/s
  is the freshness advanced from its earliest reading to the latest over the
  time between them; the pace is known once the readings since the stream's
  (re)start span PACE_MIN_SPAN_NS;
* "the last one counted" before anything is counted since the last reading
  is that reading's counter byte (-1, i.e. 0xFF, for a stream never read), so
  a stream's own next frames are counted from the first;
* "what the stream can have sent since it was last read" is the catch-up
  reach itself (1.2 × pace × time + 16, whole frames): the count used is the
  lower of the two, evaluated when the reading is judged;
* "past `last`" and "since it was last read" for a stream with no frame yet
  in the session: freshness + 1 frames (the stream starts at 0, from -1),
  counted from the session's start.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

PACE_FACTOR = 1.2
PACE_SLACK_FRAMES = 16
UNKNOWN_PACE_PER_S = 4000.0
# More than this many counted arrivals since the last reading and every new
# reading must be at least that many frames on.
ARRIVALS_FREE = 127
# A counted arrival's counter byte is 1-4 past the last one counted.
COUNTED_STEP_MAX = 4
# "The higher of its frames/s over the last 5 s and over the last second".
PACE_WINDOWS_NS = (5_000_000_000, 1_000_000_000)
# "A stream not read for a second or more starts its pace afresh."
PACE_RESTART_NS = 1_000_000_000
# "While the pace is unknown (under 0.5 s of it)."
PACE_MIN_SPAN_NS = 500_000_000
NS_PER_S = 1_000_000_000
# The counter byte a never-read stream counts from: -1.
NEVER_READ_LOW = 0xFF


@dataclass
class StreamPace:
    """One bound stream's pace: its readings' times, and the arrivals counted since the last."""

    # When the stream was last read (the session's start before its first reading).
    read_ns: int
    # Arrivals counted since the last reading, and the counter byte of the
    # last one counted (of the last reading before any; -1 if never read).
    counted: int = 0
    last_counted_low: int = NEVER_READ_LOW
    _readings: deque[tuple[int, int]] = field(default_factory=deque)

    def per_second(self) -> float | None:
        """The pace in frames/s, or None while it is unknown."""
        if len(self._readings) < 2:
            return None
        t_last, f_last = self._readings[-1]
        if t_last - self._readings[0][0] < PACE_MIN_SPAN_NS:
            return None
        rates = []
        for window in PACE_WINDOWS_NS:
            t_ref, f_ref = next((t, f) for t, f in self._readings if t >= t_last - window)
            if t_ref < t_last:
                rates.append((f_last - f_ref) * NS_PER_S / (t_last - t_ref))
        return max(rates) if rates else None

    def catch_up_reach(self, now_ns: int) -> float:
        """How far past `last` a catch-up candidate may be, in frames."""
        pace = self.per_second()
        if pace is None:
            pace = UNKNOWN_PACE_PER_S
        return PACE_FACTOR * pace * max(0, now_ns - self.read_ns) / NS_PER_S + PACE_SLACK_FRAMES

    def count(self, now_ns: int) -> int:
        """The arrivals counted, no more than the stream can have sent since it was last read."""
        return min(self.counted, math.floor(self.catch_up_reach(now_ns)))

    def admits(self, distance: int, now_ns: int, *, catch_up: bool) -> bool:
        """May a reading `distance` frames past `last` be used (or, caught up, held)?"""
        count = self.count(now_ns)
        if count > ARRIVALS_FREE and distance < count:
            return False
        return not catch_up or distance <= self.catch_up_reach(now_ns)

    def may_catch_up(self, never_read: bool, now_ns: int) -> bool:
        """False for a never-read stream whose frames keep arriving and failing (128 counted)."""
        return not (never_read and self.count(now_ns) > ARRIVALS_FREE)

    def read(self, freshness: int, now_ns: int) -> None:
        """A new reading of the stream."""
        if self._readings and now_ns - self._readings[-1][0] >= PACE_RESTART_NS:
            self._readings.clear()  # a pause is not its pace
        self.read_ns = now_ns
        self.counted = 0
        self.last_counted_low = freshness & 0xFF
        self._readings.append((now_ns, freshness))
        while now_ns - self._readings[0][0] > PACE_WINDOWS_NS[0]:
            self._readings.popleft()

    def arrived(self, low: int) -> bool:
        """A frame of the stream arrived and did not move it; True if it was counted."""
        if not 1 <= (low - self.last_counted_low) % 256 <= COUNTED_STEP_MAX:
            return False
        self.counted += 1
        self.last_counted_low = low
        return True


def distance_past(last: int | None, freshness: int) -> int:
    """Frames from `last` to `freshness`; with no `last`, from -1 (the stream's freshness + 1)."""
    return freshness + 1 if last is None else freshness - last
