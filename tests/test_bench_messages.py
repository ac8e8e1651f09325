"""The HIL bench's conversation with its bench plant (hal.bench_messages):
typed both ways, each end refusing a line it cannot read with a log line
naming what was wrong, nothing acted on in part."""

from __future__ import annotations

import io
import json
import logging
import time

import pytest

from hal import bench_messages as bench
from hal import ipc_messages as wire
from sim.bench_plant import BenchPlant, StdinPulses, _take
from stimulator.benches.hil_bench import _Lines

FROM_PLANT: list[bench.FromPlant] = [
    bench.PlantReady("pulsesync", "device", None),
    bench.PlantReady("capture:x.wav", "capture", 2.5),
    bench.PlantError("no such capture file: x.wav"),
    bench.RigSensors(1.25, {1: 120.5, 2: 0.0}, {"l": 3.5, "r": 0.0}, {"l": False, "r": True}),
    bench.DeliveredPulse(2, 10.02, 120.0, 250.0),
    bench.DeliveredPulse(1, 10.0, 80.0, None),
]
TO_PLANT: list[bench.ToPlant] = [bench.WalkerPhase("STANCE"), bench.PulseSync(1, 4.5, 100.0, 300.0)]


@pytest.mark.parametrize("msg", FROM_PLANT, ids=lambda m: type(m).__name__)
def test_what_the_plant_says_reads_back_as_it_was_said(msg: bench.FromPlant) -> None:
    assert bench.FROM_PLANT.decode(wire.encode(msg)) == msg


@pytest.mark.parametrize("msg", TO_PLANT, ids=lambda m: type(m).__name__)
def test_what_the_bench_tells_the_plant_reads_back_as_it_was_said(msg: bench.ToPlant) -> None:
    assert bench.TO_PLANT.decode(wire.encode(msg)) == msg


def test_a_pulse_means_one_thing_per_conversation() -> None:
    # The loop's pulse report (device clock in µs) is not the plant's pulse.
    loop_pulse = wire.encode(wire.Pulse(1, 80.0, 10_000, 5))
    with pytest.raises(wire.IpcMessageError, match="pulse: field 't_s': missing"):
        bench.FROM_PLANT.decode(loop_pulse)
    with pytest.raises(wire.IpcMessageError, match="unknown message type"):
        bench.TO_PLANT.decode(wire.encode(bench.RigSensors(0.0, {}, {}, {})))


@pytest.mark.parametrize(
    ("line", "why"),
    [
        ("not json\n", "not JSON"),
        ('{"type": "phase", "v": 1}\n', "phase: field 'phase': missing"),
        ('{"type": "phase", "v": 1, "phase": 3}\n', "expected str"),
        ('{"type": "phase", "v": 2, "phase": "STANCE"}\n', "version 2"),
        ('{"type": "phase", "v": 1, "phase": "STANCE", "speed": 1}\n', "not a field"),
        ('{"type": "pulse", "v": 1, "channel": "1", "t_s": 0, "current_ma": 1, "width_us": null}\n',
         "field 'channel'"),
    ],
)  # fmt: skip
def test_the_plant_drops_a_line_it_cannot_read_and_says_why(
    line: str, why: str, caplog: pytest.LogCaptureFixture
) -> None:
    plant = BenchPlant({"quad_l": 1}, [1])
    source = StdinPulses()
    with caplog.at_level(logging.WARNING, logger="sim.bench_plant"):
        _take(line, plant, source)
    assert plant.phase == "STANDBY" and source.poll() == []
    assert why in caplog.text, caplog.text


def test_the_plant_takes_the_phase_and_the_device_pulses() -> None:
    plant = BenchPlant({"quad_l": 1}, [1])
    source = StdinPulses()
    _take(wire.encode(bench.WalkerPhase("STANCE")), plant, source)
    _take(wire.encode(bench.PulseSync(1, 4.5, 100.0, None)), plant, source)
    assert plant.phase == "STANCE"
    assert [(p.channel, p.t_s, p.amplitude_ma, p.width_us) for p in source.poll()] == [
        (1, 4.5, 100.0, None)
    ]


def test_a_device_pulse_report_is_refused_when_the_pulses_come_from_a_capture(
    caplog: pytest.LogCaptureFixture,
) -> None:
    plant = BenchPlant({"quad_l": 1}, [1])
    with caplog.at_level(logging.WARNING, logger="sim.bench_plant"):
        _take(wire.encode(bench.PulseSync(1, 4.5, 100.0, None)), plant, source=object())
    assert "dropped a device pulse report" in caplog.text


def test_the_bench_reads_the_plant_typed_and_counts_what_it_could_not(
    caplog: pytest.LogCaptureFixture,
) -> None:
    good: list[bench.FromPlant] = [bench.PlantReady("pulsesync", "device", None), FROM_PLANT[3]]
    bad = json.dumps({"type": "sensors", "v": 1, "t_s": 1.0}) + "\n" + "{\n"
    stream = io.StringIO("".join([wire.encode(good[0]), bad, wire.encode(good[1])]))
    with caplog.at_level(logging.WARNING, logger="stimulator.benches.hil_bench"):
        lines = _Lines(stream, bench.FROM_PLANT, "the bench plant")
        ready = lines.wait((bench.PlantReady, bench.PlantError), 5.0)
        deadline = time.monotonic() + 5.0
        while len(lines.all) < 2 and time.monotonic() < deadline:
            lines.drain()
            time.sleep(0.01)
    assert ready == good[0] and lines.all == good
    assert lines.malformed == 2
    assert "dropped a line from the bench plant: sensors: field 'buckled': missing" in caplog.text
