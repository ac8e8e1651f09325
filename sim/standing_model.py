"""The virtual device's standing patient (issue 26, item 2): both knees on
the device's quadriceps channels, with the evaluation's knee and posture
model, so what ``fes device --plant``, the console, ``fes demo`` and the
walker bench stand is what ``fes evaluate`` scores.

* each knee is ``sim.plant.knee.Knee`` (inertia, load torque through the
  centre of mass's offset, passive stiffness, damped hyperextension stop,
  buckling at 30° while loaded), as on the standing rig
  (``sim.bench_muscle.StandingRig``);
* the patient's behaviour is ``sim.standing_physiology.StandingBehaviour``
  for the population's median patient (every factor 1, the leg.yaml
  defaults): the C-posture that locks the knees passively, arms that push
  on the walker when a knee gives, spasms;
* the walker's handles carry the walker's share (the arms' push included),
  moved towards the side whose leg carries more by the median arm coupling
  (0.5: the rig's patients draw 0.25-0.75).

What the device adds to the rig: the firmware's phases. The model stands
while the phase is upright (STANCE, SWING_*) with outputs on; a swing
unloads that leg at once (it is in the air), and on landing it takes its
half back over ``load_transfer_s`` while the quadriceps rebuilds force.
Everything else (sitting, the assisted stand-up and sit-down, an e-stop)
unloads both knees; each stand starts a fresh behaviour with its own seed.

The model runs fixed periods of ``PERIOD_S`` (the rig runs one per pulse
period; the device's plants are sampled every ``ADVANCE_EVERY_US``): the
quadriceps force is taken as linear between the times it was read."""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from sim.plant.knee import Knee, leg_weight_n
from sim.plant.leg import GRAVITY, LegParams, load_leg
from sim.plant_bank import PlantBank
from sim.standing_physiology import StandingBehaviour, StandingTraits, handle_load_n

SIDES = ("l", "r")
# The HandleLoad period (hal.handle_load.PERIOD_US): every message the
# handles send sees a fresh period.
PERIOD_S = 0.02
# The median of the rig's patients' arm coupling (0.25-0.75), which the
# standing controller assumes too.
ARM_COUPLING = 0.5
# Float slack on period ends (device microseconds against float seconds).
EDGE_S = 1e-9


class DeviceStanding(Protocol):
    """What the device runner asks of its standing patient: this module's
    model, or an evaluation patient's rig (sim.standing_device)."""

    def step(self, now_us: int, phase: str, roles: dict[str, int], upright_ok: bool) -> None: ...

    def handle_loads_n(self) -> tuple[float, float]: ...

    def snapshot(self) -> dict[str, float | int]: ...


