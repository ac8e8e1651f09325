"""Intensity control of one muscle at the stimulation rate: open loop,
fatigue-model feed-forward, PI feedback, or both.

* **feed-forward**: the model's fatigue state φ̂ is propagated with the
  recruitment actually commanded; the current is the inverse of the
  recruitment curve for target / (F_max φ̂), re-planned every pulse, so a
  muscle that rests (the swing leg's quadriceps while stepping) is planned
  with its recovery.
* **feedback**: PI on the force error, expressed in recruited fraction (the
  recruitment curve's inverse linearises the tanh, so one gain works from
  threshold to saturation). Anti-windup: the integrator does not move further
  into a saturated side (ceiling, or zero), and is back-calculated to what the
  rate limit let through. Bumpless: switching mode, or the sensor returning,
  re-initialises the integrator so the command does not jump.
* **sensor loss**: no valid measurement for ``sensor_timeout_s`` → the
  feed-forward alone, reported once (``events``); when it returns, feedback
  resumes bumplessly.
* **unreachable target**: the command at the ceiling with the force short by
  more than ``unreachable_error_pct`` for ``unreachable_after_s`` raises the
  ``unreachable`` fault; before that, the model's time until the target is
  out of reach, or the standing time left (``seconds_left``: with a
  ``forecaster``, control.standing_forecast, the time until the force that
  holds the knee is), below ``warn_s`` raises ``sit_down_soon``: the
  patient must be told in time, never later than the target's own
  forecast would have told him.

Every output is also bounded by the ceiling and the rise rate here; the
safety supervisor checks it again before the link, and the device a third
time."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from control.controller_notices import ControllerNotice, NoticeKind
from control.muscle_model import MuscleModel
from control.standing_forecast import StandingForecast

Strategy = Literal[
    "open_loop_constant", "open_loop_max", "feedforward", "feedback", "feedforward_feedback"
]
STRATEGIES: tuple[Strategy, ...] = (
    "open_loop_constant",
    "open_loop_max",
    "feedforward",
    "feedback",
    "feedforward_feedback",
)


@dataclass(frozen=True)
class ControllerSettings:
    kp: float = 0.15  # recruited fraction per unit relative force error
    ki_per_s: float = 2.5
    max_rise_ma_per_s: float = 200.0
    max_fall_ma_per_s: float = 400.0
    open_loop_margin: float = 0.15  # open_loop_constant: start force = target x (1 + margin)
    sensor_timeout_s: float = 0.3
    unreachable_error_pct: float = 5.0
    unreachable_after_s: float = 1.0
    warn_s: float = 20.0
    warn_reserve: float = 0.15  # also warn when the ceiling gives < 15 % above the target
    # The reserve is judged on the measured force: not before the force has
    # had time to build after a take-over (activation, a filtered sensor).
    reserve_settle_s: float = 2.0


@dataclass
class ControlOutput:
    current_ma: float
    mode: str
    phi_hat: float
    saturated: bool
    faults: tuple[str, ...]
    seconds_left: float


@dataclass
class IntensityController:
    model: MuscleModel
    ceiling_ma: float
    strategy: Strategy
    settings: ControllerSettings = field(default_factory=ControllerSettings)
    notices: list[ControllerNotice] = field(default_factory=list)

    def __post_init__(self) -> None:
        # The model's fatigue state, propagated with what is commanded.
        self.fatigue = self.model.fatigue.state()
        # The state estimator's correction of the model's force capacity
        # (control.estimator.CapacityEstimator); 1 without one.
        self.capacity_gain = 1.0
        # A floor the caller may set for one tick (the standing controller
        # while a knee is unlocking: never let go then).
        self.hold_floor_ma = 0.0
        # A current the caller has found itself (the standing controller's
        # knee-lock anchor, control/knee_probe.py): replaces the strategy's
        # own for as long as it is set, through the same floor, rate limit
        # and ceiling; the PI is frozen meanwhile and re-initialised
        # bumplessly when it is cleared.
        self.override_ma: float | None = None
        # The sustained target the forecasts plan for, if the caller's target
        # carries transient boosts (the standing controller's knee catch).
        self.plan_target_n: float | None = None
        # The standing time left (control.standing_forecast), if the caller
        # says what the force that holds the knee is (``need_n``, the target
        # without its margin) and how far the capacity correction is to be
        # trusted for it (``forecast_gain``); without one, ``seconds_left``
        # is the target's own forecast.
        self.forecaster: StandingForecast | None = None
        self.need_n: float | None = None
        self.forecast_gain = 1.0
        self.integral = 0.0
        self._integrated = 0.0  # this period's integration step
        self.current_ma = 0.0
        self._t_last: float | None = None
        self._last_valid_s: float | None = None
        self._sensor_ok = False
        self._sensor_lost = False
        self._short_since: float | None = None
        self._constant_ma: float | None = None
        self.faults: set[str] = set()
        self._seconds_left = math.inf
        self._next_forecast_s = -math.inf
        self._settled_s = -math.inf

    @property
    def phi_hat(self) -> float:
        """The model's fatigue factor of the fibres recruited now."""
        return self.fatigue.effective_phi(self.model.recruitment.fraction(self.current_ma))

    @property
    def last_update_s(self) -> float | None:
        """When the controller last commanded or followed the muscle."""
        return self._t_last

    # ----------------------------------------------------------- helpers
    def _notice(self, t_s: float, kind: NoticeKind, **numbers: float) -> None:
        self.notices.append(ControllerNotice(round(t_s, 3), kind, **numbers))

    @property
    def events(self) -> list[tuple[float, str]]:
        """The notices as (time, sentence): what the clinician reads."""
        return [(n.t_s, n.text) for n in self.notices]

    def _fraction_for(self, target_n: float) -> float:
        fmax = self.model.recruitment.max_force_n * max(self.capacity_gain, 1e-6)
        return self.fatigue.recruitment_for(target_n / fmax)

    def current_for_force(self, force_n: float) -> float:
        """The current the model (with its correction) plans for
        ``force_n`` now; the ceiling if it cannot reach it."""
        fraction = self._fraction_for(force_n)
        if fraction >= self.model.recruitment.fraction(self.ceiling_ma):
            return self.ceiling_ma
        return self._current_for(fraction)

    def _current_for(self, fraction: float) -> float:
        if fraction <= 0:
            return 0.0
        return min(self.model.recruitment.current_for(fraction), self.ceiling_ma)

    @property
    def _uses_feedback(self) -> bool:
        return self.strategy in ("feedback", "feedforward_feedback")

    # -------------------------------------------------------------- tick
    def update(self, t_s: float, target_n: float, measured_n: float | None) -> ControlOutput:
        dt = 0.0 if self._t_last is None else max(0.0, t_s - self._t_last)
        self._t_last = t_s
        s = self.settings
        r_max = self.model.recruitment.fraction(self.ceiling_ma)
        valid = measured_n is not None and math.isfinite(measured_n)
        if valid:
            self._last_valid_s = t_s
        sensor_ok = self._last_valid_s is not None and t_s - self._last_valid_s <= (
            s.sensor_timeout_s
        )
        mode: str = self.strategy
        # Set by the feedback branch only: a period without a reading (the
        # sensor still within its timeout) integrates nothing, so the
        # back-calculation must not take back the last period's step again.
        self._integrated = 0.0
        if self.override_ma is not None:
            wanted = min(max(self.override_ma, 0.0), self.ceiling_ma)
            sensor_ok = False  # the PI starts afresh when the override ends
        elif self.strategy == "open_loop_max":
            wanted = self.ceiling_ma
        elif self.strategy == "open_loop_constant":
            if self._constant_ma is None:
                self._constant_ma = self._current_for(
                    target_n * (1 + s.open_loop_margin) / self.model.recruitment.max_force_n
                )
            wanted = self._constant_ma
        else:
            ff = self._fraction_for(target_n) if self.strategy != "feedback" else 0.0
            if self._uses_feedback and sensor_ok and measured_n is not None and valid:
                if not self._sensor_ok:
                    self._bumpless(target_n, ff)
                    if self._sensor_lost:
                        self._sensor_lost = False
                        self._notice(t_s, NoticeKind.SENSOR_BACK)
                error = (target_n - measured_n) / max(target_n, 1e-6)
                pushing_up = error > 0
                at_top = self.current_ma >= self.ceiling_ma - 1e-9
                at_bottom = self.current_ma <= 0.0
                if not ((at_top and pushing_up) or (at_bottom and not pushing_up)):
                    self._integrated = s.ki_per_s * error * dt
                    self.integral += self._integrated
                fraction = ff + self.integral + s.kp * error
            else:
                if self._uses_feedback and self._sensor_ok and not sensor_ok:
                    self._sensor_lost = True
                    self._notice(t_s, NoticeKind.SENSOR_LOST)
                if self._uses_feedback:
                    mode = "feedforward (sensor lost)" if self._sensor_lost else "feedforward"
                # The last correction is held (frozen integrator, no P term):
                # dropping it would be a bump of its whole size.
                fraction = self._fraction_for(target_n) + self.integral
                if self.strategy == "feedback":
                    fraction = self.model.recruitment.fraction(self.current_ma)  # hold
            wanted = self._current_for(min(fraction, r_max if r_max < 1 else 1.0))
            if fraction >= r_max:
                wanted = self.ceiling_ma
        self._sensor_ok = sensor_ok
        wanted = max(wanted, min(self.hold_floor_ma, self.ceiling_ma))
        new = self._rate_limited(wanted, dt)
        if self._uses_feedback and sensor_ok:
            self._back_calculate(new, wanted)
        self.current_ma = new
        recruited = self.model.recruitment.fraction(self.current_ma)
        self.fatigue.step(dt, recruited)
        if self.forecaster is not None:
            self.forecaster.observe(dt, recruited)
        plan = target_n if self.plan_target_n is None else self.plan_target_n
        # The measured reserve means something only while the target is the
        # sustained one (not during a transient boost of the command).
        steady = target_n <= plan * 1.02
        self._check_reachable(t_s, plan, measured_n if valid else None, steady)
        return ControlOutput(
            self.current_ma,
            mode,
            self.phi_hat,
            self.current_ma >= self.ceiling_ma - 1e-9,
            tuple(sorted(self.faults)),
            self._seconds_left,
        )

    def begin(self, t_s: float, target_n: float, current_ma: float | None = None) -> None:
        """Take over from the stand-up ramp at ``current_ma`` (default: what
        this strategy would command now), without a rate-limited start."""
        if current_ma is None:
            if self.strategy == "open_loop_max":
                current_ma = self.ceiling_ma
            else:
                margin = (
                    self.settings.open_loop_margin if self.strategy == "open_loop_constant" else 0
                )
                current_ma = self._current_for(
                    target_n * (1 + margin) / self.model.recruitment.max_force_n
                )
        self.current_ma = min(max(current_ma, 0.0), self.ceiling_ma)
        self._t_last = t_s
        self._settled_s = t_s + self.settings.reserve_settle_s

    def follow(self, t_s: float, current_ma: float) -> None:
        """Someone else commands this muscle now (the walker state machine's
        ramps, a swing): track its fatigue and recovery with what is actually
        sent, so taking over again is bumpless and planned with the true
        state."""
        dt = 0.0 if self._t_last is None else max(0.0, t_s - self._t_last)
        recruited = self.model.recruitment.fraction(self.current_ma)
        self.fatigue.step(dt, recruited)
        if self.forecaster is not None:
            self.forecaster.observe(dt, recruited)
        self.current_ma = min(max(current_ma, 0.0), self.ceiling_ma)
        self._t_last = t_s
        self._sensor_ok = False  # re-initialise the integrator on the next valid sample

    def _rate_limited(self, wanted: float, dt: float) -> float:
        s = self.settings
        if dt == 0.0:
            return min(max(self.current_ma, 0.0), self.ceiling_ma)
        lo = self.current_ma - s.max_fall_ma_per_s * dt
        hi = self.current_ma + s.max_rise_ma_per_s * dt
        return min(max(wanted, lo, 0.0), hi, self.ceiling_ma)

    def _bumpless(self, target_n: float, ff: float) -> None:
        """Integrator set so that feedback starts from the present command."""
        present = self.model.recruitment.fraction(self.current_ma)
        self.integral = present - ff

    def _back_calculate(self, applied_ma: float, wanted_ma: float) -> None:
        """Conditional integration: when the rate limit or the ceiling clipped
        the command, this period's integration in the clipped direction is
        taken back (up to what was clipped), so the integrator does not wind
        up while the output cannot follow. Only this period's own step: the
        rest of a clipped command is the feed-forward's or the P term's (a
        target that jumped for a period or two: a knee catch, a noisy knee
        reading). Absorbed into the integrator, it would outlive its cause as
        a correction of the opposite sign and hold the current low after the
        target came back (found in review: a 0.05 s target spike, then a
        force reading gated out as implausible, left a standing quadriceps
        at 0 mA until the knee gave)."""
        if applied_ma == wanted_ma:
            return
        curve = self.model.recruitment
        clipped = curve.fraction(wanted_ma) - curve.fraction(applied_ma)
        step = self._integrated
        if clipped > 0 and step > 0:
            self.integral -= min(step, clipped)
        elif clipped < 0 and step < 0:
            self.integral -= max(step, clipped)

    def _check_reachable(
        self, t_s: float, target_n: float, measured_n: float | None, steady: bool = True
    ) -> None:
        s = self.settings
        if t_s >= self._next_forecast_s:
            self._next_forecast_s = t_s + 1.0  # a forecast a second is plenty
            target_left = self.model.seconds_left(
                self.fatigue, target_n / max(self.capacity_gain, 1e-6), self.ceiling_ma
            )
            self._seconds_left = target_left
            if self.forecaster is not None and self.need_n is not None:
                self._seconds_left = self.forecaster.forecast(
                    self.model,
                    self.fatigue,
                    self.need_n,
                    target_n,
                    self.ceiling_ma,
                    self.forecast_gain,
                ).seconds_left
            soon = min(target_left, self._seconds_left) <= s.warn_s
            if soon and "sit_down_soon" not in self.faults:
                self.faults.add("sit_down_soon")
                self._notice(t_s, NoticeKind.SIT_DOWN_SOON, seconds_left=self._seconds_left)
        # The forecast trusts the model; the measured reserve does not: the
        # force now, scaled by how much more the ceiling recruits.
        curve = self.model.recruitment
        tracking = measured_n is not None and abs(measured_n - target_n) < 0.1 * target_n
        settled = t_s >= self._settled_s and steady
        if measured_n is not None and tracking and settled and "sit_down_soon" not in self.faults:
            r_now = curve.fraction(self.current_ma)
            if r_now > 0.05:
                reserve_n = measured_n * curve.fraction(self.ceiling_ma) / r_now
                if reserve_n < target_n * (1 + s.warn_reserve):
                    self.faults.add("sit_down_soon")
                    self._notice(
                        t_s, NoticeKind.RESERVE_LOW, reserve_n=reserve_n, target_n=target_n
                    )
        short = (
            measured_n is not None
            and self.current_ma >= self.ceiling_ma - 1e-9
            and measured_n < target_n * (1 - s.unreachable_error_pct / 100)
        )
        if not short:
            self._short_since = None
            return
        if self._short_since is None:
            self._short_since = t_s
        if t_s - self._short_since >= s.unreachable_after_s and "unreachable" not in self.faults:
            self.faults.add("unreachable")
            self._notice(t_s, NoticeKind.UNREACHABLE)
