from __future__ import annotations

import numpy as np

from sim.plant.base import PulseTrain
from sim.plant.ding import DingPlant
from tests.plant_reference import ding_reference


def test_reproduces_the_published_model_without_fatigue_or_mapping() -> None:
    pulses = np.concatenate([np.arange(0, 0.5, 1 / 33), 0.6 + np.arange(0, 0.4, 1 / 12.5)])
    t_out = np.linspace(0.002, 1.5, 750)
    plant = DingPlant(fatigue=False, intensity_mapping=False)
    ours = plant.simulate(PulseTrain.full_activation(pulses), t_out).force_n
    ref = ding_reference(plant.params, pulses, t_out, fatigue=False)
    assert np.max(np.abs(ours - ref)) / ref.max() < 2e-5


def test_fatigue_terms_match_the_published_equations() -> None:
    pulses = np.arange(0, 20, 1 / 30)
    t_out = np.linspace(0.01, 20, 400)
    plant = DingPlant(fatigue=True, intensity_mapping=False)
    ours = plant.simulate(PulseTrain.full_activation(pulses), t_out).force_n
    ref = ding_reference(plant.params, pulses, t_out, fatigue=True)
    assert np.max(np.abs(ours - ref)) / ref.max() < 1e-4
    assert ours[-1] < 0.95 * ours.max(), "20 s of tetanus fatigues the model"


def test_intensity_mapping_follows_hmed_2018() -> None:
    plant = DingPlant()
    lam = plant.intensity_factor(np.array([63.1, 200.0, 0.0, np.nan]))
    assert lam[0] == np.float64(0.586 * 0.833)
    assert abs(lam[1] - 0.586 * (np.tanh(0.026 * (200 - 63.1)) + 0.833)) < 1e-12
    assert lam[2] == 0.0, "clipped: no negative force at 0 mA"
    assert lam[3] == 1.0, "no current given: full activation"
    t = np.arange(0, 1, 1 / 30)
    low = DingPlant().simulate(PulseTrain.train(0, 1, 30, 40, 300), np.array([1.0])).force_n
    high = DingPlant().simulate(PulseTrain.train(0, 1, 30, 150, 300), np.array([1.0])).force_n
    assert 0 < low[0] < high[0]
    assert len(t) == 30
