"""The plant's real-time API driven by the virtual stimulator's own pulses."""

from __future__ import annotations

import time
import uuid

import can

from hal.can_transport import CanFrameTransport
from sim.device_runner import DeviceRunner
from sim.plant.giat import GiatMizrahiPlant
from sim.plant_bank import PlantBank
from stimulator.clients.client import StimulatorClient
from tests.safety_configs import standard_config
from tests.waiting import eventually


def test_device_pulses_drive_the_muscle() -> None:
    channel = f"plant-{uuid.uuid4().hex[:6]}"
    bank = PlantBank({1: GiatMizrahiPlant(), 2: GiatMizrahiPlant()})
    device = DeviceRunner(
        CanFrameTransport(can.Bus(interface="virtual", channel=channel)), plants=bank
    ).start()
    try:
        with StimulatorClient.open(f"can:virtual:{channel}") as stim:
            stim.write_safety_config(standard_config())
            stim.set_ceiling(1, 250)
            stim.arm()
            time.sleep(0.2)
            assert bank.force_n(1) == 0.0
            stim.set_channel(1, current_ma=200, pulse_width_us=300, frequency_hz=30)
            # Waits on the muscle, not fixed sleeps (0.8 s and 0.6 s): a
            # starved device delivers the same pulses later, not others.
            assert eventually(lambda: bank.force_n(1) > 300, 10.0), "tetanus on channel 1"
            loaded = bank.force_n(1)
            assert bank.force_n(2) == 0.0, "channel 2 was never stimulated"
            stim.set_channel(1, current_ma=0)
            assert eventually(lambda: bank.force_n(1) < 0.1 * loaded, 10.0), (
                "relaxes when the device stops"
            )
    finally:
        device.close()


def test_a_late_pulse_is_counted_not_fatal() -> None:
    bank = PlantBank({1: GiatMizrahiPlant()})
    bank.advance(50_000, force=True)
    bank.on_pulse(1, 40_000, 150.0, 300.0)
    assert bank.late_pulses == 1
    bank.advance(100_000, force=True)
    assert bank.force_n(1) > 0
