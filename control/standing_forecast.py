"""The forecast of "standing time left at this load" for one quadriceps
(issue 26): how long the ceiling can still give the force that holds the
knee, read from what the host has on wearable sensors: the calibrated model,
its fatigue state propagated with the current actually sent, the holding
force the set-up measured or assumed, the handle loads' correction of it.

Why not the old forecast (``MuscleModel.seconds_left`` of the target): it
answered "how long does the target *with its margin* stay reachable", and the
margin (30 % on the wearable scenarios) is exactly the force the patient
stands on after the target is lost. Measured on the wearable headline
population (docs/controllers.md, "The forecast of standing time left"): 30 s
before the knee gave, that forecast was 0 s in 25 of 29 stands.

What is forecast here: the muscle driven as the controller will drive it
(the recruitment the target needs, up to the ceiling's), until the force at
the ceiling falls below the *need* (the target without its margin). The
model's capacity correction is used only when it is two-sided (a force
transducer); the M-wave enters the controller as an upper bound of the
force (control.standing: ``emg_upper_bound``), so its correction only ever
lowers the capacity, and a forecast built on it ran out at once (in one
patient the correction fell to 0.3 while the true force stayed 1.6 × the
need). The band: the same forecast with the fatigue law's time constant and
floor ±``spread`` (the model's per-parameter mismatch the evaluation draws,
±20 %).

When the model itself says the need is already out of reach and the patient
still stands, the model's fatigue runs ahead of the muscle (measured: 12 of
29 headline stands, for up to 200 s). Standing is then the evidence: the
forecast keeps the same law at slower fatigue rates (the time constant ×
κ, κ on a log grid from 0.7 to 12), each propagated with the recruitment
actually sent; a κ whose muscle could no longer give the need is ruled out
by the patient still standing, and the forecast is that of the lower
quartile of the κ still standing (the band: the lowest and the median).
The quartile was chosen on the wearable headline population (the only
population this was measured on: docs/controllers.md says so)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from control.muscle_model import FatigueState, MuscleModel, WholeMuscleFatigue


@dataclass(frozen=True)
class ForecastSettings:
    step_s: float = 2.0  # the crossing is interpolated inside a step
    # Beyond ``fine_s`` ahead the grain is coarser: a forecast minutes away
    # does not need 2 s, and the evaluation asks twice a second per stand.
    fine_s: float = 60.0
    coarse_step_s: float = 10.0
    horizon_s: float = 600.0  # beyond it: inf
    spread: float = 0.2  # the band: the fatigue law's tau and floor x (1 -/+ spread)
    # The slower fatigue rates standing is evidence for (module docstring).
    kappa_min: float = 0.7
    kappa_max: float = 12.0
    kappa_points: int = 20
    quantile: float = 0.25


@dataclass(frozen=True)
class Forecast:
    """Standing time left (s) and its band; inf: beyond the horizon."""

    seconds_left: float
    low_s: float
    high_s: float


def seconds_to_need(
    model: MuscleModel,
    state: FatigueState,
    need_n: float,
    plan_n: float,
    ceiling_ma: float,
    gain: float = 1.0,
    settings: ForecastSettings = ForecastSettings(),
) -> float:
    """Seconds until the force at the ceiling falls below ``need_n``, with
    the muscle driven at the recruitment ``plan_n`` needs (the controller's
    target) up to the ceiling's; ``state`` is not changed."""
    curve = model.recruitment
    fmax = curve.max_force_n * max(gain, 1e-6)
    r_max = curve.fraction(ceiling_ma)
    s = state.copy()
    need = need_n / fmax
    plan = max(plan_n, need_n) / fmax
    surplus = s.force_fraction(r_max) - need
    if surplus <= 0:
        return 0.0
    t = 0.0
    while t < settings.horizon_s:
        wanted = s.recruitment_for(plan)
        if wanted >= r_max and isinstance(s, WholeMuscleFatigue):
            # At the ceiling from here on (the need only grows as φ falls):
            # the whole-muscle law has a closed form there.
            return t + seconds_at_ceiling(s, r_max, need)
        dt = settings.step_s if t < settings.fine_s else settings.coarse_step_s
        s.step(dt, min(wanted, r_max))
        after = s.force_fraction(r_max) - need
        if after <= 0:
            return t + dt * surplus / (surplus - after)
        surplus = after
        t += dt
    return math.inf


