from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sim.plant.base import PulseTrain
from sim.plant.emg import EmgGenerator, EmgStream, PulseDrive, load_emg
from sim.plant.giat import GiatMizrahiPlant
from sim.plant.leg import Leg

FS = 10_000


def fatiguing_drive(seconds: float = 120.0, f: float = 22.0) -> PulseDrive:
    train = PulseTrain.train(0, seconds, f, 150, 300)
    res = GiatMizrahiPlant().simulate(train, train.t_s)
    return PulseDrive.from_plant(train, res)


def test_ptp_follows_the_power_law_of_eq_2_2() -> None:
    drive = fatiguing_drive()
    truth = EmgGenerator().truth(drive)
    q = load_emg()
    late = truth.t_s > 30  # after potentiation has settled
    x = np.log(drive.force_ratio[late])
    y = np.log(
        truth.ptp_mv[late] / truth.ptp_mv[late][0] * drive.force_ratio[late][0] ** q.ptp_force_b
    )
    b, _ = np.polyfit(x, y, 1)
    assert b == pytest.approx(q.ptp_force_b, abs=0.02)


def test_early_ptp_elevation_then_decline() -> None:
    truth = EmgGenerator().truth(fatiguing_drive())
    assert truth.ptp_mv[:10].max() < truth.ptp_mv.max(), "rises above its initial value"
    assert truth.ptp_mv[-1] < 0.7 * truth.ptp_mv.max(), "then declines with fatigue"
    assert truth.duration_ms[-1] > 1.2 * truth.duration_ms[0], "M-wave widens with fatigue"


def test_artefact_residual_and_mwave_in_the_signal() -> None:
    drive = fatiguing_drive(seconds=1.0, f=22.0)
    params = load_emg().model_copy(update={"noise_uv_rms": 0.0})
    rec = EmgGenerator(params).synthesize(drive, 0.0, FS)
    k = 5
    i0 = math.ceil(drive.t_s[k] * FS)
    window = rec.suppressed_mv[i0 : i0 + int(0.04 * FS)]
    raw = rec.raw_mv[i0 : i0 + int(0.04 * FS)]
    truth_ptp = rec.truth.ptp_mv[k]
    assert raw.max() / truth_ptp > 500, "artefact ~three orders above the M-wave"
    blank = int(params.suppressor_blank_ms * FS / 1000)
    assert np.all(window[:blank] == 0.0), "suppressor blanks the pulse"
    assert window[blank] == pytest.approx(params.residual_mv, rel=0.05)
    three_ms = int(0.003 * FS)
    before_mwave = window[three_ms : int(params.mwave_latency_ms * FS / 1000)]
    assert np.all(np.abs(before_mwave) < 0.05 * params.residual_mv), "tail gone within 3 ms"
    mwave = window[int(params.mwave_latency_ms * FS / 1000) :]
    assert mwave.max() - mwave.min() == pytest.approx(truth_ptp, rel=0.05)


def test_residual_scales_with_electrode_impedance() -> None:
    drive = fatiguing_drive(seconds=0.2)
    base = load_emg().model_copy(update={"noise_uv_rms": 0.0})
    high = base.model_copy(update={"electrode_impedance_kohm": 10.0})
    i = math.ceil(drive.t_s[1] * FS) + int(base.suppressor_blank_ms * FS / 1000)
    a = EmgGenerator(base).synthesize(drive, 0.0, 2000).suppressed_mv[i]
    b = EmgGenerator(high).synthesize(drive, 0.0, 2000).suppressed_mv[i]
    assert b == pytest.approx(2 * a, rel=0.02)


def test_blocks_equal_the_batch_signal() -> None:
    drive = fatiguing_drive(seconds=2.0)
    batch = EmgGenerator(seed=3).synthesize(drive, 0.0, 2 * FS)
    stream = EmgStream(EmgGenerator(seed=3), drive)
    blocks = np.concatenate([stream.block(n).suppressed_mv for n in (137, 2000, 5000, 12863)])
    np.testing.assert_allclose(blocks, batch.suppressed_mv, atol=1e-12)


def test_noise_level() -> None:
    drive = PulseDrive(*(np.zeros(0) for _ in range(5)))
    rec = EmgGenerator(seed=1).synthesize(drive, 0.0, 50_000)
    assert np.std(rec.raw_mv) * 1000 == pytest.approx(load_emg().noise_uv_rms, rel=0.05)


# --------------------------------------------------------------------- leg
def test_knee_holds_with_enough_force_and_buckles_without() -> None:
    leg = Leg()
    hold = leg.holding_force_n(2)
    for _ in range(200):
        leg.step(0.01, 1.3 * hold, 0.5)
    assert not leg.state.buckled and leg.state.knee_flexion_rad <= 0.01
    weak = Leg()
    for _ in range(500):
        weak.step(0.01, 0.7 * hold, 0.5)
    assert weak.state.buckled, "30 % short of the holding force: buckles within 5 s"


def test_single_stance_needs_more_than_double() -> None:
    leg = Leg()
    assert leg.holding_force_n(1) == pytest.approx(2 * leg.holding_force_n(2))


def test_flexion_reflex_habituates_and_recovers() -> None:
    leg = Leg()
    lifts = []
    for _ in range(20):
        lifts.append(leg.start_swing(1.0))
        leg.end_swing()
    assert lifts[-1] < 0.5 * lifts[0]
    assert all(b <= a for a, b in itertools.pairwise(lifts))
    leg.rest(300.0)
    assert leg.start_swing(1.0) > 0.9 * lifts[0]
    leg.end_swing()
    weak = Leg()
    weak.start_swing(0.2)
    assert weak.state.steps_failed == 1, "too little peroneal recruitment: the foot drags"


def test_gluteal_hip_extension_criterion() -> None:
    leg = Leg()
    assert not leg.hip_stable(0.0)
    assert leg.hip_stable(200.0)