class StandingModel:
    """Both knees of the median patient on ``bank``'s quadriceps channels
    (the module's docstring says what it does); ``leg`` and ``seed`` for
    another leg file or another draw of the behaviour."""

    UPRIGHT = ("STANCE", "SWING_LEFT", "SWING_RIGHT")

    def __init__(self, bank: PlantBank, leg: LegParams | None = None, seed: int = 0) -> None:
        self.bank = bank
        self.leg = leg or load_leg()
        self.seed = seed
        self.weight_n = self.leg.body_mass_kg * GRAVITY
        self.traits = StandingTraits.of(self.leg)
        self.knees = (Knee(self.leg), Knee(self.leg))
        # Latched: a knee that buckled once is reported buckled from then on.
        self.buckled: dict[str, bool] = dict.fromkeys(SIDES, False)
        self.behaviour: StandingBehaviour | None = None  # None: not standing
        self.stands = 0
        self._stand_t0_s = 0.0
        self._swinging: str | None = None
        self._landed_s: dict[str, float] = {}
        self._period_t_s = 0.0  # start of the next period to run
        self._edge_force_n = (0.0, 0.0)  # quadriceps force at that start
        self._read = (0.0, (0.0, 0.0))  # (time, force) of the last reading
        # (walker share, each leg's share of the rest) of the last period
        self._loads: tuple[float, dict[str, float]] | None = None
        self._sample = np.zeros(1)
        # numba compiles the knee on first use: now, not at the first stand
        # inside the device loop, where a multi-second stall would look like
        # a dead device (as PlantBank does for the muscles).
        Knee(self.leg).advance(0.0, self._sample, PERIOD_S, 0.0, 0.0)

    def step(self, now_us: int, phase: str, roles: dict[str, int], upright_ok: bool) -> None:
        """``roles``: role name -> channel; ``upright_ok`` False while outputs
        are off by design (sitting, e-stop). Cheap when no period is due, so
        the device may call it every tick."""
        t_s = now_us / 1e6
        if phase not in self.UPRIGHT or not upright_ok:
            if self.behaviour is not None:
                self._sit()
            return
        forces = (
            self.bank.force_n(roles.get("quad_l", -1)),
            self.bank.force_n(roles.get("quad_r", -1)),
        )
        if self.behaviour is None:
            self._stand(t_s, forces)
        swing = {"SWING_LEFT": "l", "SWING_RIGHT": "r"}.get(phase)
        if swing != self._swinging:
            if self._swinging is not None:
                self._landed_s[self._swinging] = t_s
            self._swinging = swing
        t_read, f_read = self._read
        span_s = t_s - t_read
        while self._period_t_s + PERIOD_S <= t_s + EDGE_S:
            end_s = self._period_t_s + PERIOD_S
            w = 1.0 if span_s <= 0 else min(1.0, (end_s - t_read) / span_s)
            end_force = (
                f_read[0] + w * (forces[0] - f_read[0]),
                f_read[1] + w * (forces[1] - f_read[1]),
            )
            self._period(self._period_t_s, self._edge_force_n, end_force, swing)
            self._period_t_s, self._edge_force_n = end_s, end_force
        self._read = (t_s, forces)

    def _stand(self, t_s: float, forces: tuple[float, float]) -> None:
        """The patient is up: straight knees on their stops, his weight on
        both legs and the walker, a fresh behaviour timed from now."""
        self.behaviour = StandingBehaviour(self.traits, PERIOD_S, self.seed + self.stands)
        self.stands += 1
        self._stand_t0_s = t_s
        for knee in self.knees:
            knee.state[:] = 0.0
        self._swinging = None
        self._landed_s = {}
        self._period_t_s = t_s
        self._edge_force_n = forces
        self._read = (t_s, forces)
        self._loads = (self.leg.walker_share, dict.fromkeys(SIDES, 0.5))

    def _sit(self) -> None:
        self.behaviour = None
        self._loads = None
        self._swinging = None
        for knee in self.knees:
            knee.state[:] = 0.0

    def _shares(self, t_s: float, swing: str | None) -> dict[str, float]:
        """Each leg's share of the weight the walker does not take: the
        swinging leg carries nothing; a leg that just landed takes its half
        over load_transfer_s while the other leg carries the rest."""
        if swing is not None:
            return {s: 0.0 if s == swing else 1.0 for s in SIDES}
        share = dict.fromkeys(SIDES, 0.5)
        transfer_s = self.leg.load_transfer_s
        for side, landed_s in self._landed_s.items():
            frac = 1.0 if transfer_s <= 0 else min(1.0, (t_s - landed_s) / transfer_s)
            if frac < 1.0:
                other = "r" if side == "l" else "l"
                share[side], share[other] = 0.5 * frac, 1.0 - 0.5 * frac
        return share

    def _period(
        self,
        t_s: float,
        start_n: tuple[float, float],
        end_n: tuple[float, float],
        swing: str | None,
    ) -> None:
        behaviour = self.behaviour
        assert behaviour is not None
        tb = t_s - self._stand_t0_s  # the behaviour's clock: from the stand
        # The device has no load schedule: the scheduled walker share and
        # lean are the leg's; the leg shares are the swings' (above), so the
        # behaviour's ramp of the left share never moves.
        walker, _left, lean = behaviour.loads(
            tb, self.leg.walker_share, 0.5, self.leg.posture_offset_deg
        )
        shares = self._shares(t_s, swing)
        self._loads = (walker, shares)
        for i, (side, knee) in enumerate(zip(SIDES, self.knees, strict=True)):
            # A spasm is the muscle contracting on its own: the knee feels it.
            spasm_n = behaviour.spasms[i].force_n(tb + 0.5 * PERIOD_S)
            self._sample[0] = end_n[i] + spasm_n
            load_n = leg_weight_n(self.leg, walker, shares[side])
            knee.advance(start_n[i] + spasm_n, self._sample, PERIOD_S, load_n, lean)
            self.buckled[side] = self.buckled[side] or knee.buckled
        behaviour.after_period(
            tb + PERIOD_S,
            (self.knees[0].flexion_deg, self.knees[1].flexion_deg),
            (self.knees[0].velocity_deg_s, self.knees[1].velocity_deg_s),
        )

    @property
    def hanging(self) -> bool:
        """In (or leaning into or out of) the C-posture."""
        return self.behaviour is not None and self.behaviour.posture.blend > 0.0

    def handle_loads_n(self) -> tuple[float, float]:
        """The true vertical force on each walker handle (left, right) at the
        last period; nothing while the patient is not upright."""
        if self._loads is None:
            return 0.0, 0.0
        walker, shares = self._loads
        return (
            handle_load_n(self.weight_n, walker, shares["l"], ARM_COUPLING),
            handle_load_n(self.weight_n, walker, shares["r"], ARM_COUPLING),
        )

    def leg_loads_n(self) -> tuple[float, float]:
        """The true load on each leg (left, right) at the last period, what a
        pressure insole under each foot weighs; nothing while the patient is
        not upright, none on a leg in the air."""
        if self._loads is None:
            return 0.0, 0.0
        walker, shares = self._loads
        left, right = (leg_weight_n(self.leg, walker, shares[s]) for s in SIDES)
        return left, right

    def snapshot(self) -> dict[str, float | int]:
        out: dict[str, float | int] = {}
        for side, knee in zip(SIDES, self.knees, strict=True):
            deg = knee.flexion_deg
            out[f"knee_{side}_deg"] = round(deg, 1) if math.isfinite(deg) else 0.0
        return out | {f"buckled_{s}": int(b) for s, b in self.buckled.items()}
