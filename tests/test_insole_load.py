"""Issue 26: pressure insoles, one per foot, as a sensor a patient can wear.
The rig reads the load each leg carries; the standing controller's target
follows it against the set-up's assumed load (lighter and heavier: an insole
weighs the leg itself, unlike the handles' guess of its share)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from control.standing import GRAVITY, LoadSettings, NominalLeg, SensorFrame, StandingController
from hal.config_loader import ConfigError
from sim.bench_muscle import LegTruth
from stimulator.evaluate import evaluation as E
from tests.standing_leg import MODEL, controller, one_sensor_scenario, stand

LEG_N = 70.0 * GRAVITY * 0.6 * 0.5  # the set-up's load on one leg


def test_the_target_follows_the_load_the_insole_weighs_both_ways() -> None:
    c = controller(["insole_load"])
    nominal = c.nominal_target_n
    assert stand(c, 0.0, 2.0, SensorFrame(insole_n=LEG_N)) == pytest.approx(nominal, rel=1e-3)
    assert stand(c, 2.0, 4.0, SensorFrame(insole_n=1.3 * LEG_N)) == pytest.approx(
        1.3 * nominal, rel=0.01
    )
    # Lighter: lowered, to the insole's floor at most.
    lighter = stand(c, 4.0, 6.0, SensorFrame(insole_n=0.7 * LEG_N))
    assert lighter == pytest.approx(0.7 * nominal, rel=0.01)
    floor = LoadSettings().insole_min_ratio
    assert stand(c, 6.0, 8.0, SensorFrame(insole_n=0.2 * LEG_N)) == pytest.approx(
        floor * nominal, rel=0.01
    )


def test_the_insole_is_believed_before_the_handles_guess() -> None:
    """Both fitted: the handles' share of the leg comes from an arm coupling
    the controller can only assume; the insole weighs it."""
    c = controller(["insole_load", "handle_load"])
    half = 70.0 * GRAVITY * 0.4 / 2
    # The handles say the walker takes less (a heavier leg); the insole
    # says the leg carries what the set-up assumed: the insole wins.
    frame = SensorFrame(handle_n=0.5 * half, other_handle_n=0.5 * half, insole_n=LEG_N)
    assert stand(c, 0.0, 3.0, frame) == pytest.approx(c.nominal_target_n, rel=1e-3)


@pytest.mark.parametrize("reading", [None, float("nan"), 0.0, -50.0, 10.0 * LEG_N])
def test_a_missing_or_implausible_insole_reading_leaks_back_without_a_step(
    reading: float | None,
) -> None:
    """A foot off the insole (0), a broken cable (None, NaN) or a reading no
    leg can carry: the target keeps what it had and returns to the set-up's
    over ``hold_s``, never a step."""
    c = controller(["insole_load"])
    raised = stand(c, 0.0, 2.0, SensorFrame(insole_n=1.3 * LEG_N))
    c.step(2.0, SensorFrame(insole_n=reading))
    assert c.target_n == pytest.approx(raised, rel=0.02), "no step"
    later = stand(c, 2.05, 40.0, SensorFrame(insole_n=reading))
    assert later == pytest.approx(c.nominal_target_n, rel=0.02)


def test_the_insole_load_needs_the_body_mass() -> None:
    with pytest.raises(ValueError, match="body mass"):
        StandingController(
            MODEL, NominalLeg.measured(150.0), 220.0, "feedforward_feedback", ["insole_load"]
        )


def test_the_scenario_takes_an_insole_with_the_load_sensors_keys(tmp_path: Path) -> None:
    sc = one_sensor_scenario(
        tmp_path,
        {"kind": "insole_load", "noise_sd_pct": 5, "bias_pct": 3, "delay_ms": 20,
         "dropout_rate_per_min": 1},
    )  # fmt: skip
    assert sc.sensors[0].kind == "insole_load"
    with pytest.raises(ConfigError, match="noise_sd_deg"):
        one_sensor_scenario(tmp_path, {"kind": "insole_load", "noise_sd_deg": 0.3})
    with pytest.raises(ConfigError, match="grams"):
        one_sensor_scenario(tmp_path, {"kind": "insole_load", "grams": 3})


def test_the_rig_weighs_each_leg_while_he_stands_and_nothing_seated(tmp_path: Path) -> None:
    sc = one_sensor_scenario(tmp_path, {"kind": "insole_load"})
    bench = E._bench(sc)
    rig = E.scenario_rig(sc, bench, 0, 1, "use")
    seated = rig.pulse(0.0, (150.0, 150.0))
    assert [r["insole_load"] for r in seated.readings] == [0.0, 0.0]
    rig.standing = True
    rig.set_load(0.4, 0.6, 5.0)  # 60 % of what the walker does not take on the left
    for k in range(40):
        step = rig.pulse(0.05 * (k + 1), (180.0, 180.0))
    left, right = (r["insole_load"] for r in step.readings)
    assert left is not None and right is not None
    for reading, truth in zip((left, right), step.truth, strict=True):
        assert isinstance(truth, LegTruth) and reading == pytest.approx(truth.load_n)
    assert left > right > 0.0


# ------------------------------------------------------------ in the product
def _patient(with_mass: bool = True) -> Any:
    from stimulator.prescription.patient import PatientProfile, load_patient
    from tests.test_handle_load_link import CALIBRATED_PATIENT, LEG

    data = load_patient(str(CALIBRATED_PATIENT)).model_dump()
    if with_mass:
        data["standing"] |= {"body_mass_kg": LEG.body_mass_kg, "walker_share": LEG.walker_share}
    else:
        data["standing"] |= {"body_mass_kg": None, "walker_share": None}
    return PatientProfile.model_validate(data)


def test_the_stance_control_gives_each_quadriceps_its_own_foot_s_insole() -> None:
    from control.stance_control import InsoleReading
    from stimulator.runtime.stance_setup import on_both_quads, stance_control_for

    patient = _patient()
    choice = stance_control_for(patient, on_both_quads(patient, ["insole_load"]), None)
    assert choice.control is not None and "on insole_load" in choice.summary, choice.summary
    quads = {q.side: q for q in choice.control.quads.values()}
    InsoleReading("l", 412.0).deliver(choice.control, 1.0)
    assert quads["l"].last_reading_s == 1.0 and quads["r"].last_reading_s is None
    assert quads["l"]._pending == {"insole_n": 412.0} and not quads["r"]._pending
    InsoleReading("r", float("nan")).deliver(choice.control, 1.1)
    assert quads["r"].last_reading_s is None, "a NaN is no reading"


def test_without_the_patient_s_mass_the_insoles_are_not_used() -> None:
    from stimulator.runtime.stance_setup import on_both_quads, stance_control_for

    patient = _patient(with_mass=False)
    choice = stance_control_for(patient, on_both_quads(patient, ["emg", "insole_load"]), None)
    assert choice.control is not None and choice.control.sensors == ["emg"]
    assert "insoles not used: the profile's standing: setup has no body_mass_kg" in (choice.summary)


def test_the_bench_s_standing_model_weighs_each_leg_only_while_he_stands() -> None:
    from sim.plant.giat import GiatMizrahiPlant
    from sim.plant_bank import PlantBank
    from sim.standing_model import StandingModel

    model = StandingModel(PlantBank({c: GiatMizrahiPlant() for c in (1, 2)}))
    assert model.leg_loads_n() == (0.0, 0.0), "seated"
    roles = {"quad_l": 1, "quad_r": 2}
    for k in range(1, 40):
        model.step(k * 50_000, "STANCE", roles, True)
    left, right = model.leg_loads_n()
    # Unstimulated, the knees give and the arms take what they can: whatever
    # the share, the feet and the handles carry the body between them.
    weight = model.leg.body_mass_kg * GRAVITY
    assert left > 0 and right > 0
    assert left + right + sum(model.handle_loads_n()) == pytest.approx(weight, rel=1e-6)
