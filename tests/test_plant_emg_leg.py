from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from sim.plant.base import PulseTrain
from sim.plant.emg import EmgGenerator, EmgStream, EmgTruth, PulseDrive, load_emg
from sim.plant.excitation import Excitation, excitation
from sim.plant.giat import GiatMizrahiPlant

FS = 10_000


def fatiguing_drive(seconds: float = 120.0, f: float = 22.0) -> PulseDrive:
    train = PulseTrain.train(0, seconds, f, 150, 300)
    res = GiatMizrahiPlant().simulate(train, train.t_s)
    return PulseDrive.from_plant(train, res)


def _power_fit(force: np.ndarray, ptp: np.ndarray) -> tuple[float, float, float]:
    """Eq 2.2, y = a x^b, by least squares in log-log from the force peak on
    (both normalised to it, as seed 2.4): (a, b, r2)."""
    i0 = int(np.argmax(force))
    x, y = np.log(force[i0:] / force[i0]), np.log(ptp[i0:] / ptp[i0])
    b, log_a = np.polyfit(x, y, 1)
    r2 = 1 - np.sum((y - (log_a + b * x)) ** 2) / np.sum((y - y.mean()) ** 2)
    return float(np.exp(log_a)), float(b), float(r2)


def ptp_force_run(
    seconds: float, f: float, current_ma: float, fatigue: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.float64], EmgTruth]:
    train = PulseTrain.train(0, seconds, f, current_ma, 300)
    res = GiatMizrahiPlant(fatigue=fatigue).simulate(train, train.t_s)
    truth = EmgGenerator().truth(PulseDrive.from_plant(train, res))
    return train.t_s, res.force_n, truth


def test_ptp_force_power_law_emerges_as_a_fit() -> None:
    """Item 5. The seed's protocol (22 Hz, 220 mA, 3 min): PTP against force
    fits y = a x^b with b = 0.25, a = 1.01, r2 = 0.98 (seed 2.4, Fig 2.17),
    although the generator never sees the force (b was 0.5 by construction)."""
    _t, force, truth = ptp_force_run(180.0, 22.0, 220.0)
    a, b, r2 = _power_fit(force, truth.ptp_mv)
    assert 0.15 < b < 0.45 and r2 > 0.95 and a == pytest.approx(1.0, abs=0.1)


def test_mwave_is_not_computed_from_force() -> None:
    """Item 5. The same pulses on a muscle that does not fatigue give the same
    M-waves: PTP follows recruitment, potentiation and conduction only."""
    _t, force, truth = ptp_force_run(60.0, 22.0, 220.0)
    _t, fresh_force, fresh = ptp_force_run(60.0, 22.0, 220.0, fatigue=False)
    assert fresh_force[-1] > 2 * force[-1]
    np.testing.assert_allclose(fresh.ptp_mv, truth.ptp_mv)


def test_ptp_and_force_dissociate() -> None:
    """Item 5. After the 3-min run and 1 min of rest the M-wave is back to
    0.89 of its peak (K+ cleared, tau 60 s; it was 0.73 at the end of the
    run) while force is at 0.50 of fresh (metabolites): the run's own fit
    would read 0.62, 24 % too much; and at 10 Hz for 10 min PTP falls only to
    0.80 while force falls to 0.42."""
    train = PulseTrain(
        np.concatenate([np.arange(0, 180, 1 / 22), 240 + np.arange(0, 1, 1 / 22)]),
        np.full(3982, 220.0),
        np.full(3982, 300.0),
    )
    res = GiatMizrahiPlant().simulate(train, train.t_s)
    ptp = EmgGenerator().truth(PulseDrive.from_plant(train, res)).ptp_mv
    force = res.force_n
    run = train.t_s < 180
    a, b, _r2 = _power_fit(force[run], ptp[run])
    i0 = int(np.argmax(force[run]))
    after = train.t_s >= 240
    ptp_back = ptp[after][-1] / ptp[run][i0]
    force_back = force[after][-1] / force[run][i0]
    assert ptp_back > 0.8 and force_back < 0.6
    read = (ptp_back / a) ** (1 / b)
    assert read > 1.2 * force_back, "the fit would overestimate the force"
    _t, f10, t10 = ptp_force_run(600.0, 10.0, 300.0)
    assert t10.ptp_mv[-1] / t10.ptp_mv.max() > 0.75 and f10[-1] / f10.max() < 0.5


def test_early_ptp_elevation_then_decline() -> None:
    """Seed 2.4: PTP first rises above its initial value (+9 % at ~4 s:
    potentiation), then declines (to 0.71 of its peak at 3 min) as
    conduction slows, and the M-wave widens (x1.6)."""
    t, _force, truth = ptp_force_run(180.0, 22.0, 220.0)
    peak = int(np.argmax(truth.ptp_mv))
    assert truth.ptp_mv[peak] > 1.05 * truth.ptp_mv[0] and 1.0 < t[peak] < 10.0
    assert truth.ptp_mv[-1] < 0.8 * truth.ptp_mv.max(), "then declines"
    assert truth.duration_ms[-1] > 1.3 * truth.duration_ms[0], "M-wave widens"


def test_excitation_one_pulse_at_a_time_equals_the_train() -> None:
    q = load_emg()
    t = np.concatenate([np.arange(0, 20, 1 / 25), 30 + np.arange(0, 5, 1 / 25)])
    r = np.linspace(0.2, 1.0, t.size)
    pot, cv = excitation(q, t, r)
    live = Excitation(q)
    for i in range(t.size):
        assert live.pulse(float(t[i]), float(r[i])) == (pot[i], cv[i])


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
    drive = PulseDrive(*(np.zeros(0) for _ in range(6)))
    rec = EmgGenerator(seed=1).synthesize(drive, 0.0, 50_000)
    assert np.std(rec.raw_mv) * 1000 == pytest.approx(load_emg().noise_uv_rms, rel=0.05)
