"""Stop 36: the knee's moment as a wearable reading (inverse statics from a
pressure insole's force and centre of pressure and a shank IMU). The rig
reads the moment the knee needs; the standing controller's holding force
follows it (over the assumed quadriceps moment arm) instead of the set-up's,
and a lost or impossible reading leaks back to the set-up's without a step."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from control.standing import MomentSettings, SensorFrame
from hal.config_loader import ConfigError
from sim.bench_muscle import LegTruth
from sim.sensors import Sensor, SensorSpec
from stimulator.evaluate import evaluation as E
from tests.standing_leg import LEG, controller, one_sensor_scenario, stand

ARM_M = LEG.quad_moment_arm_m


def test_the_holding_force_follows_the_knee_s_measured_moment() -> None:
    c = controller(["knee_moment"])
    setup = c.holding_n
    margin = c.margin
    twice = stand(c, 0.0, 2.0, SensorFrame(knee_moment_nm=2.0 * setup * ARM_M))
    assert c.holding_n == pytest.approx(2.0 * setup, rel=0.01)
    assert twice == pytest.approx(2.0 * setup * (1 + margin), rel=0.01)
    # Leaning into the C-posture: the knee needs (almost) nothing, and a
    # noisy reading below 0 is that too. Down slowly (MomentSettings.fall_s),
    # up at once: a need that rises must be met within a load change.
    c.step(2.0, SensorFrame(knee_moment_nm=-0.5))
    assert c.holding_n > 0.9 * 2.0 * setup, "not at once"
    stand(c, 2.05, 3.0, SensorFrame(knee_moment_nm=-0.5))
    assert 0.5 * setup < c.holding_n < 0.6 * 2.0 * setup, "over about a second"
    # Never below half the set-up's: a per-patient gain error that reads
    # low would otherwise stand him on too little for the whole stand
    # (training patients fell at once with a 20 % gain error, stop 36).
    stand(c, 3.0, 12.0, SensorFrame(knee_moment_nm=0.0))
    assert c.holding_n == pytest.approx(MomentSettings().min_ratio * setup, rel=0.02)
    stand(c, 9.0, 9.5, SensorFrame(knee_moment_nm=setup * ARM_M))
    assert c.holding_n == pytest.approx(setup, rel=0.02), "back up within half a second"


@pytest.mark.parametrize("reading", [None, float("nan"), -1e4, 1e4])
def test_a_lost_or_impossible_moment_leaks_back_to_the_set_up_without_a_step(
    reading: float | None,
) -> None:
    c = controller(["knee_moment"])
    setup = c.holding_n
    stand(c, 0.0, 2.0, SensorFrame(knee_moment_nm=1.5 * setup * ARM_M))
    before = c.holding_n
    c.step(2.0, SensorFrame(knee_moment_nm=reading))
    assert c.holding_n == pytest.approx(before, rel=0.02), "no step"
    stand(c, 2.05, 40.0, SensorFrame(knee_moment_nm=reading))
    assert c.holding_n == pytest.approx(setup, rel=0.02)


def test_with_the_moment_the_leg_s_load_is_not_counted_twice() -> None:
    """The moment carries the leg's load already: the insoles and handles do
    not scale the target on top of it."""
    c = controller(["knee_moment", "insole_load", "handle_load"])
    assert c.load is None
    setup = c.holding_n
    frame = SensorFrame(knee_moment_nm=setup * ARM_M, insole_n=1e3, handle_n=10.0,
                        other_handle_n=10.0)  # fmt: skip
    stand(c, 0.0, 3.0, frame)
    assert c.load_ratio == 1.0 and c.holding_n == pytest.approx(setup, rel=0.01)


def test_a_sensor_s_gain_error_is_drawn_once_and_only_when_asked() -> None:
    rng = np.random.default_rng(4)
    plain = Sensor(SensorSpec("knee_moment"), 10.0, np.random.default_rng(4))
    assert plain.gain == 1.0 and plain.read(0.0, 7.0, 0.05) == 7.0
    off = Sensor(SensorSpec("knee_moment", gain_sd_pct=20.0), 10.0, rng)
    expected = 1.0 + 0.2 * float(np.random.default_rng(4).standard_normal())
    assert off.gain == pytest.approx(expected)
    readings = [off.read(t, 7.0, 0.05) for t in (0.0, 0.05, 0.1)]
    assert readings == [pytest.approx(7.0 * expected)] * 3, "the same gain for the whole stand"
    assert SensorSpec("knee_moment", gain_sd_pct=120.0).problems() == [
        "gain_sd_pct 120: must be 0-100"
    ]


def test_the_scenario_takes_a_knee_moment_and_refuses_a_bad_gain(tmp_path: Path) -> None:
    moment = {"kind": "knee_moment", "noise_sd_pct": 10, "gain_sd_pct": 20, "delay_ms": 50}
    sc = one_sensor_scenario(tmp_path, moment)
    assert sc.sensors[0].gain_sd_pct == 20
    with pytest.raises(ConfigError, match="gain_sd_pct"):
        one_sensor_scenario(tmp_path, {"kind": "knee_moment", "gain_sd_pct": -1})


def test_the_rig_reads_the_moment_the_knee_needs_and_nothing_seated(tmp_path: Path) -> None:
    sc = one_sensor_scenario(tmp_path, {"kind": "knee_moment"})
    bench = E._bench(sc)
    rig = E.scenario_rig(sc, bench, 0, 1, "use")
    seated = rig.pulse(0.0, (150.0, 150.0))
    assert [r["knee_moment"] for r in seated.readings] == [0.0, 0.0]
    rig.standing = True
    rig.set_load(0.4, 0.6, 5.0)
    for k in range(40):
        step = rig.pulse(0.05 * (k + 1), (180.0, 180.0))
    # The moment is the holding force through the patient's own moment arm.
    arms: list[float] = []
    for reading, truth in zip((r["knee_moment"] for r in step.readings), step.truth, strict=True):
        assert isinstance(truth, LegTruth) and reading is not None and truth.holding_n > 0
        arms.append(reading / truth.holding_n)
    assert arms[0] == pytest.approx(arms[1]) and 0.03 < arms[0] < 0.08
    left, right = (r["knee_moment"] for r in step.readings)
    assert left is not None and right is not None and left > right > 0.0


def test_the_product_does_not_use_a_knee_moment_it_cannot_turn_into_a_force() -> None:
    """A profile has a measured holding force but no quadriceps moment arm:
    a knee moment offered to the product's stance control is left out, and
    the summary says why."""
    from stimulator.runtime.stance_setup import on_both_quads, stance_control_for
    from tests.test_insole_load import _patient

    patient = _patient()
    choice = stance_control_for(patient, on_both_quads(patient, ["emg", "knee_moment"]), None)
    assert choice.control is not None and choice.control.sensors == ["emg"]
    assert "knee moment not used: the profile has no quadriceps moment arm" in choice.summary