def forecast(
    model: MuscleModel,
    state: FatigueState,
    need_n: float,
    plan_n: float,
    ceiling_ma: float,
    gain: float = 1.0,
    settings: ForecastSettings = ForecastSettings(),
) -> Forecast:
    """The forecast and its band (a faster and a slower fatigue law)."""
    mid = seconds_to_need(model, state, need_n, plan_n, ceiling_ma, gain, settings)
    ends = []
    for k in (1.0 - settings.spread, 1.0 + settings.spread):
        law = replace(
            model.fatigue,
            tau_fatigue_s=model.fatigue.tau_fatigue_s * k,
            floor=min(0.95, model.fatigue.floor * k),
        )
        other = state.with_law(law)
        ends.append(
            seconds_to_need(
                replace(model, fatigue=law), other, need_n, plan_n, ceiling_ma, gain, settings
            )
        )
    return Forecast(mid, min([*ends, mid]), max([*ends, mid]))


def seconds_at_ceiling(state: WholeMuscleFatigue, r_max: float, need_fraction: float) -> float:
    """Closed form for the whole-muscle law driven at ``r_max``: seconds
    until ``r_max`` · φ falls to ``need_fraction``; inf if it never does."""
    law = state.law
    a = r_max / law.tau_fatigue_s + (1 - r_max) / law.tau_recovery_s
    settle = (r_max * law.floor / law.tau_fatigue_s + (1 - r_max) / law.tau_recovery_s) / a
    phi_need = need_fraction / max(r_max, 1e-9)
    if state.phi <= phi_need:
        return 0.0
    if settle >= phi_need:
        return math.inf
    return math.log((state.phi - settle) / (phi_need - settle)) / a


class StandingForecast:
    """One quadriceps' forecast, fed the recruitment sent every period
    (``observe``) and asked once a second (``forecast``)."""

    def __init__(self, model: MuscleModel, settings: ForecastSettings | None = None) -> None:
        self.settings = s = settings or ForecastSettings()
        n = max(s.kappa_points, 2)
        ratio = math.log(s.kappa_max / s.kappa_min)
        self.kappas = tuple(s.kappa_min * math.exp(ratio * j / (n - 1)) for j in range(n))
        law = model.fatigue
        self._slower = [
            WholeMuscleFatigue(replace(law, tau_fatigue_s=law.tau_fatigue_s * k, pools=1))
            for k in self.kappas
        ]
        self._charge = 0.0  # recruitment x s since the last forecast
        self._span_s = 0.0
        self._last: Forecast | None = None
        # The own forecast's band is computed when asked (the console), not
        # every second (the evaluation never asks): its inputs are kept.
        self._band_of: tuple[MuscleModel, FatigueState, float, float, float, float] | None = None

    @property
    def last(self) -> Forecast | None:
        """The last forecast with its band."""
        if self._band_of is not None:
            self._last = forecast(*self._band_of, settings=self.settings)
            self._band_of = None
        return self._last

    def observe(self, dt_s: float, recruited: float) -> None:
        """The recruitment sent over the last ``dt_s``."""
        self._charge += recruited * dt_s
        self._span_s += dt_s

    def forecast(
        self,
        model: MuscleModel,
        state: FatigueState,
        need_n: float,
        plan_n: float,
        ceiling_ma: float,
        gain: float = 1.0,
    ) -> Forecast:
        """The forecast now (its band: ``last``): the controller's own model
        and ``state`` first;
        if those say the need is already lost, the slower rates that
        standing has not ruled out."""
        if self._span_s > 0:
            mean = self._charge / self._span_s
            for st in self._slower:
                st.step(self._span_s, mean)
        self._charge, self._span_s = 0.0, 0.0
        mid = seconds_to_need(model, state, need_n, plan_n, ceiling_ma, gain, self.settings)
        if mid > 0:
            self._band_of = (model, state.copy(), need_n, plan_n, ceiling_ma, gain)
            self._last = Forecast(mid, mid, mid)
            return self._last
        self._band_of = None
        curve = model.recruitment
        r_max = curve.fraction(ceiling_ma)
        need = need_n / (curve.max_force_n * max(gain, 1e-6))
        left = sorted(
            x for x in (seconds_at_ceiling(st, r_max, need) for st in self._slower) if x > 0
        )
        if not left:
            self._last = Forecast(0.0, 0.0, 0.0)
            return self._last
        pick = left[min(len(left) - 1, int(self.settings.quantile * len(left)))]
        self._last = Forecast(pick, left[0], left[len(left) // 2])
        return self._last
