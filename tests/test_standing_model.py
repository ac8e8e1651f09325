"""The virtual device's standing patient is the evaluation's knee and
posture model (issue 26, item 2; sim/standing_model.py): the rig's knee
(sim.plant.knee.Knee) and behaviour (sim.standing_physiology) on the
device's quadriceps channels, with the firmware's swings. In simulated
time: the model is stepped as the device's ticks would, the quadriceps
forces set by the test."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hal.config_loader import load_model
from hal.configs import CONFIGS_DIR
from hal.profile import HardwareProfile
from sim.plant.giat import GiatMizrahiPlant
from sim.plant.knee import Knee, holding_force_n
from sim.plant.leg import RETIRED_KEYS, LegParams, load_leg
from sim.plant_bank import PlantBank
from sim.standing_model import StandingModel
from stimulator.runtime.demo import DEFAULT_HARDWARE
from tests.sim_world import SimWorld

ROLES = {"quad_l": 1, "quad_r": 2, "peroneal_l": 3, "peroneal_r": 4}
LEG = load_leg()
WEIGHT_N = LEG.body_mass_kg * 9.81
ARMS_N = WEIGHT_N * LEG.walker_share
# The quadriceps force that just holds a straight knee in double stance
# (188.6 N for leg.yaml's patient) and in single stance (twice that).
HOLD_N = holding_force_n(LEG, LEG.walker_share, 0.5, LEG.posture_offset_deg)
# No posture switch, no spasm: what a test does not look at stays still.
STILL = {"c_posture_per_min": 0.0, "spasms_per_min": 0.0}


class SetForces(PlantBank):
    """The device's plants as the model reads them: a force per channel."""

    def __init__(self) -> None:
        super().__init__({})
        self.forces: dict[int, float] = {}

    def force_n(self, channel: int) -> float:
        return self.forces.get(channel, 0.0)


def model_of(**leg: float) -> tuple[StandingModel, SetForces]:
    bank = SetForces()
    params: LegParams = LEG.model_copy(update=leg)
    return StandingModel(bank, params), bank


def run(model: StandingModel, t0_s: float, t1_s: float, phase: str = "STANCE") -> list[float]:
    """Step every 10 ms (the device's plants' rate) from t0 to t1; the worse
    knee's flexion at each step."""
    out = []
    for k in range(round(t0_s * 100), round(t1_s * 100)):
        model.step(k * 10_000, phase, ROLES, True)
        snap = model.snapshot()
        out.append(max(float(snap["knee_l_deg"]), float(snap["knee_r_deg"])))
    return out


def test_the_device_s_default_standing_model_is_the_rig_s_knee() -> None:
    hardware = load_model(HardwareProfile, DEFAULT_HARDWARE)
    world = SimWorld(hardware, plants=PlantBank({c: GiatMizrahiPlant() for c in range(1, 5)}))
    world.run_for(0.05)
    model = world.device.standing
    assert isinstance(model, StandingModel)
    assert all(isinstance(knee, Knee) for knee in model.knees)
    assert model.leg == load_model(LegParams, CONFIGS_DIR / "plant" / "leg.yaml")


def test_with_force_to_spare_the_knees_rest_on_their_stops_and_the_walker_carries_its_share() -> (
    None
):
    model, bank = model_of(**STILL)
    bank.forces = {1: 1.3 * HOLD_N, 2: 1.3 * HOLD_N}
    run(model, 0.0, 0.1, "STANDBY")
    assert model.handle_loads_n() == (0.0, 0.0), "seated: nothing on the handles"
    knees = run(model, 0.1, 10.0)
    assert max(knees) <= 0.1 and not any(model.buckled.values()), max(knees)
    left, right = model.handle_loads_n()
    assert left == pytest.approx(ARMS_N / 2) and right == pytest.approx(ARMS_N / 2)


def test_a_knee_too_weak_for_its_load_gives_the_arms_push_and_at_0_n_it_buckles() -> None:
    model, bank = model_of(**STILL)
    bank.forces = {1: 1.3 * HOLD_N, 2: 1.3 * HOLD_N}
    run(model, 0.0, 2.0)
    bank.forces = {1: 0.0, 2: 1.3 * HOLD_N}
    knees = run(model, 2.0, 2.2)
    assert knees[-1] > 0.5, "the unheld knee flexes"
    assert sum(model.handle_loads_n()) == pytest.approx(ARMS_N), "the arms' delay: no push yet"
    knees = run(model, 2.2, 5.0)
    assert sum(model.handle_loads_n()) > 1.5 * ARMS_N, "the arms push on the walker"
    assert model.buckled == {"l": True, "r": False}, "too weak even with the arms' push"
    snap = model.snapshot()
    assert snap["buckled_l"] == 1 and float(snap["knee_l_deg"]) > LEG.buckle_angle_deg


