"""Virtual patients: a seeded population of Giat/Mizrahi muscles that differ
as paraplegic patients do, and the day-to-day drift between the day a muscle
is calibrated and the day it is used (docs/plant.md, "Virtual patients").

    patients = population(30, seed=1)
    cal = patients[0].plant(day="calibration")
    use = patients[0].plant(day="use", drift_pct=10)   # every drifting trait off by 10 %

Each patient draws, from its own seeded generator: recruitment (threshold,
slope, midpoint of eq 2.1), strength (a training state of seed Table 2.1 and
an individual cross-section), fatigability (the time scale of the metabolic
fatigue curves and the oxidative capacity), recovery (the time scale of the
recovery curves) and EMG (M-wave amplitude, electrode impedance, conduction
slowing and its loading time). ``TRAITS`` lists the distributions; the same
seed always gives the same patients, and patient i is the same whatever the
population size.

Drift: on the use day each drifting trait is multiplied by 1 ± drift/100, the
sign drawn per trait from the patient's own drift generator (so "10 % drift"
means every trait is exactly 10 % off, in a direction that is the patient's);
``drift_pct`` is one number for every trait or a mapping trait -> percent.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from hal.config_loader import validate_model
from sim.plant.emg import EmgParams, load_emg
from sim.plant.giat import GiatMizrahiPlant
from sim.plant.params import GiatMizrahiParams, load_giat

Day = Literal["calibration", "use"]
MAX_POPULATION = 10_000
MAX_DRIFT_PCT = 50.0

# Seed Table 2.1: force per area (N/cm2) and PCSA (cm2) by training state.
TRAINING_STATES: dict[str, tuple[float, float]] = {
    "pretrained": (27.0, 28.2),
    "4_weeks": (28.0, 31.6),
    "8_weeks": (40.0, 32.0),
}
TRAINING_SHARES = {"pretrained": 0.4, "4_weeks": 0.3, "8_weeks": 0.3}

Sampler = Callable[[np.random.Generator], float]


def _normal(mean: float, sd: float, lo: float, hi: float) -> Sampler:
    return lambda rng: float(np.clip(rng.normal(mean, sd), lo, hi))


def _lognormal(median: float, sigma: float, lo: float, hi: float) -> Sampler:
    return lambda rng: float(np.clip(median * math.exp(rng.normal(0.0, sigma)), lo, hi))


@dataclass(frozen=True)
class Trait:
    sampler: Sampler
    why: str


# The traits a patient draws, in this order (the order is part of the seed's
# meaning: add new traits at the end).
TRAITS: dict[str, Trait] = {
    "threshold_ma": Trait(
        _normal(30.0, 5.0, 18.0, 45.0),
        "seed 2.2.1: threshold of nearly 30 mA; 'great variability among the patients'",
    ),
    "slope_per_ma": Trait(
        _lognormal(0.02, 0.25, 0.01, 0.04),
        "seed 2.2.1: the slope of the linear-like part differs between subjects",
    ),
    "midpoint_ma": Trait(
        _normal(110.0, 15.0, 70.0, 160.0),
        "recruited half-way at 110 mA (plant default) +/- 15 mA between electrode sites",
    ),
    "pcsa_factor": Trait(
        _lognormal(1.0, 0.15, 0.6, 1.6),
        "individual cross-section around Table 2.1's mean for the training state",
    ),
    "fatigue_rate": Trait(
        _lognormal(1.0, 0.3, 0.4, 2.5),
        "time scale of eq 3.7 (x rate); Rabischong 1993: residual 21.1 +/- 10.6 % at 110 s",
    ),
    "oxidative_capacity": Trait(
        _lognormal(0.3, 0.3, 0.05, 0.8),
        "dose met oxidatively; paralysed muscle is mostly fast glycolytic fibres",
    ),
    "recovery_rate": Trait(
        _lognormal(1.0, 0.3, 0.4, 2.5),
        "time scale of the recovery curves (x rate) around 35-40 min (seed 2.6)",
    ),
    "mwave_ptp_mv": Trait(
        _lognormal(5.0, 0.4, 1.0, 20.0),
        "M-wave amplitude: electrode placement and subcutaneous fat",
    ),
    "electrode_impedance_kohm": Trait(
        _lognormal(5.0, 0.3, 1.0, 20.0),
        "skin-electrode impedance (seed 2.3: sets the residual artefact)",
    ),
    "conduction_slowing_max": Trait(
        _lognormal(0.6, 0.2, 0.2, 0.9),
        "how far conduction slows under a full K+ load (seed 3.8)",
    ),
    "conduction_load_tau_s": Trait(
        _lognormal(35.0, 0.3, 10.0, 120.0),
        "how fast the K+ load builds",
    ),
    # Standing behaviour (issue 26, item 4; sim/standing_physiology.py):
    # factors on configs/plant/leg.yaml's median patient.
    "c_posture_rate": Trait(
        _lognormal(1.0, 0.5, 0.1, 5.0),
        "how often he hangs in the C-posture (Kralj et al. 1986: patients use it differently)",
    ),
    "c_posture_hold": Trait(
        _lognormal(1.0, 0.5, 0.1, 5.0),
        "how long he hangs there",
    ),
    "arm_strength": Trait(
        _lognormal(1.0, 0.2, 0.5, 1.45),
        "the most weight his arms put on the walker (upper-body strength)",
    ),
    "arm_delay": Trait(
        _normal(1.0, 0.12, 0.75, 1.25),
        "his reaction to a knee that gives: 150-250 ms around the leg's 200 ms",
    ),
    "spasm_rate": Trait(
        _lognormal(1.0, 1.0, 0.05, 10.0),
        "how often a quadriceps spasms (spasticity varies widely after SCI)",
    ),
    "spasm_force": Trait(
        _lognormal(1.0, 0.4, 0.2, 3.0),
        "how strong his spasms are",
    ),
}
STANDING_TRAITS = (
    "c_posture_rate",
    "c_posture_hold",
    "arm_strength",
    "arm_delay",
    "spasm_rate",
    "spasm_force",
)
# Traits that change between days (electrodes re-placed, skin, the muscle's
# state), and what each scales.
DRIFTING = (
    "threshold_ma",
    "slope_per_ma",
    "midpoint_ma",
    "strength",
    "fatigue_rate",
    "oxidative_capacity",
    "recovery_rate",
    "mwave_ptp_mv",
    "electrode_impedance_kohm",
)


def _check_drift(drift_pct: float | Mapping[str, float]) -> dict[str, float]:
    if isinstance(drift_pct, Mapping):
        unknown = sorted(set(drift_pct) - set(DRIFTING))
        if unknown:
            raise ValueError(
                f"drift_pct: unknown trait(s) {unknown} (drifting: {', '.join(DRIFTING)})"
            )
        given = {k: float(v) for k, v in drift_pct.items()}
    else:
        given = dict.fromkeys(DRIFTING, float(drift_pct))
    for name, value in given.items():
        if not (math.isfinite(value) and 0.0 <= value <= MAX_DRIFT_PCT):
            raise ValueError(f"drift_pct[{name}] = {value:g} %: outside 0-{MAX_DRIFT_PCT:g} %")
    return given


@dataclass(frozen=True)
class VirtualPatient:
    index: int
    seed: int
    training: str
    traits: Mapping[str, float]

    def drift_factors(self, drift_pct: float | Mapping[str, float]) -> dict[str, float]:
        """Per drifting trait, the use-day multiplier 1 ± drift/100."""
        given = _check_drift(drift_pct)
        rng = np.random.default_rng([self.seed, self.index, 1])
        signs = {name: 1.0 if rng.random() < 0.5 else -1.0 for name in DRIFTING}
        return {name: 1.0 + signs[name] * given.get(name, 0.0) / 100.0 for name in DRIFTING}

    def _values(self, day: Day, drift_pct: float | Mapping[str, float]) -> dict[str, float]:
        if day not in ("calibration", "use"):
            raise ValueError(f"day = {day!r}: allowed calibration, use")
        values = dict(self.traits)
        per_area, pcsa = TRAINING_STATES[self.training]
        values["strength"] = per_area
        values["pcsa_cm2"] = pcsa * values["pcsa_factor"]
        if day == "use":
            for name, factor in self.drift_factors(drift_pct).items():
                values[name] *= factor
        values["midpoint_ma"] = max(values["midpoint_ma"], values["threshold_ma"] + 20.0)
        return values

    def params(
        self, day: Day = "calibration", drift_pct: float | Mapping[str, float] = 0.0
    ) -> GiatMizrahiParams:
        v = self._values(day, drift_pct)
        base = load_giat().model_dump()
        base["recruitment"].update(
            threshold_ma=v["threshold_ma"],
            slope_per_ma=v["slope_per_ma"],
            midpoint_ma=v["midpoint_ma"],
        )
        base["musculotendon"].update(force_per_area_n_per_cm2=v["strength"], pcsa_cm2=v["pcsa_cm2"])
        met = base["metabolic"]
        met["oxidative_capacity"] = min(v["oxidative_capacity"], 1.0)
        for name in ("ph", "pi"):
            _time_scale(met[name]["fatigue"], v["fatigue_rate"])
            _time_scale(met[name]["recovery"], v["recovery_rate"])
        # The slow store on the same clocks: a fatigable patient empties it
        # sooner, a fast recoverer refills it sooner.
        met["slow"]["depletion_tau_s"] /= v["fatigue_rate"]
        met["slow"]["recovery_tau_s"] /= v["recovery_rate"]
        met["low_frequency"]["rate_per_s"] *= v["fatigue_rate"]
        met["low_frequency"]["recovery_tau_s"] /= v["recovery_rate"]
        return validate_model(GiatMizrahiParams, base, f"virtual patient {self.index} ({day})")

    def emg_params(
        self, day: Day = "calibration", drift_pct: float | Mapping[str, float] = 0.0
    ) -> EmgParams:
        v = self._values(day, drift_pct)
        update = {
            k: v[k]
            for k in (
                "mwave_ptp_mv",
                "electrode_impedance_kohm",
                "conduction_slowing_max",
                "conduction_load_tau_s",
            )
        }
        data = load_emg().model_dump() | update
        return validate_model(EmgParams, data, f"virtual patient {self.index} EMG ({day})")

    def plant(
        self,
        day: Day = "calibration",
        drift_pct: float | Mapping[str, float] = 0.0,
        fatigue: bool = True,
        knee_angle_deg: float | None = None,
    ) -> GiatMizrahiPlant:
        return GiatMizrahiPlant(self.params(day, drift_pct), fatigue, knee_angle_deg)

    def standing_factors(self) -> dict[str, float]:
        """His standing behaviour as factors on the leg's median patient
        (sim.standing_physiology.StandingTraits.of); the same every day."""
        return {name: self.traits[name] for name in STANDING_TRAITS}

    def summary(self) -> dict[str, Any]:
        return {"index": self.index, "training": self.training, **self.traits}


def _time_scale(curve: dict[str, float], rate: float) -> None:
    """X(t) -> X(rate·t): the same curve, faster or slower (k3 is a time)."""
    curve["k2"] *= rate
    curve["k3"] /= rate


def patient(seed: int, index: int) -> VirtualPatient:
    """Patient ``index`` of the population with ``seed``: its own generator,
    so it does not depend on how many patients are drawn."""
    if index < 0:
        raise ValueError(f"index = {index}: must be >= 0")
    rng = np.random.default_rng([seed, index, 0])
    states = list(TRAINING_SHARES)
    training = states[int(rng.choice(len(states), p=[TRAINING_SHARES[s] for s in states]))]
    traits = {name: trait.sampler(rng) for name, trait in TRAITS.items()}
    return VirtualPatient(index, seed, training, traits)


def population(size: int, seed: int) -> list[VirtualPatient]:
    if not 1 <= size <= MAX_POPULATION:
        raise ValueError(f"population size = {size}: allowed 1-{MAX_POPULATION}")
    return [patient(seed, i) for i in range(size)]
