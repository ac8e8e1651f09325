"""The controller's model of one stimulated muscle: what a calibration fits
and what the feed-forward inverts.

    force = max_force_n · r(I) · φ

* r(I): recruitment, the seed's eq 2.1 in normalised form —
  r = (tanh(s (I − m)) − tanh(s (I_th − m))) / (1 − tanh(s (I_th − m))) above
  the threshold I_th, 0 below (at the channel's own pulse width);
* φ ∈ [floor, 1]: the fatigue state. While stimulated it falls towards
  ``floor`` at a rate proportional to recruitment (the seed's chapter 3: the
  metabolic load is carried by the recruited fibres, so over-stimulation
  fatigues faster); unstimulated fibres recover towards 1:

      dφ/dt = −r (φ − floor) / τ_fatigue + (1 − r)(1 − φ) / τ_recovery

This is deliberately simpler than either plant (Giat/Mizrahi's metabolites,
Ding's force-dependent A, R0, τ1): the controller must work with a model that
is wrong in its details; feedback corrects what it misses.

``pools`` > 1 (issue 26): the same law per motor-unit pool, the muscle cut
into equal slices of recruitment, lowest threshold first (surface
stimulation recruits the same fibres at the same current, larger axons
nearest the electrode first). A recruited pool fatigues at the full rate
whatever the total recruitment, an unrecruited one recovers: at half
recruitment the active half tires as fast as at full, and raising the
current brings in rested fibres. The whole-muscle law above is the
one-pool case; it underestimates fatigue at partial recruitment (measured
on the giat bench muscle: at 105 mA, 47 % recruited, the force fell 26 %
from 10 s to 30 s where the one-pool law predicts 19 %; the pooled law
32 %)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Protocol


@dataclass(frozen=True)
class RecruitmentCurve:
    threshold_ma: float
    slope_per_ma: float
    midpoint_ma: float
    max_force_n: float

    @cached_property
    def _base_value(self) -> float:
        # Every tick inverts or evaluates the curve a few times per channel.
        return math.tanh(self.slope_per_ma * (self.threshold_ma - self.midpoint_ma))

    def _base(self) -> float:
        return self._base_value

    def fraction(self, current_ma: float) -> float:
        if current_ma <= self.threshold_ma:
            return 0.0
        base = self._base()
        r = (math.tanh(self.slope_per_ma * (current_ma - self.midpoint_ma)) - base) / (1 - base)
        return min(max(r, 0.0), 1.0)

    def current_for(self, fraction: float) -> float:
        """The smallest current recruiting ``fraction`` (inverse of eq 2.1);
        fractions at or above 1 map to +inf (no current reaches them)."""
        if fraction <= 0.0:
            return 0.0
        if fraction >= 1.0:
            return math.inf
        base = self._base()
        y = fraction * (1 - base) + base
        return self.midpoint_ma + math.atanh(y) / self.slope_per_ma

    def force_n(self, current_ma: float, phi: float = 1.0) -> float:
        return self.max_force_n * self.fraction(current_ma) * phi


@dataclass(frozen=True)
class FatigueModel:
    tau_fatigue_s: float  # at full recruitment
    floor: float
    tau_recovery_s: float
    pools: int = 1  # 1: the whole-muscle law; more: per motor-unit pool

    def step(self, phi: float, dt_s: float, recruited: float) -> float:
        """Exact over dt for a constant recruitment (a linear ODE in φ)."""
        a = recruited / self.tau_fatigue_s + (1 - recruited) / self.tau_recovery_s
        target = (
            recruited * self.floor / self.tau_fatigue_s + (1 - recruited) / self.tau_recovery_s
        ) / a
        return target + (phi - target) * math.exp(-a * dt_s)

    def state(self) -> FatigueState:
        """A fresh muscle's state under this law."""
        return PooledFatigue(self) if self.pools > 1 else WholeMuscleFatigue(self)


class FatigueState(Protocol):
    """Where the muscle's fibres are in fatigue: what the feed-forward
    plans with. Force = max_force_n · force_fraction(r)."""

    def step(self, dt_s: float, recruited: float) -> None: ...
    def force_fraction(self, recruited: float) -> float: ...
    def recruitment_for(self, force_fraction: float) -> float:
        """The recruitment giving ``force_fraction`` now; above 1 when even
        full recruitment does not."""
        ...

    def effective_phi(self, recruited: float) -> float:
        """The mean fatigue factor of the fibres ``recruited`` recruits."""
        ...

    def copy(self) -> FatigueState: ...
    def with_law(self, law: FatigueModel) -> FatigueState:
        """A copy whose fibres are where these are, stepping with ``law``."""
        ...


