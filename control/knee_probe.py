"""The use-day operating-point anchor of one quadriceps (issue 26): find,
from the knee goniometer alone, the force that actually holds the knee, and
stand just above it.

The controller's holding force comes from the assumed leg (off by up to
±25 %) and its margin covers that error as well as the weight shifts; for
the weaker half of the patients 1.3 × that figure is near the ceiling from
the start. What holds the knee can be found standing: once the knee is
locked, lower the target slowly until the goniometer shows the knee leaving
its stop, go back at once to the level that held (the knee loop and the
walker's arms make a probe that overshoots by a degree survivable), and
stand at that level plus a margin. The margin is in force, so the model's
recruitment curve turns it into current at its local slope; the model's
fatigue law carries the anchor forward as a *relative* decline (the target
stays a force, the feed-forward inverts it with the fatigue state of now),
and a re-probe now and then corrects what that law gets wrong.

Evidence of a knee that gives is bias-free: the rise of the goniometer's
short mean above its own locked reading, with the knee observer's velocity
flexing; never the absolute angle (the goniometer reads a degree off and
drifts). (At 0.3 deg noise the observer's velocity swings by ±20 deg/s from
period to period, so in practice the rise decides.) The probe acts on a
factor (``scale``) on a level it is given, in any unit proportional to
force, and reports the level that held (``anchor``); the standing
controller (control/standing.py) turns it into a current. It reads the
goniometer reading, the observer's velocity and the present command,
nothing else.

Safety: the probe never lowers the target while the knee is not locked and
quiet; it stops at ``floor_fraction`` of the set-up's holding force and at
the programme's ``min_stance_ma`` (the supervisor enforces that floor too;
the probe does not rely on it); a goniometer that goes quiet (dropout)
during a probe ends it at once, back to the level that held when it began;
a give holds the current (never lowered) for ``catch_hold_s``."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum


@dataclass(frozen=True)
class ProbeSettings:
    # Off by default: the standing controller then behaves as before. The
    # descent rate of the wearable scenario was chosen on the wearable
    # training population (bench/train_gains.py --probe on
    # configs/evaluations/wearable-train.yaml); the rest are chosen values
    # (docs/controllers.md says which were measured).
    enabled: bool = False
    start_s: float = 8.0  # after the take-over: stood up, knees loaded
    settle_s: float = 3.0  # the knee quiet this long before a probe starts
    rate_per_s: float = 0.01  # the target lowered by this fraction of its start per second
    floor_fraction: float = 0.35  # never below this fraction of the level a probe starts from
    give_deg: float = 0.6  # the short mean's rise above the locked reading that is a give
    give_velocity_deg_s: float = 1.0  # ... with the knee flexing at least this fast
    window: int = 4  # readings in the short mean (0.2 s at 20 Hz)
    baseline_s: float = 3.0  # the locked reading's low-pass while the knee is quiet
    lookback_s: float = 1.0  # the level that held: the target this long before the give
    margin: float = 0.15  # stand at the level that held × (1 + margin)
    reprobe_s: float = 60.0  # a new probe this long after the last one ended
    catch_hold_s: float = 1.0  # after a give the current is not lowered for this long
    min_stance_ma: float = 60.0  # the programme's standing floor (hal/walker_core.py)
    sensor_timeout_s: float = 0.3

    def __post_init__(self) -> None:
        checks = {
            "start_s": self.start_s >= 0,
            "settle_s": self.settle_s >= 0,
            "rate_per_s": 0 < self.rate_per_s <= 0.2,
            "floor_fraction": 0 < self.floor_fraction <= 1,
            "give_deg": self.give_deg > 0,
            "give_velocity_deg_s": self.give_velocity_deg_s >= 0,
            "window": self.window >= 1,
            "baseline_s": self.baseline_s > 0,
            "lookback_s": self.lookback_s >= 0,
            "margin": 0 <= self.margin <= 1,
            "reprobe_s": self.reprobe_s > 0,
            "catch_hold_s": self.catch_hold_s >= 0,
            "min_stance_ma": self.min_stance_ma >= 0,
            "sensor_timeout_s": self.sensor_timeout_s > 0,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"probe settings out of range: {', '.join(bad)}")


class ProbePhase(Enum):
    WAITING = "waiting"  # for the knee to lock, or for the next probe
    PROBING = "probing"  # lowering the target
    CATCHING = "catching"  # a give: back up, the current held


@dataclass(frozen=True)
class ProbeOutput:
    scale: float  # the factor on the controller's target (1 outside a probe)
    hold: bool  # never lower the current this period (a knee that gives)
    # The level that held (the base level × scale, before the knee showed
    # the give), when a give was found this period; None otherwise.
    anchor: float | None = None
    # The knee gave outside a probe: the standing level was too low.
    gave_unprobed: bool = False
    # This period's notice for the clinician, if any.
    event: str | None = None


class KneeProbe:
    """One quadriceps' probe; ``update`` once per control period."""

    def __init__(self, settings: ProbeSettings) -> None:
        self.s = settings
        self.phase = ProbePhase.WAITING
        self.scale = 1.0
        self.probes = 0
        self.anchors = 0
        self._recent: deque[float] = deque(maxlen=settings.window)
        self._baseline: float | None = None
        self._seen_s: float | None = None
        self._quiet_since: float | None = None
        self._t0: float | None = None
        self._t: float | None = None
        self._next_probe_s = -math.inf
        self._gave_s = -math.inf
        self._history: deque[tuple[float, float]] = deque()
        self._start = 0.0

    def _fresh(self, t_s: float) -> bool:
        return self._seen_s is not None and t_s - self._seen_s <= self.s.sensor_timeout_s

    def rise_deg(self) -> float | None:
        """The short mean's rise above the locked reading: bias-free (a
        constant offset and a drift of a fraction of a degree a minute
        cancel)."""
        if self._baseline is None or len(self._recent) < self.s.window:
            return None
        return sum(self._recent) / len(self._recent) - self._baseline

    def _giving(self, velocity_deg_s: float) -> bool:
        rise = self.rise_deg()
        return (
            rise is not None
            and rise > self.s.give_deg
            and velocity_deg_s >= self.s.give_velocity_deg_s
        )

    def _track(self, t_s: float, dt: float, reading_deg: float | None, velocity: float) -> None:
        if reading_deg is None or not math.isfinite(reading_deg):
            return
        self._seen_s = t_s
        self._recent.append(reading_deg)
        if len(self._recent) < self.s.window:
            return
        mean = sum(self._recent) / len(self._recent)
        if self._baseline is None:
            self._baseline = mean
            return
        rise = mean - self._baseline
        # The locked reading follows the knee only while it is quiet on its
        # stop (a lean into the C-posture moves it slowly; a give fast).
        if self.phase is not ProbePhase.CATCHING and abs(rise) < self.s.give_deg / 2:
            a = 1.0 - math.exp(-dt / self.s.baseline_s) if dt > 0 else 0.0
            self._baseline += a * rise
        # Quiet: on its locked reading (the observer's velocity is too noisy
        # at 0.3 deg to say more than the short mean does).
        if abs(rise) < self.s.give_deg / 2:
            if self._quiet_since is None:
                self._quiet_since = t_s
        else:
            self._quiet_since = None

    def update(
        self,
        t_s: float,
        reading_deg: float | None,
        velocity_deg_s: float,
        base: float,
        current_ma: float,
        ready: bool,
    ) -> ProbeOutput:
        """``base``: the level the controller stands at now without a probe,
        in any unit proportional to force (the standing controller: the
        model's force fraction); ``ready``: the knee loop is not pushing (the
        knee is locked as far as it knows); ``current_ma``: the command now."""
        s = self.s
        if self._t0 is None:
            self._t0 = t_s
        dt = 0.0 if self._t is None else max(0.0, t_s - self._t)
        self._t = t_s
        self._track(t_s, dt, reading_deg, velocity_deg_s)
        fresh = self._fresh(t_s)
        giving = fresh and self._giving(velocity_deg_s)
        # What the probe has asked for recently.
        self._history.append((t_s, base * self.scale))
        while self._history and self._history[0][0] < t_s - s.lookback_s - 1.0:
            self._history.popleft()

        if self.phase is ProbePhase.PROBING:
            if giving:
                held = self._history[0][1]
                for t, level in self._history:
                    if t <= t_s - s.lookback_s:
                        held = level
                self.scale = 1.0
                self.phase = ProbePhase.CATCHING
                self._gave_s = t_s
                self._next_probe_s = t_s + s.reprobe_s
                self.anchors += 1
                self._history.clear()
                return ProbeOutput(
                    1.0,
                    True,
                    anchor=held,
                    event=f"knee probe: the knee gave at {current_ma:.0f} mA; standing "
                    f"{100 * s.margin:.0f} % above the level that held",
                )
            if not fresh:
                self.scale = 1.0
                self.phase = ProbePhase.WAITING
                self._next_probe_s = t_s + s.reprobe_s
                return ProbeOutput(
                    1.0, False, event="knee probe: knee angle lost, back to the level that held"
                )
            lowest = s.floor_fraction * self._start / max(base, 1e-9)
            if self.scale <= lowest or current_ma <= s.min_stance_ma:
                self.scale = 1.0
                self.phase = ProbePhase.WAITING
                self._next_probe_s = t_s + s.reprobe_s
                return ProbeOutput(
                    1.0, False, event="knee probe: no give down to its floor, level kept"
                )
            # Lowered only on a period with a reading: a knee not seen is
            # not lowered on (before the timeout says it is lost).
            seen = self._seen_s == t_s
            step = s.rate_per_s * dt * self._start / max(base, 1e-9) if seen else 0.0
            self.scale = max(self.scale - step, lowest)
            return ProbeOutput(self.scale, False)

        if self.phase is ProbePhase.CATCHING:
            if t_s - self._gave_s < s.catch_hold_s or giving:
                return ProbeOutput(1.0, True)
            rise = self.rise_deg()
            settled = self._quiet_since is not None or (rise is not None and rise < s.give_deg / 2)
            if settled:
                # The knee is back on a stop: its reading now is the new
                # locked reading.
                if self._recent:
                    self._baseline = sum(self._recent) / len(self._recent)
                self.phase = ProbePhase.WAITING
            return ProbeOutput(1.0, False)

        # WAITING
        if giving:
            self.phase = ProbePhase.CATCHING
            self._gave_s = t_s
            # Before the first anchor the knee loop answers it alone (the
            # knees loaded, a weight shift on the set-up's level); once
            # standing on an anchor, the anchor was too low: raised.
            anchored = self.anchors > 0
            return ProbeOutput(
                1.0,
                True,
                gave_unprobed=anchored,
                event="knee probe: the knee gave at the anchored level; raised"
                if anchored
                else None,
            )
        quiet = (
            self._quiet_since is not None
            and t_s - self._quiet_since >= s.settle_s
            and t_s - self._t0 >= s.start_s
        )
        if (
            quiet
            and fresh
            and ready
            and t_s >= self._next_probe_s
            and current_ma > s.min_stance_ma
            and base > 0
        ):
            self.phase = ProbePhase.PROBING
            self.probes += 1
            self.scale = 1.0
            self._start = base
        return ProbeOutput(self.scale, False)
