"""The bench rig's sensors on Lab Streaming Layer, as a lab's own amplifiers
would publish them: a force transducer per muscle (``PREFIX-force``, N), a
goniometer per knee (``PREFIX-knee``, degrees of flexion), optionally a
pressure insole per foot (``PREFIX-insole``, the load each leg carries, N),
and an EMG
amplifier on the quadriceps (``PREFIX-emg``, mV, its suppressor triggered by
the pulses the rig saw delivered, so each pulse shows as a run of zeros the
host aligns on). The host reads them through ``hal.lsl_sensors`` and
``hal.lsl_emg``, the interfaces it uses with real ones.

The rig's times are on its pulse source's clock; ``hal.source_clock`` maps
them onto the LSL clock the way a DAQ driver stamps samples."""

from __future__ import annotations

import math

import numpy as np

from hal.lsl import pylsl
from hal.source_clock import SourceClockMap
from sim.emg_drive import PulseHistory
from sim.plant.emg import EmgGenerator, load_emg
from sim.plant_bank import PlantBank

SENSOR_RATE_HZ = 20.0
EMG_RATE_HZ = 5000.0
EMG_LAG_S = 0.06  # the EMG is made this far behind the source's clock: its pulses are known


def _outlet(
    name: str,
    kind: str,
    labels: list[str],
    rate_hz: float,
    unit: str,
    rig: dict[str, str] | None = None,
) -> pylsl.StreamOutlet:
    info = pylsl.StreamInfo(name, kind, len(labels), rate_hz, pylsl.cf_float32, name)
    chans = info.desc().append_child("channels")
    for label in labels:
        ch = chans.append_child("channel")
        ch.append_child_value("label", label)
        ch.append_child_value("unit", unit)
    if rig is not None:
        # What else the rig publishes (hal.lsl_sensors.RIG_INSOLES): a host
        # that reads it need not wait out a resolve of a stream not there.
        node = info.desc().append_child("rig")
        for key, value in rig.items():
            node.append_child_value(key, value)
    return pylsl.StreamOutlet(info)


class BenchSensorOutlets:
    def __init__(
        self,
        prefix: str,
        bank: PlantBank,
        emg_channels: list[int],
        seed: int = 0,
        insoles: bool = False,
    ) -> None:
        self.bank = bank
        self.channels = sorted(bank.plants)
        self.emg_channels = emg_channels
        self.clock = SourceClockMap()
        self.force = _outlet(
            f"{prefix}-force",
            "Force",
            [f"ch{c}_force_n" for c in self.channels],
            SENSOR_RATE_HZ,
            "N",
            rig={"insoles": "yes" if insoles else "no"},
        )
        self.knee = _outlet(
            f"{prefix}-knee",
            "Angle",
            ["knee_l_flexion_deg", "knee_r_flexion_deg"],
            SENSOR_RATE_HZ,
            "deg",
        )
        self.insole = (
            _outlet(
                f"{prefix}-insole",
                "Force",
                ["insole_l_load_n", "insole_r_load_n"],
                SENSOR_RATE_HZ,
                "N",
            )
            if insoles
            else None
        )
        self.emg = _outlet(f"{prefix}-emg", "EMG",
                           [f"ch{c}_emg_mv" for c in emg_channels], EMG_RATE_HZ, "mV")  # fmt: skip
        params = load_emg().model_copy(update={"sample_rate_hz": EMG_RATE_HZ})
        self.history = PulseHistory(params, bank)
        self.generator = EmgGenerator(params, seed=seed)
        self._emg_next: int | None = None  # next EMG sample index on the source clock
        self.pushed = {"force": 0, "knee": 0, "insole": 0, "emg_samples": 0}

    def observe(self, source_now_s: float) -> None:
        self.clock.observe(source_now_s, pylsl.local_clock())

    def on_pulse(self, channel: int, t_s: float, current_ma: float, width_us: float) -> None:
        if channel in self.emg_channels:
            self.history.add(channel, t_s, current_ma, width_us)

    def sensors(
        self,
        t_s: float,
        knee_flexion_deg: dict[str, float],
        leg_loads_n: tuple[float, float] | None = None,
    ) -> None:
        stamp = self.clock.to_local(t_s)
        self.force.push_sample([self.bank.force_n(c) for c in self.channels], stamp)
        self.knee.push_sample([knee_flexion_deg["l"], knee_flexion_deg["r"]], stamp)
        self.pushed["force"] += 1
        self.pushed["knee"] += 1
        if self.insole is not None and leg_loads_n is not None:
            self.insole.push_sample(list(leg_loads_n), stamp)
            self.pushed["insole"] += 1

    def advance_emg(self, source_now_s: float) -> None:
        upto = math.floor((source_now_s - EMG_LAG_S) * EMG_RATE_HZ)
        if self._emg_next is None:
            self._emg_next = upto
            return
        n = upto - self._emg_next
        if n <= 0 or not self.emg_channels:
            return
        t0_s = self._emg_next / EMG_RATE_HZ
        cols = [
            self.generator.synthesize(self.history.drive(c), t0_s, n).suppressed_mv
            for c in self.emg_channels
        ]
        block = np.column_stack(cols)
        # push_chunk stamps the chunk's last sample; the others back from it.
        self.emg.push_chunk(block.tolist(), self.clock.to_local(t0_s + (n - 1) / EMG_RATE_HZ))
        self._emg_next = upto
        self.pushed["emg_samples"] += n
