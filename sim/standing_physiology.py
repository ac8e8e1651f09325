"""What a standing patient does besides holding still (issue 26, item 4),
for the standing rig (sim.bench_muscle.StandingRig), and through it the
virtual device's standing model (sim.standing_device):

* **posture** (Kralj et al. 1986, "Posture switching for prolonging FES
  standing"): the centre of mass's offset behind the knee is a state. Now
  and then the patient hangs forward into the C-posture (hips forward,
  trunk back: the centre of mass in front of the knees), where a knee on its
  hyperextension stop is locked by the body's own weight and needs no
  quadriceps force; after a while he leans back, and the centre of mass is
  behind the knees again. Each lean takes ``posture_switch_s``.
* **arms**: when a knee gives, the patient pushes down on the walker. The
  walker's share of the weight rises with the knee's flexion and flexion
  velocity as the arms saw them ``arm_delay_ms`` ago (a visual-vestibular
  reaction, 150-250 ms), builds up with the arm muscles' time constant and
  stops at the arms' strength (``arm_max_share`` of body weight).
* **load ramps**: a weight shift the scenario gives as a step reaches the
  legs over 0.3-1 s (a ramp whose length is drawn per change).
* **spasms**: involuntary extension spasms of one quadriceps (spinal cord
  injury spasticity), a Poisson process per leg, 0.5-3 s, a half-sine of
  extra knee-extension force.

Every draw comes from the rig's seed, so every strategy meets the same
patient; the rates and strengths are the leg's defaults (configs/plant/leg.yaml)
times the patient's factors (sim.population)."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sim.plant.leg import LegParams
from sim.population import STANDING_TRAITS

# Factors a patient brings, one per standing trait; 1 = the leg's default.
FACTORS = STANDING_TRAITS
# A lean into the C-posture starts only with both knees this close to the stop:
# a patient cannot hang on a knee that is not straight.
LOCKED_DEG = 1.0


@dataclass(frozen=True)
class StandingTraits:
    """One patient's standing behaviour, in physical units."""

    c_posture_rate_per_s: float
    c_posture_hold_s: float
    c_posture_offset_deg: float
    posture_switch_s: float
    arm_max_share: float
    arm_delay_s: float
    arm_deadband_deg: float
    arm_full_deg: float
    arm_per_deg_s: float
    arm_tau_s: float
    arm_endurance_s: float
    arm_recovery_s: float
    load_ramp_s: tuple[float, float]
    spasm_rate_per_s: float
    spasm_duration_s: tuple[float, float]
    spasm_force_n: float

    @classmethod
    def of(cls, leg: LegParams, factors: Mapping[str, float] | None = None) -> StandingTraits:
        f = dict.fromkeys(FACTORS, 1.0) | dict(factors or {})
        unknown = sorted(set(f) - set(FACTORS))
        if unknown:
            raise ValueError(f"standing traits: unknown factor(s) {unknown}")
        return cls(
            c_posture_rate_per_s=leg.c_posture_per_min * f["c_posture_rate"] / 60.0,
            c_posture_hold_s=leg.c_posture_hold_s * f["c_posture_hold"],
            c_posture_offset_deg=leg.c_posture_offset_deg,
            posture_switch_s=leg.posture_switch_s,
            arm_max_share=min(leg.arm_max_share * f["arm_strength"], 0.95),
            arm_delay_s=leg.arm_delay_ms * f["arm_delay"] / 1000.0,
            arm_deadband_deg=leg.arm_deadband_deg,
            arm_full_deg=leg.arm_full_deg,
            arm_per_deg_s=leg.arm_per_deg_s,
            arm_tau_s=leg.arm_tau_s,
            arm_endurance_s=leg.arm_endurance_s,
            arm_recovery_s=leg.arm_recovery_s,
            load_ramp_s=(leg.load_ramp_min_s, leg.load_ramp_max_s),
            spasm_rate_per_s=leg.spasms_per_min * f["spasm_rate"] / 60.0,
            spasm_duration_s=(leg.spasm_min_s, leg.spasm_max_s),
            spasm_force_n=leg.spasm_force_n * f["spasm_force"],
        )