def test_a_knee_a_little_too_weak_gives_a_few_degrees_until_the_arms_catch_it() -> None:
    model, bank = model_of(**STILL)
    bank.forces = {1: 1.3 * HOLD_N, 2: 1.3 * HOLD_N}
    run(model, 0.0, 2.0)
    bank.forces = {1: 0.9 * HOLD_N, 2: 1.3 * HOLD_N}
    knees = run(model, 2.0, 12.0)
    # Measured: 5.8 deg at most, then held at 3.4 deg with the arms putting
    # 0.73 of body weight on the walker (the share is 0.3; they can 0.8).
    assert 2.0 < max(knees) < 10.0 and 2.0 < knees[-1] < 5.0, (max(knees), knees[-1])
    assert not any(model.buckled.values())
    assert 2.0 * ARMS_N < sum(model.handle_loads_n()) <= LEG.arm_max_share * WEIGHT_N


def test_the_c_posture_locks_the_knees_with_no_quadriceps_force() -> None:
    """Kralj et al. 1986: hanging forward, the centre of mass in front of the
    knees, a straight knee is locked by the body's weight."""
    model, bank = model_of(c_posture_per_min=10.0, c_posture_hold_s=600.0, spasms_per_min=0.0)
    bank.forces = {1: 1.3 * HOLD_N, 2: 1.3 * HOLD_N}
    t = 0.0
    while model.behaviour is None or model.behaviour.posture.blend < 1.0:
        run(model, t, t + 0.1)
        t = round(t + 0.1, 1)
        assert t < 120.0, "he never hung forward"
    bank.forces = {1: 0.0, 2: 0.0}
    knees = run(model, t, t + 10.0)
    assert model.hanging and max(knees) <= 0.1, max(knees)
    upright, upright_bank = model_of(**STILL)
    upright_bank.forces = {1: 0.0, 2: 0.0}
    run(upright, 0.0, 3.0)
    assert all(upright.buckled.values()), "the same knees, centre of mass behind them, give"


def test_a_swing_unloads_that_leg_and_leans_on_the_stance_side_s_handle() -> None:
    model, bank = model_of(**STILL)
    bank.forces = {1: 1.3 * HOLD_N, 2: 1.3 * HOLD_N}
    run(model, 0.0, 1.0)
    # The firmware turns the swinging leg's quadriceps off; the stance leg
    # carries twice the weight.
    bank.forces = {1: 0.0, 2: 2.6 * HOLD_N}
    knees = run(model, 1.0, 1.8, "SWING_LEFT")
    assert max(knees) <= 0.1 and not any(model.buckled.values()), "an unloaded knee holds at 0 N"
    left, right = model.handle_loads_n()
    assert left == pytest.approx(0.25 * ARMS_N) and right == pytest.approx(0.75 * ARMS_N)
    bank.forces = {1: 1.3 * HOLD_N, 2: 1.3 * HOLD_N}
    run(model, 1.8, 2.0)
    left, right = model.handle_loads_n()
    assert 0.25 * ARMS_N < left < 0.5 * ARMS_N, "the landing leg takes its half over 0.4 s"
    run(model, 2.0, 2.4)
    assert model.handle_loads_n() == pytest.approx((ARMS_N / 2, ARMS_N / 2))


def test_a_stand_unloaded_by_a_sit_down_starts_straight_and_the_buckle_stays_reported() -> None:
    model, bank = model_of(**STILL)
    run(model, 0.0, 3.0)
    assert all(model.buckled.values())
    run(model, 3.0, 3.5, "SIT_DOWN")
    assert model.handle_loads_n() == (0.0, 0.0)
    bank.forces = {1: 1.3 * HOLD_N, 2: 1.3 * HOLD_N}
    knees = run(model, 3.5, 5.0)
    assert max(knees) <= 0.1 and model.stands == 2
    assert model.snapshot()["buckled_l"] == 1, "a buckle is reported from then on"


def test_the_same_steps_give_the_same_knees() -> None:
    def once() -> list[float]:
        model, bank = model_of()
        bank.forces = {1: 1.05 * HOLD_N, 2: 0.95 * HOLD_N}
        return run(model, 0.0, 20.0)

    assert once() == once()


def test_a_leg_file_with_the_retired_reflex_and_hip_keys_still_loads(tmp_path: Path) -> None:
    """The old leg model's flexion reflex and hip went with it; a file that
    still has their keys loads as if it had not."""
    data = LEG.model_dump() | {
        "reflex_gain": 1.0,
        "reflex_clearance_m": 0.06,
        "reflex_min_clearance_m": 0.02,
        "habituation_per_swing": 0.04,
        "habituation_recovery_s": 90.0,
        "hip_moment_arm_m": 0.06,
        "trunk_offset_m": 0.03,
    }
    assert set(data) - set(LEG.model_dump()) == RETIRED_KEYS
    path = tmp_path / "leg.yaml"
    path.write_text(yaml.safe_dump(data))
    assert load_leg(str(path)) == LEG
    with pytest.raises(ValueError, match="reflex_gian"):
        LegParams.model_validate(LEG.model_dump() | {"reflex_gian": 1.0})
