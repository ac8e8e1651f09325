"""When the console last heard the device, by the wall clock (issue 29,
item 3): after DEVICE LOST nothing the device reported is live any more, so
the page shows each such value with its age, and the console's last words
say what is known ("device lost at HH:MM:SS: check the patient") instead of
what the host alone did.

The loop's telemetry carries ``t_host_ns`` (CLOCK_MONOTONIC, one clock for
every process of the machine) and ``device_alive``; the wall-clock time of
a sample is the console's ``time.time()`` less the sample's age."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

# No telemetry for this long and the page's values are stale too (the loop
# sends at 20 Hz; a loop that stalls or dies says nothing more).
STALE_AFTER_S = 2.0


def wall_of(
    t_host_ns: object, now_wall_s: float | None = None, now_monotonic_ns: int | None = None
) -> float:
    """The wall-clock time (s since the epoch) of a CLOCK_MONOTONIC stamp;
    now when the stamp is missing or from the future. ``now_wall_s`` and
    ``now_monotonic_ns``: one instant on both clocks (a test's exact one;
    by default the clocks are read now)."""
    wall = time.time() if now_wall_s is None else now_wall_s
    if not isinstance(t_host_ns, int):
        return wall
    mono_ns = time.monotonic_ns() if now_monotonic_ns is None else now_monotonic_ns
    age_s = (mono_ns - t_host_ns) / 1e9
    return wall - max(0.0, age_s)


def clock(t_wall_s: float) -> str:
    """HH:MM:SS, local time (what the clinician's watch says)."""
    return time.strftime("%H:%M:%S", time.localtime(t_wall_s))


@dataclass(frozen=True)
class Freshness:
    """``heard_wall_s``: the last sample with the device answering (None:
    never); ``lost_wall_s``: the first sample without, since (None: it
    answers, or was never heard)."""

    heard_wall_s: float | None = None
    lost_wall_s: float | None = None
    last_state: str | None = None  # the device's own state in its last answer

    def after(self, alive: bool, t_wall_s: float, state: object = None) -> Freshness:
        """The freshness once a sample at ``t_wall_s`` said ``alive`` (and
        the device's ``state``, when it answered)."""
        if alive:
            return Freshness(t_wall_s, None, None if state is None else str(state))
        if self.lost_wall_s is not None:
            return self
        return Freshness(self.heard_wall_s, t_wall_s, self.last_state)

    @property
    def lost(self) -> bool:
        return self.lost_wall_s is not None

    def lost_words(self) -> str | None:
        """ "device lost at HH:MM:SS (last heard HH:MM:SS)", or None while it answers."""
        if self.lost_wall_s is None:
            return None
        heard = ""
        if self.heard_wall_s is not None:
            said = f", {self.last_state}" if self.last_state else ""
            heard = f" (last heard {clock(self.heard_wall_s)}{said})"
        return f"device lost at {clock(self.lost_wall_s)}{heard}"

    def page(self) -> dict[str, Any]:
        return {
            "heard_wall_s": self.heard_wall_s,
            "lost_wall_s": self.lost_wall_s,
            "last_state": self.last_state,
            "stale_after_s": STALE_AFTER_S,
        }
