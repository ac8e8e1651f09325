"""The fatigue controller standing the patient in the product (issue 26):
the host loop's STANCE intensity of each quadriceps comes from its
``control.standing.StandingController`` (the one ``fes evaluate`` scores),
fed by the sensors the session has; every other phase is the programme's.

Hand-overs are bumpless both ways:

* into STANCE (after the stand-up ramp, a swing, a take-over from the
  device) the controller starts from the level the programme reached;
* out of STANCE the programme continues from the controller's level
  (``WalkerCore.hold_levels``): the swing's stance leg, the landing leg's
  return, the sit-down ramp;
* outside STANCE the controller follows what is sent, so its fatigue model
  knows the muscle's history (a swing rests the quadriceps).

A clinician's joystick adjustment of a controlled quadriceps while it runs
changes the margin (force above the holding force), not the current: the
controller finds the current for it.

Sensor dropout: when no reading of the strategy's sensors has arrived for
``dropout_s``, the command moves to the programme's level at
``fallback_rate_ma_per_s`` (no step) and stays there; when readings return
the controller takes over again from that level.

The EMG path needs the M-wave per recruited fraction of this session's
fresh muscle: the median of the first stance pulses' PTP / recruitment gives
it (the calibration day's fit maps its ratio to force). Until then the
controller runs on its model alone."""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from control.controller_notices import NoticeKind
from control.estimator import EmgCalibration
from control.intensity import ControlOutput, Strategy
from control.ptp_force import PtpForceFit
from control.standing import SensorFrame, StandingController
from hal.protocol import Phase

CLOSED_LOOP: tuple[Strategy, ...] = ("feedback", "feedforward_feedback")
FORCE_SETTLE_S = 0.3


@dataclass(frozen=True)
class StanceSettings:
    margin_step: float = 0.05  # one joystick step
    min_margin: float = 0.0
    max_margin: float = 0.6
    # Longer than the EMG's own path (device blocks, gating: a few hundred
    # ms), so a slow block is not a dropout.
    dropout_s: float = 1.0
    fallback_rate_ma_per_s: float = 20.0
    emg_reference_pulses: int = 10
    # A swing's carrier rises this fast before the swing (the supervisor
    # bounds it by the programme's rise rate as every other demand).
    preload_rise_ma_per_s: float = 1000.0
    # M-waves of pulses this far from the present command are a transient's
    # (a swing, a load-up): the PTP per recruited fraction is not the
    # force's there, so they are not read as force.
    emg_steady_pct: float = 10.0


class EmgReference:
    """The M-wave per recruited fraction of this session's fresh muscle:
    the median over its first ``pulses`` stance pulses (PTP / recruitment
    at each pulse's own current), with the calibration day's PTP-force fit
    the EMG force estimate's calibration. Day-to-day changes of electrode
    and skin move the PTP by more than fatigue does: a reference from
    another day would read as fatigue (or as strength)."""

    def __init__(self, fit: PtpForceFit, pulses: int) -> None:
        self.fit, self.pulses = fit, pulses
        self._seen: list[float] = []
        self.calibration: EmgCalibration | None = None

    def add(self, ptp_mv: float, recruited: float) -> EmgCalibration | None:
        """The calibration once this pulse completes it (once), else None."""
        if self.calibration is not None or recruited < 0.05 or not ptp_mv > 0:
            return None
        self._seen.append(ptp_mv / recruited)
        if len(self._seen) < self.pulses:
            return None
        self.calibration = EmgCalibration(self.fit, statistics.median(self._seen))
        return self.calibration


@dataclass(frozen=True)
class KneeReading:
    side: str  # "l" or "r"
    flexion_deg: float

    def deliver(self, stance: StanceControl, t_s: float) -> None:
        stance.on_knee(self.side, t_s, self.flexion_deg)


@dataclass(frozen=True)
class ForceReading:
    channel: int
    force_n: float

    def deliver(self, stance: StanceControl, t_s: float) -> None:
        stance.on_force(self.channel, t_s, self.force_n)