@dataclass
class WholeMuscleFatigue:
    law: FatigueModel
    phi: float = 1.0

    def step(self, dt_s: float, recruited: float) -> None:
        self.phi = self.law.step(self.phi, dt_s, recruited)

    def force_fraction(self, recruited: float) -> float:
        return recruited * self.phi

    def recruitment_for(self, force_fraction: float) -> float:
        return force_fraction / max(self.phi, 1e-6)

    def effective_phi(self, recruited: float) -> float:
        return self.phi

    def copy(self) -> WholeMuscleFatigue:
        return WholeMuscleFatigue(self.law, self.phi)

    def with_law(self, law: FatigueModel) -> WholeMuscleFatigue:
        return WholeMuscleFatigue(law, self.phi)


@dataclass
class PooledFatigue:
    law: FatigueModel
    phi: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.phi:
            self.phi = [1.0] * self.law.pools

    def _share(self, recruited: float, i: int) -> float:
        return min(max(recruited * len(self.phi) - i, 0.0), 1.0)

    def step(self, dt_s: float, recruited: float) -> None:
        law, phi = self.law, self.phi
        active = min(max(recruited, 0.0), 1.0) * len(phi)
        full = int(active)
        # Recruited pools share one exact step, resting ones another: two
        # exponentials per tick, not one per pool.
        tired = law.step(1.0, dt_s, 1.0), law.step(0.0, dt_s, 1.0)
        rested = law.step(1.0, dt_s, 0.0), law.step(0.0, dt_s, 0.0)
        for i in range(len(phi)):
            if i < full:
                hi, lo = tired
            elif i > full or active == full:
                hi, lo = rested
            else:
                phi[i] = law.step(phi[i], dt_s, active - full)
                continue
            phi[i] = lo + (hi - lo) * phi[i]  # the step is affine in φ

    def force_fraction(self, recruited: float) -> float:
        n = len(self.phi)
        return sum(self._share(recruited, i) * p for i, p in enumerate(self.phi)) / n

    def recruitment_for(self, force_fraction: float) -> float:
        n = len(self.phi)
        total = 0.0
        for i, p in enumerate(self.phi):
            slice_n = p / n
            if total + slice_n >= force_fraction:
                return (i + (force_fraction - total) / max(p, 1e-9)) / n
            total += slice_n
        return 1.0 + (force_fraction - total)

    def effective_phi(self, recruited: float) -> float:
        if recruited <= 1e-9:
            return self.phi[0]
        return self.force_fraction(recruited) / min(recruited, 1.0)

    def copy(self) -> PooledFatigue:
        return PooledFatigue(self.law, list(self.phi))

    def with_law(self, law: FatigueModel) -> PooledFatigue:
        return PooledFatigue(law, list(self.phi))


@dataclass(frozen=True)
class MuscleModel:
    recruitment: RecruitmentCurve
    fatigue: FatigueModel

    def scaled(self, factor: float) -> MuscleModel:
        """Every parameter off by the same factor (the evaluation's ±20 %
        model mismatch); the threshold keeps below the midpoint."""
        r, f = self.recruitment, self.fatigue
        return MuscleModel(
            replace(
                r,
                threshold_ma=r.threshold_ma * factor,
                slope_per_ma=r.slope_per_ma / factor,
                midpoint_ma=r.midpoint_ma * factor,
                max_force_n=r.max_force_n * factor,
            ),
            replace(
                f,
                tau_fatigue_s=f.tau_fatigue_s * factor,
                floor=min(0.95, f.floor * factor),
                tau_recovery_s=f.tau_recovery_s * factor,
            ),
        )

    def seconds_left(
        self,
        phi: float | FatigueState,
        target_n: float,
        ceiling_ma: float,
        horizon_s: float = 600.0,
    ) -> float:
        """How long the target stays reachable at or below the ceiling if the
        muscle is driven at just the recruitment the target needs (the
        feed-forward's own plan), from fatigue state ``phi`` (a whole-muscle
        φ, or a state, which is not changed); inf beyond the horizon."""
        state = (
            WholeMuscleFatigue(self.fatigue, phi) if isinstance(phi, (int, float)) else phi.copy()
        )
        r_max = self.recruitment.fraction(ceiling_ma)
        # 5 s steps: each is exact for its recruitment, and a warning 20 s
        # ahead does not need a finer grain (120 steps at most: ~30 us).
        t, dt = 0.0, 5.0
        while t < horizon_s:
            need = state.recruitment_for(target_n / self.recruitment.max_force_n)
            if need > r_max:
                return t
            state.step(dt, min(need, 1.0))
            t += dt
        return math.inf
