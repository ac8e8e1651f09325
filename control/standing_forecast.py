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
κ, κ on a log grid from 0.7 to 20), each propagated with the recruitment
actually sent; a κ whose muscle could no longer give the need is ruled out
by the patient still standing. The κ still in are weighted by a prior over
κ, log-normal, fitted on the training population (wearable-train.yaml,
seed 1000: the hindsight κ of each stand, the one whose forecast 30 s
before the end was the 30 s left; bench/forecast_training.py), and the
forecast is the posterior's median (the band: its 10th and 90th
percentiles). Until stop 32 the answer was the lower quartile of a flat
log grid 0.7-12, chosen on 20 headline patients of an evaluation
population; nothing here is chosen on one now."""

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
    # The model's own forecast runs its fatigue law's time constant x
    # ``model_kappa``. 1: the calibrated law as it is. On the training
    # population 1.1 measured 31.0 % against 33.8 % (median error,
    # bench/forecast_training.py), but it forecasts a muscle that is the
    # model 10 % long; not taken (docs/controllers.md).
    model_kappa: float = 1.0
    # The slower fatigue rates standing is evidence for (module docstring):
    # a log grid of kappa, weighted by a log-normal prior over kappa.
    kappa_min: float = 0.7
    kappa_max: float = 20.0
    kappa_points: int = 30
    # The prior over kappa: log-normal, mean and SD of ln kappa (SD inf: flat
    # on the log grid, as at stop 32), fitted on the training population to
    # the hindsight ratio of its 75 stands that ended (bench/forecast_training.py:
    # the kappa whose forecast 30 s before the end was 30 s; median 1.7).
    prior_ln_mean: float = 0.51
    prior_ln_sd: float = 0.70
    quantile: float = 0.5  # the answer: the posterior's median (chosen on training)
    band: tuple[float, float] | None = (0.1, 0.9)  # the band's quantiles; None: lowest and median


@dataclass(frozen=True)
class Forecast:
    """Standing time left (s) and its band; inf: beyond the horizon."""

    seconds_left: float
    low_s: float
    high_s: float
    # What answered: "model" (the controller's own law), "survival" (the
    # slower rates standing has not ruled out), "lost" (none is left).
    source: str = "model"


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
        self.prior = tuple(prior_weight(k, s) for k in self.kappas)
        law = model.fatigue
        self._slower = [
            WholeMuscleFatigue(replace(law, tau_fatigue_s=law.tau_fatigue_s * k, pools=1))
            for k in self.kappas
        ]
        # The model's own answer at its fitted rate: its own state, propagated
        # with what is sent (the controller's state runs the calibrated rate).
        self._own_law = replace(law, tau_fatigue_s=law.tau_fatigue_s * s.model_kappa)
        self._own: FatigueState | None = (
            None if s.model_kappa == 1.0 else WholeMuscleFatigue(replace(self._own_law, pools=1))
        )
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
            mid = self._last
            band = forecast(*self._band_of, settings=self.settings)
            if mid is not None:
                band = Forecast(
                    mid.seconds_left,
                    min(band.low_s, mid.seconds_left),
                    max(band.high_s, mid.seconds_left),
                    mid.source,
                )
            self._last = band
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
        and ``state`` first (at its fitted rate);
        if those say the need is already lost, the slower rates that
        standing has not ruled out, weighted by the prior."""
        if self._span_s > 0:
            mean = self._charge / self._span_s
            for st in self._slower:
                st.step(self._span_s, mean)
            if self._own is not None:
                self._own.step(self._span_s, mean)
        self._charge, self._span_s = 0.0, 0.0
        curve = model.recruitment
        r_max = curve.fraction(ceiling_ma)
        need = need_n / (curve.max_force_n * max(gain, 1e-6))
        if state.force_fraction(r_max) > need:
            own_model, own = model, state
            if self._own is not None:
                own_model, own = replace(model, fatigue=self._own_law), self._own
            mid = seconds_to_need(own_model, own, need_n, plan_n, ceiling_ma, gain, self.settings)
            self._band_of = (own_model, own.copy(), need_n, plan_n, ceiling_ma, gain)
            self._last = Forecast(mid, mid, mid, "model")
            return self._last
        self._band_of = None
        left = [seconds_at_ceiling(st, r_max, need) for st in self._slower]
        alive = [(x, w) for x, w in zip(left, self.prior, strict=True) if x > 0 and w > 0]
        if not alive:
            self._last = Forecast(0.0, 0.0, 0.0, "lost")
            return self._last
        s = self.settings
        pick = weighted_quantile(alive, s.quantile)
        if s.band is None:
            low, high = alive[0][0], weighted_quantile(alive, 0.5)
        else:
            low, high = (weighted_quantile(alive, q) for q in s.band)
        self._last = Forecast(pick, min(low, pick), max(high, pick), "survival")
        return self._last


def prior_weight(kappa: float, settings: ForecastSettings) -> float:
    """The prior's weight of a grid point (the grid is even in ln kappa)."""
    if not math.isfinite(settings.prior_ln_sd):
        return 1.0
    z = (math.log(kappa) - settings.prior_ln_mean) / settings.prior_ln_sd
    return math.exp(-0.5 * z * z)


def weighted_quantile(values: list[tuple[float, float]], q: float) -> float:
    """The ``q`` quantile of (value, weight) pairs sorted by value (the
    forecasts of the kappa grid rise with kappa): the first value whose
    cumulative weight exceeds ``q`` of the whole (on equal weights, the
    stop-32 forecast's ``sorted[int(q * n)]``)."""
    total = sum(w for _x, w in values)
    run = 0.0
    for x, w in values:
        run += w
        if run > q * total:
            return x
    return values[-1][0]