@dataclass(frozen=True)
class HandleReading:
    """The walker's handle load cells: each side's vertical force, None for
    a handle without a reading (its cell absent or faulted)."""

    left_n: float | None
    right_n: float | None

    def deliver(self, stance: StanceControl, t_s: float) -> None:
        stance.on_handles(t_s, self.left_n, self.right_n)


@dataclass(frozen=True)
class BenchTruth:
    """A bench's truth of one quadriceps after a pulse (its force, knee,
    holding force): for a yardstick that is allowed to see it (``fes
    evaluate``'s oracle), delivered as a bench transducer's reading is.
    It goes to the quadriceps' ``truth_sink`` only, never into a
    controller's frame: a controller reads sensors."""

    channel: int
    truth: Any

    def deliver(self, stance: StanceControl, t_s: float) -> None:
        stance.on_truth(self.channel, self.truth)


@dataclass(frozen=True)
class InsoleReading:
    """A pressure insole's total under one foot: the load that leg carries."""

    side: str  # "l" or "r"
    load_n: float

    def deliver(self, stance: StanceControl, t_s: float) -> None:
        stance.on_insole(self.side, t_s, self.load_n)


StanceReading = KneeReading | ForceReading | HandleReading | InsoleReading | BenchTruth


@dataclass
class ControlledQuad:
    """One quadriceps under the controller; ``side`` is "l" or "r"."""

    channel: int
    side: str
    controller: StandingController
    ptp_fit: PtpForceFit | None = None
    # Where a bench's truth goes (BenchTruth): a yardstick's, never a
    # controller's; None: this quadriceps takes none.
    truth_sink: Callable[[Any], None] | None = None
    active: bool = False
    in_fallback: bool = False
    last_reading_s: float | None = None
    last_output: ControlOutput | None = None
    _pending: dict[str, float] = field(default_factory=dict)
    _reference: EmgReference | None = None
    _events_seen: int = 0
    ready_since_s: float | None = None  # at the single-stance level since

    @property
    def role(self) -> str:
        return f"quad_{self.side}"


@dataclass(frozen=True)
class StanceEvent:
    """One event for the loop's record: the sentence, the channel it is
    about, and the controller's notice kind if it is one of its notices."""

    text: str
    channel: int
    notice: NoticeKind | None = None

    def fields(self) -> dict[str, object]:
        """The event record's fields beside its sentence."""
        out: dict[str, object] = {"channel": self.channel}
        if self.notice is not None:
            out["notice"] = self.notice.value
        return out


