"""Simulated bench muscles for calibration and controller evaluation: the
Giat/Mizrahi or the Ding plant, isometric, with the force transducer reading
the plant's force and the M-wave PTP of each pulse from the EMG model's ground
truth (the gate's own error, ~1 %, is added as noise: tests/test_emg_gating.py
measures it on the full signal path). The M-wave follows the pulses'
recruitment and the sarcolemma's excitation state (sim.plant.excitation),
on either plant: never the plant's force."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from hal.bench import BenchReading
from sim.plant.ding import DingPlant
from sim.plant.emg import EmgGenerator, EmgParams, load_emg
from sim.plant.excitation import Excitation
from sim.plant.giat import GiatMizrahiPlant
from sim.plant.knee import Knee, holding_force_n, leg_weight_n
from sim.plant.leg import LegParams, load_leg
from sim.population import Day, VirtualPatient
from sim.sensors import Sensor, SensorSpec
from sim.standing_physiology import StandingBehaviour, StandingTraits, handle_load_n

if TYPE_CHECKING:
    from hal.memory_transport import MemoryTransport
    from hal.profile import HardwareProfile
    from sim.standing_device import StandingDevice

PTP_NOISE = 0.01
READ_STEP_S = 0.01


class SimBenchMuscle:
    def __init__(
        self,
        plant: GiatMizrahiPlant | DingPlant,
        seed: int = 0,
        leg: LegParams | None = None,
        emg: EmgParams | None = None,
    ) -> None:
        self.plant = plant
        self.leg = leg or load_leg()
        # The standing rig's knee (sim.plant.knee), on the leg's own walker
        # share and lean.
        self.knee = Knee(self.leg)
        self._last_force_n = 0.0  # the force at the last read, where the knee left off
        self.standing = False
        self.load_share = 0.5
        self.emg = EmgGenerator(emg, seed=seed)
        self.excitation = Excitation(self.emg.params)
        self.rng = np.random.default_rng(seed)
        self._state: dict[str, float] = {}
        self._ptp: float | None = None
        self._pending: list[tuple[float, float]] = []
        self._lam400: float | None = None
        self._i_force = plant.observable_names.index("force_n")

    def _recruited(self, value: float) -> float:
        """The recruited fraction from the plant's pulse input (Giat: the
        fraction itself; Ding: λ relative to λ at 400 mA)."""
        plant = self.plant
        if isinstance(plant, GiatMizrahiPlant):
            return value
        if self._lam400 is None:
            self._lam400 = float(plant.intensity_factor(np.array([400.0]))[0])
        return value / self._lam400

    def pulse(self, t_s: float, current_ma: float, pulse_width_us: float) -> None:
        if current_ma <= 0:
            return
        t_s = max(t_s, self.plant.t_s) if self.plant.t_s - t_s < 1e-9 else t_s  # float steps
        if t_s < self.plant.t_s:
            raise ValueError(f"pulse at {t_s} s is before the plant's time {self.plant.t_s} s")
        value = float(
            self.plant.pulse_inputs(np.array([current_ma]), np.array([float(pulse_width_us)]))[0]
        )
        self._pending.append((t_s, value))
        recruited = self._recruited(value)
        potentiation, conduction = self.excitation.pulse(t_s, recruited)
        # sim.plant.emg.EmgGenerator.truth for one pulse, without the arrays
        ptp = self.emg.params.mwave_ptp_mv * recruited * potentiation * max(conduction, 1e-3)
        self._ptp = ptp * (1 + PTP_NOISE * float(self.rng.standard_normal()))

    def read(self, t_s: float) -> BenchReading:
        """Force averaged since the last read (a transducer's low-pass: the
        unfused twitch ripple at 20 Hz would otherwise alias into the loop),
        sampled every READ_STEP_S in one call of the plant's integrator (the
        same numbers as advancing to each sample in turn:
        tests/test_plant_apis.py)."""
        t0 = self.plant.t_s
        n = max(1, int(np.ceil((t_s - t0) / READ_STEP_S)))
        due = [p for p in self._pending if p[0] <= t_s]
        self._pending = [p for p in self._pending if p[0] > t_s]
        out_t = t0 + (t_s - t0) * np.arange(1, n + 1) / n
        out = np.zeros((n, len(self.plant.observable_names)))
        self.plant._integrate(
            np.array([p[0] for p in due], dtype=float),
            np.array([p[1] for p in due], dtype=float),
            out_t,
            out,
        )
        forces = out[:, self._i_force]
        self._state = dict(zip(self.plant.observable_names, out[-1].tolist(), strict=True))
        if self.standing:
            leg = self.leg
            load_n = leg_weight_n(leg, leg.walker_share, self.load_share)
            self.knee.advance(
                self._last_force_n, forces, (t_s - t0) / n, load_n, leg.posture_offset_deg
            )
        self._last_force_n = float(forces[-1])
        return BenchReading(
            t_s,
            float(forces.sum()) / n,
            self._ptp,
            self.knee.flexion_deg,
            self.knee.buckled,
        )

    def holding_force_n(self, load_share: float) -> float:
        leg = self.leg
        return holding_force_n(leg, leg.walker_share, load_share, leg.posture_offset_deg)


def _leg(overrides: dict[str, float]) -> LegParams:
    return load_leg().model_copy(update=overrides)


def giat(seed: int = 0, **leg: float) -> SimBenchMuscle:
    return SimBenchMuscle(GiatMizrahiPlant(), seed, _leg(leg))


def patient_muscle(
    patient: VirtualPatient,
    day: Day = "calibration",
    drift_pct: float | Mapping[str, float] = 0.0,
    seed: int = 0,
    **leg: float,
) -> SimBenchMuscle:
    """A virtual patient (sim.population) on the bench: its plant and its
    EMG on the given day."""
    return SimBenchMuscle(
        patient.plant(day, drift_pct), seed, _leg(leg), patient.emg_params(day, drift_pct)
    )


def ding(seed: int = 0, **leg: float) -> SimBenchMuscle:
    return SimBenchMuscle(DingPlant(), seed, _leg(leg))


# --------------------------------------------------------------- standing rig
# Issue 15: both legs of a (virtual) patient standing in the walker, each
# knee moving under its quadriceps (sim.plant.knee), read by sensors as on a
# bench or a patient (sim.sensors). The evaluation harness drives it through
# the entry-point group ``fes.standing_benches`` and hands the controllers
# the readings only.

SAMPLES_PER_PERIOD = 5  # force samples per pulse period for the knee (10 ms at 20 Hz)
LENGTH_TABLE_DEG = np.arange(-15.0, 91.0, 1.0)
LEGS = ("left", "right")


class LegTruth(NamedTuple):
    """What happened to one leg over the period: for scoring only, never for
    the controller."""

    force_n: float  # mean quadriceps force over the period
    knee_deg: float
    buckled: bool
    holding_n: float  # force that holds this leg's straight knee now
    load_n: float


class RigStep(NamedTuple):
    truth: tuple[LegTruth, ...]
    readings: tuple[dict[str, float | None], ...]  # per leg: sensor kind -> reading
    # False while the patient leans into, hangs in or leans out of the
    # C-posture: the knee's need is then the posture's, not the stimulation's.
    upright: bool = True


class _LengthTable:
    """Musculotendon length and resting tendon force of a Giat/Mizrahi plant
    by knee angle (Table 3.1's C_lmt), so the plant's force follows the knee
    (force–length) while it moves; computed once per patient."""

    def __init__(self, plant: GiatMizrahiPlant) -> None:
        from sim.plant import giat_kernel as K
        from sim.plant.giat import rest_fibre_length

        mt = plant.params.musculotendon
        p = plant.p.copy()
        lmt, rest = [], []
        for angle in LENGTH_TABLE_DEG:
            p[K.P_LMT] = mt.musculotendon_length_m(max(float(angle), 0.0))
            lm = rest_fibre_length(p)
            lmt.append(p[K.P_LMT])
            rest.append(K.tendon_force(p[K.P_LMT] - lm * p[K.P_COSA], p))
        self.lmt = np.array(lmt)
        self.rest = np.array(rest)
        self.i_lmt, self.i_rest = K.P_LMT, K.P_FT_REST

    def apply(self, p: NDArray[np.float64], knee_deg: float) -> None:
        x = min(max(knee_deg, LENGTH_TABLE_DEG[0]), LENGTH_TABLE_DEG[-1] - 1e-9)
        i = int(x - LENGTH_TABLE_DEG[0])
        w = x - LENGTH_TABLE_DEG[i]
        p[self.i_lmt] = self.lmt[i] + w * (self.lmt[i + 1] - self.lmt[i])
        p[self.i_rest] = self.rest[i] + w * (self.rest[i + 1] - self.rest[i])


class _LegMuscle:
    """One quadriceps, advanced one pulse period per call straight through
    its plant's compiled integrator (no allocation per pulse)."""

    def __init__(
        self,
        plant: GiatMizrahiPlant | DingPlant,
        emg: EmgParams,
        pulse_width_us: float,
        period_s: float,
        lengths: _LengthTable | None,
        rng: np.random.Generator,
        with_emg: bool = True,
    ) -> None:
        self.plant = plant
        self.lengths = lengths
        self.with_emg = with_emg
        self.emg = emg
        self.excitation = Excitation(emg)
        self.rng = rng
        self.sample_s = period_s / SAMPLES_PER_PERIOD
        self._pt = np.zeros(1)
        self._pin = np.zeros(1)
        self._none = np.zeros(0)
        self._ot = np.zeros(SAMPLES_PER_PERIOD)
        self._out = np.zeros((SAMPLES_PER_PERIOD, len(plant.observable_names)))
        self._i_force = plant.observable_names.index("force_n")
        self.forces = self._out[:, self._i_force]
        self.start_force_n = 0.0  # force at the start of the latest period
        if isinstance(plant, GiatMizrahiPlant):
            rc = plant.params.recruitment
            w = pulse_width_us
            self._scale = (w / (w + rc.chronaxie_us)) / (
                rc.reference_width_us / (rc.reference_width_us + rc.chronaxie_us)
            )
            self._rc = (rc.threshold_ma, rc.slope_per_ma, rc.midpoint_ma)
        else:
            self._lam400 = float(plant.intensity_factor(np.array([400.0]))[0])

    def inputs(self, current_ma: float) -> tuple[float, float]:
        """(the plant's pulse input, the recruited fraction) at this current."""
        if isinstance(self.plant, GiatMizrahiPlant):
            th, s, m = self._rc
            x = current_ma * self._scale
            if x <= th:
                return 0.0, 0.0
            base = math.tanh(s * (th - m))
            r = min(max((math.tanh(s * (x - m)) - base) / (1.0 - base), 0.0), 1.0)
            return r, r
        lam = float(self.plant.intensity_factor(np.array([current_ma]))[0])
        return lam, lam / self._lam400

    def period(self, t_s: float, current_ma: float, knee_deg: float) -> tuple[float, float | None]:
        """Pulse at ``t_s`` (none if 0 mA), advance one period; the force
        samples land in ``self.forces``. Returns (mean force, M-wave PTP)."""
        if self.lengths is not None:
            self.lengths.apply(self.plant.p, knee_deg)
        self.start_force_n = float(self._out[-1, self._i_force])
        for j in range(SAMPLES_PER_PERIOD):
            self._ot[j] = t_s + (j + 1) * self.sample_s
        ptp: float | None = None
        if current_ma > 0:
            value, recruited = self.inputs(current_ma)
            self._pt[0], self._pin[0] = t_s, value
            self.plant._integrate(self._pt, self._pin, self._ot, self._out)
            if self.with_emg:
                potentiation, conduction = self.excitation.pulse(t_s, recruited)
                ptp = self.emg.mwave_ptp_mv * recruited * potentiation * max(conduction, 1e-3)
                ptp *= 1.0 + PTP_NOISE * float(self.rng.standard_normal())
        else:
            self.plant._integrate(self._none, self._none, self._ot, self._out)
        f = self.forces
        return (float(f[0]) + float(f[1]) + float(f[2]) + float(f[3]) + float(f[4])) / 5.0, ptp


class StandingRig:
    """Two legs standing: each quadriceps (its own plant) holds its knee
    against the leg's share of the weight the walker does not take, while
    ``standing`` is set (before that the stand-up is assisted and the knees
    are not loaded). ``set_load`` moves weight between the legs and onto the
    walker, and leans the body (the posture offset): disturbances the
    controller is not told about."""

    def __init__(
        self,
        plants: tuple[GiatMizrahiPlant | DingPlant, GiatMizrahiPlant | DingPlant],
        emg: EmgParams,
        leg: LegParams,
        sensors: list[SensorSpec],
        force_scale_n: float,
        frequency_hz: float,
        pulse_width_us: float,
        seed: int,
        lengths: _LengthTable | None = None,
        standing_factors: Mapping[str, float] | None = None,
    ) -> None:
        # What each sensor's noise and bias are percentages of (sim.sensors).
        weight_n = leg.body_mass_kg * 9.81
        scales = {
            "force": force_scale_n,
            "knee_angle": leg.buckle_angle_deg,
            "emg": 1.0,
            "handle_load": weight_n * leg.walker_share / 2,
            "insole_load": weight_n * (1.0 - leg.walker_share) / 2,
            "knee_moment": holding_force_n(leg, leg.walker_share, 0.5, leg.posture_offset_deg)
            * leg.quad_moment_arm_m,
        }
        self.weight_n = weight_n
        # How far the arms follow a weight shift between the legs onto that
        # side's handle: a trait of the patient (0.25-0.75), not known to
        # the controller (it assumes 0.5).
        self.arm_coupling = float(np.random.default_rng([seed, 26]).uniform(0.25, 0.75))
        with_emg = any(spec.kind == "emg" for spec in sensors)

        self.leg = leg
        self.period_s = 1.0 / frequency_hz
        self.standing = False
        self.walker_share = leg.walker_share
        self.left_share = 0.5
        self.posture_offset_deg = leg.posture_offset_deg
        # (walker share, left share) as the last period had them: the arms'
        # push and a weight shift on its way (StandingBehaviour.loads).
        self._shares_now = (self.walker_share, self.left_share)
        seeds = np.random.SeedSequence([seed, 15]).spawn(2 * (1 + len(sensors)))
        self.muscles = [
            _LegMuscle(
                plant,
                emg,
                pulse_width_us,
                self.period_s,
                lengths,
                np.random.default_rng(seeds[i]),
                with_emg,
            )
            for i, plant in enumerate(plants)
        ]
        self.knees = [Knee(leg), Knee(leg)]
        # What the patient does while he stands: posture, arms, how his
        # weight shifts reach the legs, spasms (issue 26, item 4).
        self.behaviour = StandingBehaviour(
            StandingTraits.of(leg, standing_factors), self.period_s, seed
        )
        self.sensors = [
            [
                Sensor(spec, scales[spec.kind], np.random.default_rng(seeds[2 + 2 * k + i]))
                for k, spec in enumerate(sensors)
            ]
            for i in range(2)
        ]

    def set_load(self, walker_share: float, left_share: float, posture_offset_deg: float) -> None:
        self.walker_share = walker_share
        self.left_share = left_share
        self.posture_offset_deg = posture_offset_deg
        self._shares_now = (walker_share, left_share)  # until the next period says otherwise

    def handle_load_n(self, leg_share: float, walker_share: float) -> float:
        """The true vertical force on the handle of the side whose leg
        carries ``leg_share`` of the weight the walker (``walker_share``,
        the arms' push included) does not."""
        return handle_load_n(self.weight_n, walker_share, leg_share, self.arm_coupling)

    def handle_loads_n(self) -> tuple[float, float]:
        """Both handles' true force (left, right) at the last period, as the
        patient's behaviour shared his weight then (posture, arms, a shift
        on its way); nothing while he is not standing on the rig."""
        if not self.standing:
            return 0.0, 0.0
        walker, left = self._shares_now
        return self.handle_load_n(left, walker), self.handle_load_n(1.0 - left, walker)

    def pulse(self, t_s: float, currents_ma: tuple[float, float]) -> RigStep:
        truths: list[LegTruth] = []
        readings: list[dict[str, float | None]] = []
        t_end = t_s + self.period_s
        t_mid = t_s + 0.5 * self.period_s
        behaviour = self.behaviour
        walker, left, lean = behaviour.loads(
            t_s, self.walker_share, self.left_share, self.posture_offset_deg
        )
        self._shares_now = (walker, left)
        for i in range(2):
            muscle, knee = self.muscles[i], self.knees[i]
            share = left if i == 0 else 1.0 - left
            mean_force, ptp = muscle.period(t_s, currents_ma[i], knee.flexion_deg)
            load = leg_weight_n(self.leg, walker, share) if self.standing else 0.0
            spasm_n = behaviour.spasms[i].force_n(t_mid) if self.standing else 0.0
            if spasm_n > 0.0:
                # The spasm is the same muscle contracting on its own: the
                # knee and the transducer feel it, the plant's fatigue does not.
                knee.advance(
                    muscle.start_force_n + spasm_n,
                    muscle.forces + spasm_n,
                    muscle.sample_s,
                    load,
                    lean,
                )
            else:
                knee.advance(muscle.start_force_n, muscle.forces, muscle.sample_s, load, lean)
            holding = holding_force_n(self.leg, walker, share, lean)
            # The truth is the stimulated force (what a strategy is scored
            # on); the transducer reads the whole muscle, spasm included.
            truths.append(LegTruth(mean_force, knee.flexion_deg, knee.buckled, holding, load))
            handle_n = self.handle_load_n(share, walker)
            values = {
                "force": mean_force + spasm_n,
                "knee_angle": knee.flexion_deg,
                "emg": ptp,
                "handle_load": handle_n,
                "insole_load": load,
                "knee_moment": holding * self.leg.quad_moment_arm_m if self.standing else 0.0,
            }
            readings.append(
                {
                    s.spec.kind: s.read(t_end, values[s.spec.kind], self.period_s)
                    for s in self.sensors[i]
                }
            )
        if self.standing:
            behaviour.after_period(
                t_end,
                (self.knees[0].flexion_deg, self.knees[1].flexion_deg),
                (self.knees[0].velocity_deg_s, self.knees[1].velocity_deg_s),
            )
        return RigStep(tuple(truths), tuple(readings), behaviour.posture.blend == 0.0)


def _geometry() -> dict[str, float]:
    """What the clinic measures of the leg at setup."""
    leg = load_leg()
    return {
        "shank_length_m": leg.shank_length_m,
        "quad_moment_arm_m": leg.quad_moment_arm_m,
        "posture_offset_deg": leg.posture_offset_deg,
        "buckle_angle_deg": leg.buckle_angle_deg,
    }


def _sensor_specs(sensors: list[Mapping[str, Any]]) -> list[SensorSpec]:
    out = []
    for s in sensors:
        data = dict(s)
        data["dropouts"] = tuple(
            (float(d["t_s"]), float(d["duration_s"])) for d in data.get("dropouts", ())
        )
        out.append(SensorSpec(**data))
    return out


def standing_factors(factors: Mapping[str, float], day: Day) -> dict[str, float]:
    """The patient's standing behaviour on that day. On the calibration day
    the clinic's holding test asks him to stand upright and keep his push
    on the walker steady (the spotter sees to it): no C-posture, no arms
    catching a knee, which would hide the level at which the knee gives.
    His spasms are not his to stop."""
    out = dict(factors)
    if day == "calibration":
        out.update(c_posture_rate=0.0, arm_strength=0.0)
    return out


class _OnTheStandingRig:
    """What both standing benches share: the leg's geometry, and the virtual
    stimulator with a rig as its patient."""

    def leg_geometry(self) -> dict[str, float]:
        return _geometry()

    def device(
        self,
        rig: StandingRig,
        transport: MemoryTransport,
        hardware: HardwareProfile,
        clock_ns: Callable[[], int],
        channels: tuple[int, int],
        before_period: Callable[[float], None],
    ) -> StandingDevice:
        """The virtual stimulator with ``rig`` as its patient (issue 26:
        ``fes evaluate`` stands it through the product's host loop)."""
        from sim.standing_device import standing_device

        return standing_device(rig, transport, hardware, clock_ns, channels, before_period)


class GiatStandingBench(_OnTheStandingRig):
    """Virtual patients (sim.population) on the standing rig: patient i's
    calibration-day muscle for the clinic's tests, its use-day muscles (both
    legs, drifted by ``drift_pct``) for the stand. Registered as ``giat``
    in ``fes.standing_benches``."""

    def __init__(self, population_seed: int, drift_pct: float | Mapping[str, float] = 0.0) -> None:
        self.population_seed = population_seed
        self.drift_pct = drift_pct
        self._lengths: dict[int, _LengthTable] = {}

    def _patient(self, index: int) -> VirtualPatient:
        from sim.population import patient

        return patient(self.population_seed, index)

    def describe(self, index: int) -> dict[str, Any]:
        p = self._patient(index)
        return {"training": p.training, "drift": p.drift_factors(self.drift_pct)}

    def calibration_muscle(self, index: int, seed: int, **leg: float) -> SimBenchMuscle:
        return patient_muscle(self._patient(index), "calibration", 0.0, seed, **leg)

    def rig(
        self,
        index: int,
        leg: Mapping[str, float],
        sensors: list[Mapping[str, Any]],
        force_scale_n: float,
        frequency_hz: float,
        pulse_width_us: float,
        seed: int,
        day: Day = "use",
    ) -> StandingRig:
        p = self._patient(index)
        params = p.params(day, self.drift_pct)
        plants = (GiatMizrahiPlant(params), GiatMizrahiPlant(params))
        if index not in self._lengths:
            self._lengths[index] = _LengthTable(plants[0])
        return StandingRig(
            plants,
            p.emg_params(day, self.drift_pct),
            _leg(dict(leg)),
            _sensor_specs(sensors),
            force_scale_n,
            frequency_hz,
            pulse_width_us,
            seed,
            self._lengths[index],
            standing_factors(p.standing_factors(), day),
        )


class DingStandingBench(_OnTheStandingRig):
    """The Ding 2003 muscle on the standing rig: every "patient" is the
    published muscle (no population, no drift: refused); the index only
    seeds the noise. Registered as ``ding``."""

    def __init__(self, population_seed: int, drift_pct: float | Mapping[str, float] = 0.0) -> None:
        drifts = drift_pct.values() if isinstance(drift_pct, Mapping) else [drift_pct]
        if any(d != 0 for d in drifts):
            raise ValueError("drift_pct: the Ding plant has no virtual patients to drift (use 0)")
        self.population_seed = population_seed

    def describe(self, index: int) -> dict[str, Any]:
        return {"training": "ding2003", "drift": {}}

    def calibration_muscle(self, index: int, seed: int, **leg: float) -> SimBenchMuscle:
        return ding(seed, **leg)

    def rig(
        self,
        index: int,
        leg: Mapping[str, float],
        sensors: list[Mapping[str, Any]],
        force_scale_n: float,
        frequency_hz: float,
        pulse_width_us: float,
        seed: int,
        day: Day = "use",
    ) -> StandingRig:
        # The published muscle has no days: calibration and use are the same
        # (but for what the patient is told to do on the calibration day).
        return StandingRig(
            (DingPlant(), DingPlant()),
            load_emg(),
            _leg(dict(leg)),
            _sensor_specs(sensors),
            force_scale_n,
            frequency_hz,
            pulse_width_us,
            seed,
            standing_factors=standing_factors({}, day),
        )