class Ramp:
    """A value that goes to each new target linearly over a drawn time."""

    def __init__(self, value: float, span_s: tuple[float, float], rng: np.random.Generator) -> None:
        self.value = self.start = self.target = value
        self.span_s = span_s
        self.rng = rng
        self.t0 = 0.0
        self.length_s = 0.0

    def at(self, t_s: float, target: float) -> float:
        if target != self.target:
            self.start, self.target, self.t0 = self.value, target, t_s
            lo, hi = self.span_s
            self.length_s = float(self.rng.uniform(lo, hi)) if hi > 0 else 0.0
        if self.length_s <= 0.0 or t_s >= self.t0 + self.length_s:
            self.value = self.target
        else:
            w = (t_s - self.t0) / self.length_s
            self.value = self.start + w * (self.target - self.start)
        return self.value


class Posture:
    """The C-posture switch: ``blend`` 0 upright (the scheduled lean), 1
    hanging in the C-posture (centre of mass ``c_posture_offset_deg`` in
    front of the knee), moving between them over ``posture_switch_s``."""

    def __init__(self, traits: StandingTraits, rng: np.random.Generator) -> None:
        self.traits = traits
        self.rng = rng
        self.blend = 0.0
        self.hanging = False
        self._next_s = self._interval()
        self._until_s = math.inf

    def _interval(self) -> float:
        rate = self.traits.c_posture_rate_per_s
        return float(self.rng.exponential(1.0 / rate)) if rate > 0 else math.inf

    def step(self, t_s: float, dt_s: float, knees_locked: bool) -> None:
        if not self.hanging and t_s >= self._next_s:
            if knees_locked:
                self.hanging = True
                self._until_s = t_s + float(self.rng.exponential(self.traits.c_posture_hold_s))
            # else: he waits until the knees are straight again
        elif self.hanging and t_s >= self._until_s:
            self.hanging = False
            self._next_s = t_s + self._interval()
        goal = 1.0 if self.hanging else 0.0
        switch_s = self.traits.posture_switch_s
        move = dt_s / switch_s if switch_s > 0 else 1.0
        self.blend += max(-move, min(move, goal - self.blend))

    def offset_deg(self, upright_deg: float) -> float:
        return (1.0 - self.blend) * upright_deg - self.blend * self.traits.c_posture_offset_deg


class Arms:
    """The extra share of body weight the arms take on the walker when a
    knee gives (above what the scenario's walker share is). Pushing tires
    them (``capacity`` falls while they push, recovers while they do not),
    so a patient cannot stand on his arms for ever."""

    def __init__(self, traits: StandingTraits, period_s: float) -> None:
        self.traits = traits
        self.period_s = period_s
        n = max(1, round(traits.arm_delay_s / period_s))
        self._seen: deque[tuple[float, float]] = deque([(0.0, 0.0)] * n, maxlen=n)
        self.extra_share = 0.0
        self.capacity = 1.0

    def step(self, flexion_deg: float, velocity_deg_s: float, walker_share: float) -> float:
        """Advance one period with the worse knee's flexion now; returns the
        extra share (what the arms saw a reaction delay ago drives them)."""
        tr = self.traits
        dt = self.period_s
        seen_deg, seen_deg_s = self._seen[0]
        self._seen.append((flexion_deg, velocity_deg_s))
        span = max(tr.arm_full_deg - tr.arm_deadband_deg, 1e-9)
        drive = max(0.0, seen_deg - tr.arm_deadband_deg) / span
        if seen_deg > tr.arm_deadband_deg:
            drive += tr.arm_per_deg_s * max(0.0, seen_deg_s)
        full = max(tr.arm_max_share - walker_share, 0.0)
        room = full * self.capacity
        demand = min(1.0, drive) * room
        k = 1.0 - math.exp(-dt / tr.arm_tau_s) if tr.arm_tau_s > 0 else 1.0
        self.extra_share = min(self.extra_share + k * (demand - self.extra_share), room)
        effort = self.extra_share / full if full > 0 else 0.0
        self.capacity += dt * (
            (1.0 - self.capacity) * (1.0 - effort) / tr.arm_recovery_s
            - effort * self.capacity / tr.arm_endurance_s
        )
        return self.extra_share