class StanceControl:
    def __init__(
        self,
        quads: list[ControlledQuad],
        strategy: Strategy,
        settings: StanceSettings | None = None,
    ) -> None:
        if not quads:
            raise ValueError("no quadriceps to control")
        self.quads = {q.channel: q for q in quads}
        self.strategy = strategy
        self.settings = settings or StanceSettings()
        self.sensors = sorted({k for q in quads for k in q.controller.sensors})
        self._events: list[StanceEvent] = []

    # ------------------------------------------------------------ readings
    def on_mwave(self, channel: int, t_s: float, ptp_mv: float, pulse_ma: float) -> None:
        """A gated M-wave of ``channel`` (host time ``t_s`` of its arrival)
        answering a pulse of ``pulse_ma``."""
        q = self.quads.get(channel)
        if q is None or "emg" not in q.controller.sensors or not math.isfinite(ptp_mv):
            return
        if q.active and q.ptp_fit is not None:
            if q._reference is None:
                q._reference = EmgReference(q.ptp_fit, self.settings.emg_reference_pulses)
            r = q.controller.model.recruitment.fraction(pulse_ma)
            cal = q._reference.add(ptp_mv, r)
            if cal is not None:
                q.controller.calibrate_emg(cal)
                self._events.append(
                    StanceEvent(
                        f"channel {channel}: EMG reference {cal.ptp_per_recruited_mv:.2f} mV per "
                        "recruited fraction from the first stance pulses",
                        channel,
                    )
                )
        q.last_reading_s = t_s  # the sensor is there, whatever its reading says
        present = q.controller.intensity.current_ma
        steady = abs(pulse_ma - present) <= self.settings.emg_steady_pct / 100 * max(present, 1.0)
        if not steady or q.ready_since_s is not None:
            return
        q._pending["ptp_mv"] = ptp_mv
        q._pending["ptp_current_ma"] = pulse_ma

    def on_knee(self, side: str, t_s: float, flexion_deg: float) -> None:
        for q in self.quads.values():
            wants = q.side == side and "knee_angle" in q.controller.sensors
            if wants and math.isfinite(flexion_deg):
                q._pending["knee_deg"] = flexion_deg
                q.last_reading_s = t_s

    def on_handles(self, t_s: float, left_n: float | None, right_n: float | None) -> None:
        """Both handles' loads: each quadriceps gets its side's and the
        other's (the controller reads the leg's share from their
        difference). Only both together are a reading: one handle without
        its cell's reading is no handle load at all, the dropout."""
        if left_n is None or right_n is None or not math.isfinite(left_n + right_n):
            return
        by_side = {"l": (left_n, right_n), "r": (right_n, left_n)}
        for q in self.quads.values():
            if "handle_load" in q.controller.sensors:
                q._pending["handle_n"], q._pending["other_handle_n"] = by_side[q.side]
                q.last_reading_s = t_s

    def on_insole(self, side: str, t_s: float, load_n: float) -> None:
        for q in self.quads.values():
            wants = q.side == side and "insole_load" in q.controller.sensors
            if wants and math.isfinite(load_n):
                q._pending["insole_n"] = load_n
                q.last_reading_s = t_s

    def on_force(self, channel: int, t_s: float, force_n: float) -> None:
        """A bench transducer (never a patient's sensor)."""
        q = self.quads.get(channel)
        if q is not None and "force" in q.controller.sensors and math.isfinite(force_n):
            q._pending["force_n"] = force_n
            q.last_reading_s = t_s

    def on_truth(self, channel: int, truth: Any) -> None:
        """A bench's truth (BenchTruth): to the quadriceps' truth sink, if
        it has one; it is no sensor reading (no dropout clock)."""
        q = self.quads.get(channel)
        if q is not None and q.truth_sink is not None:
            q.truth_sink(truth)

    # ---------------------------------------------------------------- tick
    def step(
        self,
        t_s: float,
        phase: Phase | None,
        currents_ma: Mapping[int, float],
        programme_ma: Mapping[int, float],
        output_ma: Mapping[int, float] | None = None,
        preload: str | None = None,
    ) -> dict[int, float]:
        """The currents to send: in STANCE the controller's for its
        channels, else the programme's (``currents_ma``). ``phase`` None:
        the host is not in charge (the device's fallback has the patient).
        ``output_ma``: what the muscles get now (the last command sent, or
        what the device reports after its fallback): a hand-over starts
        there, or at the demand if that is higher (default: the demand).
        ``preload``: the quadriceps (role) a pending swing will put the whole
        load on: it rises to what it must carry alone (support_by_role)
        at the controller's rise rate before the swing starts, faster than
        its force could follow once the leg is alone (measured, a knee gave
        0.35 s into a swing from the controller's 105 mA)."""
        out = dict(currents_ma)
        for ch, q in self.quads.items():
            demand = currents_ma.get(ch, 0.0)
            if phase is not Phase.STANCE:
                if q.active:
                    q.active = False
                q.controller.follow(t_s, demand)
                q._pending.clear()
                continue
            if not q.active:
                q.active = True
                # Never below the demand: the landing leg's quadriceps goes
                # back to the stance floor at once (its output was 0).
                present = demand if output_ma is None else max(output_ma.get(ch, 0.0), demand)
                q.controller.begin(t_s, present)
                # A grace of one dropout time for the first readings.
                q.last_reading_s = t_s if q.last_reading_s is None else max(q.last_reading_s, t_s)
                q.in_fallback = False
            level = programme_ma.get(ch, demand)
            if preload == q.role:
                out[ch] = self._preload(t_s, q, level)
            else:
                q.ready_since_s = None
                out[ch] = self._stance(t_s, q, level)
            self._relay_events(q)
        return out

    def _stance(self, t_s: float, q: ControlledQuad, programme_ma: float) -> float:
        s = self.settings
        frame = SensorFrame(
            force_n=q._pending.pop("force_n", None),
            knee_deg=q._pending.pop("knee_deg", None),
            ptp_mv=q._pending.pop("ptp_mv", None),
            ptp_current_ma=q._pending.pop("ptp_current_ma", None),
            handle_n=q._pending.pop("handle_n", None),
            other_handle_n=q._pending.pop("other_handle_n", None),
            insole_n=q._pending.pop("insole_n", None),
        )
        stale = (
            self.strategy in CLOSED_LOOP
            and bool(q.controller.sensors)
            and q.last_reading_s is not None
            and t_s - q.last_reading_s > s.dropout_s
        )
        ctrl = q.controller
        if stale:
            if not q.in_fallback:
                q.in_fallback = True
                self._events.append(
                    StanceEvent(
                        f"channel {q.channel}: no {'/'.join(sorted(q.controller.sensors))} "
                        f"reading for {s.dropout_s:g} s: back to the programme's "
                        f"{programme_ma:g} mA",
                        q.channel,
                    )
                )
            now = ctrl.intensity.current_ma
            last = ctrl.intensity.last_update_s
            dt = 0.0 if last is None else max(0.0, t_s - last)
            step = s.fallback_rate_ma_per_s * dt
            level = min(max(programme_ma, now - step), now + step)
            ctrl.follow(t_s, level)
            return ctrl.intensity.current_ma
        if q.in_fallback:
            q.in_fallback = False
            ctrl.begin(t_s, ctrl.intensity.current_ma)
            self._events.append(
                StanceEvent(
                    f"channel {q.channel}: readings back: the controller resumes", q.channel
                )
            )
        q.last_output = ctrl.step(t_s, frame)
        return q.last_output.current_ma

    def _preload(self, t_s: float, q: ControlledQuad, programme_ma: float) -> float:
        """Up to the single-stance level (at least the programme's), at the
        controller's rise rate; ``ready_since_s`` once there."""
        c = q.controller.intensity
        goal = max(c.current_for_force(2.0 * q.controller.target_n), programme_ma)
        goal = min(goal, c.ceiling_ma)
        last = c.last_update_s
        dt = 0.0 if last is None else max(0.0, t_s - last)
        level = min(goal, c.current_ma + self.settings.preload_rise_ma_per_s * dt)
        q.controller.follow(t_s, max(level, c.current_ma))
        if c.current_ma >= goal - 0.5:
            q.ready_since_s = t_s if q.ready_since_s is None else q.ready_since_s
        else:
            q.ready_since_s = None
        return c.current_ma

    def ready_to_carry(self, t_s: float) -> set[str]:
        """Quadriceps at their single-stance level for FORCE_SETTLE_S (the
        force follows the current with the muscle's activation lag)."""
        return {
            q.role
            for q in self.quads.values()
            if q.ready_since_s is not None and t_s - q.ready_since_s >= FORCE_SETTLE_S
        }

    def applied(self, t_s: float, currents_ma: Mapping[int, float]) -> None:
        """What the supervisor let through: the controller continues from
        it, never from a level that did not go out."""
        for ch, q in self.quads.items():
            if q.active and ch in currents_ma:
                q.controller.intensity.current_ma = min(
                    max(currents_ma[ch], 0.0), q.controller.ceiling_ma
                )

    def _relay_events(self, q: ControlledQuad) -> None:
        notices = q.controller.notices
        for notice in notices[q._events_seen :]:
            self._events.append(
                StanceEvent(f"channel {q.channel}: {notice.text}", q.channel, notice.kind)
            )
        q._events_seen = len(notices)

    def drain(self) -> list[StanceEvent]:
        """The events since the last drain; a controller's notice with its
        channel and kind (what the record keeps beside the sentence)."""
        out, self._events = self._events, []
        return out

    def drain_events(self) -> list[str]:
        """The sentences of :meth:`drain`."""
        return [e.text for e in self.drain()]

    # ---------------------------------------------------------- clinician
    def adjust(self, role: str | None, sign: int) -> str | None:
        """The joystick on a controlled quadriceps while the controller
        stands it: one margin step. None: not this module's (the role is
        not controlled, or the programme has the channel now)."""
        q = next((q for q in self.quads.values() if q.role == role), None)
        if q is None or not q.active or q.in_fallback:
            return None
        s = self.settings
        old = q.controller.margin
        new = round(min(max(old + sign * s.margin_step, s.min_margin), s.max_margin), 3)
        if new == old:
            bound = "maximum" if sign > 0 else "minimum"
            return f"{role}: margin already at its {bound} of {100 * new:.0f} %"
        q.controller.set_margin(new)
        return (
            f"{role}: margin {100 * old:.0f} % -> {100 * new:.0f} % "
            f"(target {q.controller.nominal_target_n:.0f} N; the controller sets the current)"
        )

    def set_ceiling(self, channel: int, ceiling_ma: float) -> None:
        q = self.quads.get(channel)
        if q is not None:
            q.controller.intensity.ceiling_ma = ceiling_ma

    def support_by_role(self) -> dict[str, float]:
        """Per quadriceps the current its model says carries twice its
        target (the patient on one leg, a swing), at the ceiling at most."""
        out = {}
        for q in self.quads.values():
            if q.active:
                c = q.controller.intensity
                out[q.role] = c.current_for_force(2.0 * q.controller.target_n)
        return out

    def cannot_carry(self) -> dict[str, str]:
        """Quadriceps whose estimated capacity at the ceiling is below twice
        the holding force: on that leg alone the knee would give."""
        out = {}
        for q in self.quads.values():
            c = q.controller
            need = 2.0 * c.holding_n
            if q.active and not q.in_fallback and c.capacity_n() < need:
                out[q.role] = (
                    f"{q.role} could not carry you alone now (about {c.capacity_n():.0f} N "
                    f"at its ceiling for {need:.0f} N): stand on both legs, or sit down"
                )
        return out

    def levels_by_role(self, currents_ma: Mapping[int, float]) -> dict[str, float]:
        return {q.role: currents_ma.get(ch, 0.0) for ch, q in self.quads.items() if q.active}

    def status(self) -> dict[str, object]:
        """What the clinician sees per quadriceps (console, reports)."""
        per: dict[str, object] = {}
        for ch, q in self.quads.items():
            c = q.controller
            out = q.last_output
            left = None if out is None or not math.isfinite(out.seconds_left) else out.seconds_left
            band = c.forecast() if out is not None else None
            per[str(ch)] = {
                "role": q.role,
                "sensors": sorted(c.sensors),
                "active": q.active,
                "mode": (
                    "programme (sensors lost)"
                    if q.in_fallback
                    else (out.mode if out is not None and q.active else "programme")
                ),
                "target_n": round(c.target_n, 1),
                "capacity_n": round(c.capacity_n(), 1),
                "margin_pct": round(100 * c.margin, 1),
                "seconds_left": None if left is None else round(left, 1),
                # The forecast's band (control.standing_forecast): None = unbounded.
                "seconds_left_low": _finite(band.low_s if band is not None else None),
                "seconds_left_high": _finite(band.high_s if band is not None else None),
                "faults": list(out.faults) if out is not None else [],
            }
        return {"strategy": self.strategy, "channels": per}


def _finite(seconds: float | None) -> float | None:
    return None if seconds is None or not math.isfinite(seconds) else round(seconds, 1)