class Spasms:
    """Extension spasms of one quadriceps: extra force (N) at time t."""

    def __init__(self, traits: StandingTraits, rng: np.random.Generator) -> None:
        self.traits = traits
        self.rng = rng
        self._start_s = self._after(0.0)
        self._length_s = self._duration()

    def _after(self, t_s: float) -> float:
        rate = self.traits.spasm_rate_per_s
        return t_s + float(self.rng.exponential(1.0 / rate)) if rate > 0 else math.inf

    def _duration(self) -> float:
        lo, hi = self.traits.spasm_duration_s
        return float(self.rng.uniform(lo, hi))

    def force_n(self, t_s: float) -> float:
        while t_s >= self._start_s + self._length_s:
            self._start_s = self._after(self._start_s + self._length_s)
            self._length_s = self._duration()
        if t_s < self._start_s:
            return 0.0
        w = (t_s - self._start_s) / self._length_s
        return self.traits.spasm_force_n * math.sin(math.pi * w)


def handle_load_n(weight_n: float, walker_share: float, leg_share: float, coupling: float) -> float:
    """The true vertical force on the handle of the side whose leg carries
    ``leg_share`` of the weight the walker (``walker_share`` of ``weight_n``,
    the arms' push included) does not: the arms follow a weight shift
    between the legs onto that side's handle by ``coupling``."""
    return weight_n * walker_share * (0.5 + coupling * (leg_share - 0.5))


class StandingBehaviour:
    """The four behaviours together, as the rig asks for them each period."""

    def __init__(self, traits: StandingTraits, period_s: float, seed: int) -> None:
        self.traits = traits
        self.period_s = period_s
        seeds = np.random.SeedSequence([seed, 26, 4]).spawn(6)
        rngs = [np.random.default_rng(s) for s in seeds]
        self.posture = Posture(traits, rngs[0])
        self.arms = Arms(traits, period_s)
        self.spasms = (Spasms(traits, rngs[1]), Spasms(traits, rngs[2]))
        self.walker = Ramp(math.nan, traits.load_ramp_s, rngs[3])
        self.left = Ramp(math.nan, traits.load_ramp_s, rngs[4])
        self.lean = Ramp(math.nan, traits.load_ramp_s, rngs[5])

    def loads(
        self, t_s: float, walker_share: float, left_share: float, lean_deg: float
    ) -> tuple[float, float, float]:
        """The scheduled load as it reaches the legs: ramped, the arms' extra
        share on the walker, the lean with the posture."""
        if math.isnan(self.walker.value):  # the first load is where he starts
            self.walker.value = self.walker.target = walker_share
            self.left.value = self.left.target = left_share
            self.lean.value = self.lean.target = lean_deg
        walker = self.walker.at(t_s, walker_share) + self.arms.extra_share
        return (
            min(walker, 0.95),
            self.left.at(t_s, left_share),
            self.posture.offset_deg(self.lean.at(t_s, lean_deg)),
        )

    def after_period(
        self, t_s: float, knees_deg: tuple[float, float], velocities_deg_s: tuple[float, float]
    ) -> None:
        """Let the patient react to how his knees moved over the period."""
        worst = 0 if knees_deg[0] >= knees_deg[1] else 1
        self.arms.step(knees_deg[worst], velocities_deg_s[worst], self.walker.value)
        locked = max(knees_deg) < LOCKED_DEG
        self.posture.step(t_s, self.period_s, locked)
