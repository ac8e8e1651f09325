"""Lab Streaming Layer on loopback with pylsl (liblsl bundled in its wheel):
our outlets read by a plain pylsl inlet, and an EMG stream from a plain
pylsl outlet read by our source and aligned to the stimulator's pulses."""

from __future__ import annotations

import itertools
import threading
import time
import uuid
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

if TYPE_CHECKING:
    import pylsl
else:
    pylsl = pytest.importorskip("pylsl")

from control.external_emg import AlignedExternalEmg
from control.loop import HostLoop
from hal.config_loader import load_model
from hal.lsl_emg import LslEmgError, LslEmgSource
from hal.lsl_sensors import LslSensorError, open_side_by_side
from hal.profile import HardwareProfile
from stimulator.clients.client import StimulatorClient
from stimulator.prescription.patient import PatientProfile, channel_plans
from stimulator.runtime.demo import DEFAULT_HARDWARE, DEFAULT_PATIENT
from stimulator.runtime.lsl_publisher import LslPublisher, StreamIdentity, attach_lsl
from tests.walker_fixtures import FAST

# The device and the host as threads of this process, LSL discovery and clock
# alignment on real timeouts: run alone (python -m tests, phase 2).
pytestmark = pytest.mark.exclusive


@pytest.fixture(scope="module", autouse=True)
def liblsl() -> None:
    try:
        pylsl.StreamOutlet(pylsl.StreamInfo("probe", "Probe", 1, 0, pylsl.cf_float32, "probe"))
    except Exception as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"liblsl cannot start here: {exc}")


def resolve(name: str) -> pylsl.StreamInlet:
    (info,) = pylsl.resolve_byprop("name", name, timeout=5.0)
    inlet = pylsl.StreamInlet(info)
    inlet.open_stream(timeout=5.0)
    return inlet


def pull_all(inlet: pylsl.StreamInlet, expected: int) -> tuple[list[list[Any]], list[float]]:
    samples: list[list[Any]] = []
    stamps: list[float] = []
    deadline = time.monotonic() + 5.0
    while len(samples) < expected and time.monotonic() < deadline:
        got, ts = inlet.pull_chunk(timeout=0.2, max_samples=10_000)
        samples += got
        stamps += ts
    return samples, stamps


def test_publisher_pulses_telemetry_on_the_lsl_clock() -> None:
    source = f"fes-test-{uuid.uuid4().hex[:8]}"
    hardware = load_model(HardwareProfile, DEFAULT_HARDWARE)
    patient = load_model(PatientProfile, DEFAULT_PATIENT)
    with StimulatorClient.open("sim:serial", hardware) as stim:
        loop = HostLoop(stim, channel_plans(patient), FAST)
        loop.program_device()
        publisher = attach_lsl(stim, loop, source_id=source)
        pulses_in = resolve(f"{source}-pulses")
        tele_in = resolve(f"{source}-telemetry")
        device_pulses: list[tuple[int, float]] = []
        stim.on_pulse(lambda p: device_pulses.append((p.channel, p.device_time_us / 1e6)))
        # The device is driven directly (no walker timing to miss on a loaded
        # machine); the loop object only gives the publisher its state.
        stim.arm()
        for ch in (1, 2):
            stim.set_channel(ch, current_ma=40.0, pulse_width_us=300, frequency_hz=20.0)
        deadline = time.monotonic() + 30
        while len(device_pulses) < 40 and time.monotonic() < deadline:
            loop.sent_ma.update({1: 40.0, 2: 40.0})
            publisher.tick(loop, stim)
            time.sleep(0.01)
        stim.disarm()
        markers, stamps = pull_all(pulses_in, publisher.published["pulses"])
        rows, tele_stamps = pull_all(tele_in, publisher.published["telemetry"])
        received_at = pylsl.local_clock()
        desc = tele_in.info().desc().child("channels").child("channel")
        first_label = desc.child_value("label")
    # Markers pushed while the inlet's data connection was still opening can be
    # lost; the rest all arrive.
    assert len(markers) >= 0.8 * publisher.published["pulses"] >= 30
    assert markers[0][0].startswith("pulse ch")
    # Each marker carries its pulse's device time mapped by the offset the
    # publisher had then (a running minimum, so it only ever gets smaller).
    device = np.array([t for _c, t in device_pulses])
    offset = publisher.clock.to_lsl(0.0)
    lsl_t = np.array(stamps)
    nearest = np.min(np.abs(lsl_t[:, None] - (device[None, :] + offset)), axis=1)
    # Bounded by how late a pulse report reached the host when the offset was
    # taken (the running minimum): sub-millisecond on a quiet machine, tens
    # of ms on a loaded 2-core one; the bound is wide for that reason.
    assert np.max(nearest) < 0.05
    assert 0 < received_at - lsl_t[-1] < 1.0, "stamps on this host's LSL clock"
    assert first_label == "ch1_commanded_ma"
    assert len(rows) >= 5 and len(rows[0]) == 2 * 6 + 1
    assert max(r[0] for r in rows) == 40.0 and max(r[1] for r in rows) == 40.0
    assert all(b >= a for a, b in itertools.pairwise(tele_stamps))


FS = 2000.0
PERIOD_S = 0.05
OFFSET_S = 2.5  # device clock = LSL clock + 2.5 s


def test_emg_stream_is_read_corrected_and_aligned_to_the_pulses() -> None:
    name = f"amp-{uuid.uuid4().hex[:8]}"
    outlet = pylsl.StreamOutlet(pylsl.StreamInfo(name, "EMG", 2, FS, pylsl.cf_float32, name))
    source = LslEmgSource([1, 2], name=name)
    assert source.sample_rate_hz == FS and abs(source.correction_s) < 0.01  # loopback
    aligned = AlignedExternalEmg(source.pull, FS, PERIOD_S)
    forwarded: list[tuple[float, float]] = []
    currents: list[float] = []
    aligned.subscribe_pulses(lambda p: forwarded.append((p.device_time_us / 1e6, p.device_s)))
    # The loop reads each M-wave against its pulse's current (issue 26).
    aligned.subscribe_pulses(lambda p: currents.append(p.current_ma))
    rng = np.random.default_rng(3)
    t_start = pylsl.local_clock()
    chunk = int(0.1 * FS)
    blank = int(0.001 * FS)
    for k in range(30):  # 3 s of EMG, a pulse (blank) every 50 ms
        t0 = t_start + k * chunk / FS
        samples = rng.normal(0, 0.5, (chunk, 2))
        samples[samples == 0] = 1e-6
        onsets = []
        for j in range(2):
            i = int(j * PERIOD_S * FS) + 37
            samples[i : i + blank] = 0.0
            onsets.append(t0 + i / FS)
        outlet.push_chunk(samples.tolist(), t0 + (chunk - 1) / FS)
        time.sleep(0.02)
        aligned.drain()
        for onset in onsets:
            ev = SimpleNamespace(
                channel=1,
                device_time_us=round((onset + OFFSET_S) * 1e6),
                host_rx_ns=round((onset + 0.003) * 1e9),  # 3 ms link latency
                current_ma=120.0,
            )
            aligned.on_pulse(ev)
    time.sleep(0.2)
    aligned.drain()
    assert source.chunks > 0
    assert aligned.aligner is not None and aligned.aligner.locked
    assert aligned.aligner.offset_s == pytest.approx(OFFSET_S, abs=1.5 / FS)
    assert len(forwarded) >= 30 and aligned.held_pulses >= 10
    assert set(currents) == {120.0}
    errors = [abs(src_s - (dev_s - OFFSET_S)) for src_s, dev_s in forwarded]
    assert max(errors) <= 1.5 / FS, "each pulse lands on its blank in source time"


def test_no_emg_stream_is_a_clear_error() -> None:
    with pytest.raises(LslEmgError, match="no LSL stream of type 'EMG' named 'absent'"):
        LslEmgSource([1], name="absent", resolve_timeout_s=0.5)


def test_a_named_emg_stream_is_found_beside_another_amplifier() -> None:
    """A lab network with another EMG stream on it (another bench's, another
    test's): the named one is found, not "none named so" because a resolve
    by type came back with the other one alone (stop 37: the HIL bench beside
    the stance tests)."""
    other = f"other-amp-{uuid.uuid4().hex[:8]}"
    ours = f"amp-{uuid.uuid4().hex[:8]}"
    first = pylsl.StreamOutlet(pylsl.StreamInfo(other, "EMG", 2, FS, pylsl.cf_float32, other))
    time.sleep(0.5)  # the other amplifier answers resolves first
    second = pylsl.StreamOutlet(pylsl.StreamInfo(ours, "EMG", 2, FS, pylsl.cf_float32, ours))
    source = LslEmgSource([1, 2], name=ours)
    assert source.name == ours
    del first, second
    with pytest.raises(LslEmgError, match="with a quote"):
        LslEmgSource([1], name="it's", resolve_timeout_s=0.5)


def _channels(info: pylsl.StreamInfo) -> list[tuple[str, str]]:
    out = []
    ch = info.desc().child("channels").child("channel")
    while not ch.empty():
        out.append((ch.child_value("label"), ch.child_value("unit")))
        ch = ch.next_sibling("channel")
    return out


def test_streams_carry_patient_device_and_host_and_label_every_channel() -> None:
    """Issue 29: two hosts on one network no longer publish the same names
    and ids: the names carry patient and device, the source ids also the
    host and address; every channel of every stream has a label and unit
    (read back through a plain pylsl inlet)."""
    tag = uuid.uuid4().hex[:6]
    roles = {1: "quad_l", 2: "quad_r", 3: "peroneal_l"}
    ward_a = StreamIdentity(f"p{tag}-a", "mizrahi-6ch", "serial:/dev/ttyUSB0", host="ward-a")
    ward_b = StreamIdentity(f"p{tag}-b", "rehastim2", "rehastim2:/dev/ttyUSB0", host="ward-b")
    a = LslPublisher([1, 2, 3], who=ward_a, roles=roles)
    b = LslPublisher([1, 2, 3], who=ward_b, roles=roles)
    assert a.names["telemetry"] == f"fes-p{tag}-a-mizrahi-6ch-telemetry"
    assert set(a.names.values()).isdisjoint(b.names.values())
    infos = {}
    for name in (*a.names.values(), b.names["pulses"]):
        inlet = resolve(name)
        infos[name] = inlet.info(timeout=5.0)
    tele = infos[a.names["telemetry"]]
    assert tele.source_id() == (
        f"fes-host@ward-a/serial:/dev/ttyUSB0/fes-p{tag}-a-mizrahi-6ch-telemetry"
    )
    assert infos[b.names["pulses"]].source_id().startswith("fes-host@ward-b/rehastim2:")
    assert tele.desc().child_value("patient") == f"p{tag}-a"
    assert tele.desc().child("device").child_value("profile") == "mizrahi-6ch"
    assert _channels(tele) == [
        ("ch1_commanded_ma", "mA"), ("ch1_reported_ma", "mA"),
        ("ch2_commanded_ma", "mA"), ("ch2_reported_ma", "mA"),
        ("ch3_commanded_ma", "mA"), ("ch3_reported_ma", "mA"),
        ("walker_state_index", "index"),
    ]  # fmt: skip
    first = tele.desc().child("channels").child("channel")
    assert first.child_value("muscle") == "quad_L" and first.child_value("channel") == "1"
    assert _channels(infos[a.names["pulses"]]) == [("pulse", "text")]
    assert _channels(infos[a.names["mwave"]]) == [
        ("channel", "number"), ("valid", "boolean"), ("ptp", "mV"), ("fatigue_index", "ratio"),
    ]  # fmt: skip
    for info in infos.values():  # every channel: a label and a unit
        assert len(_channels(info)) == info.channel_count()
        assert all(label and unit for label, unit in _channels(info))


def _bench_outlets(prefix: str, insoles: bool) -> Any:
    from sim.bench_sensors import BenchSensorOutlets
    from sim.plant.giat import GiatMizrahiPlant
    from sim.plant_bank import PlantBank

    bank = PlantBank({c: GiatMizrahiPlant() for c in (1, 2)})
    return BenchSensorOutlets(prefix, bank, [], insoles=insoles)


def test_the_bench_s_insoles_reach_the_host_on_lsl_and_a_bench_without_them_has_none() -> None:
    """Issue 26: pressure insoles per foot, over LSL (``fes bench --insoles``):
    the host's bench-sensor reader finds the optional stream and reads each
    foot's load; a bench that publishes none is no error, only no insoles."""
    from hal.lsl_sensors import BenchSensors

    prefix = f"fes-test-{uuid.uuid4().hex[:8]}"
    outlets = _bench_outlets(prefix, insoles=True)
    sensors = BenchSensors.open(f"lsl:{prefix}", resolve_timeout_s=5.0)
    try:
        assert sensors.has_insoles
        deadline = time.monotonic() + 5.0
        reading: dict[str, Any] = {}
        while time.monotonic() < deadline and not reading.get("insole_load_n"):
            outlets.observe(time.monotonic())
            outlets.sensors(time.monotonic(), {"l": 1.0, "r": 2.0}, (310.5, 101.0))
            time.sleep(0.05)
            reading = sensors.read()
        assert reading["insole_load_n"] == {"l": 310.5, "r": 101.0}
        assert reading["knee_flexion_deg"] == {"l": 1.0, "r": 2.0}
    finally:
        sensors.close()
    bare_prefix = f"fes-test-{uuid.uuid4().hex[:8]}"
    bare = _bench_outlets(bare_prefix, insoles=False)
    without = BenchSensors.open(f"lsl:{bare_prefix}", resolve_timeout_s=5.0)
    try:
        assert not without.has_insoles and "insole_load_n" not in without.read()
        bare.sensors(time.monotonic(), {"l": 0.0, "r": 0.0}, (300.0, 300.0))  # nowhere to go
        assert bare.pushed["insole"] == 0
    finally:
        without.close()


def test_sources_open_side_by_side_and_a_failure_closes_the_ones_that_opened() -> None:
    """The host loop opens its LSL sources (force, knee, the EMG amplifier)
    at once, each seconds of network waiting: in order, together (a barrier
    every opener must reach, so one after another would deadlock), and when
    one fails the others are closed and its error raised, naming it."""
    barrier = threading.Barrier(3, timeout=10)
    closed: list[str] = []

    def opener(name: str, fails: bool = False) -> Any:
        def open_() -> str:
            barrier.wait()  # all three are open at the same time
            if fails:
                raise LslSensorError(f"no LSL stream named {name!r} within 1 s")
            return name

        return open_

    assert open_side_by_side([opener("force"), opener("knee"), opener("emg")], closed.append) == [
        "force",
        "knee",
        "emg",
    ]
    assert closed == []
    barrier.reset()
    with pytest.raises(LslSensorError, match="'knee'"):
        open_side_by_side(
            [opener("force"), opener("knee", fails=True), opener("emg")], closed.append
        )
    assert closed == ["force", "emg"]


def _raw_outlet(name: str, labels: list[str], rig: dict[str, str] | None) -> Any:
    info = pylsl.StreamInfo(name, "Force", len(labels), 20.0, pylsl.cf_float32, name)
    chans = info.desc().append_child("channels")
    for label in labels:
        chans.append_child("channel").append_child_value("label", label)
    if rig is not None:
        node = info.desc().append_child("rig")
        for key, value in rig.items():
            node.append_child_value(key, value)
    return pylsl.StreamOutlet(info)


@pytest.mark.parametrize(
    ("rig", "found"),
    [
        (None, True),  # a lab's DAQ that says nothing: looked for, found
        ({"insoles": "yes"}, True),
        ({"insoles": "no"}, False),  # the rig says none: not looked for at all
    ],
)
def test_the_rig_says_whether_it_has_insoles_and_a_source_that_does_not_is_probed(
    rig: dict[str, str] | None, found: bool
) -> None:
    """The bench's loop waited out a 1 s resolve of an insole stream at
    every start without insoles: the rig's force stream now says whether it
    publishes them (``<rig><insoles>``; sim.bench_sensors). An insole stream
    is published in every case here, so "not found" can only mean "not
    looked for", never a slow network."""
    from hal.lsl_sensors import BenchSensors

    prefix = f"fes-test-{uuid.uuid4().hex[:8]}"
    outlets = [
        _raw_outlet(f"{prefix}-force", ["ch1_force_n"], rig),
        _raw_outlet(f"{prefix}-knee", ["knee_l_flexion_deg", "knee_r_flexion_deg"], None),
        _raw_outlet(f"{prefix}-insole", ["insole_l_load_n", "insole_r_load_n"], None),
    ]
    sensors = BenchSensors.open(f"lsl:{prefix}", resolve_timeout_s=5.0)
    try:
        assert sensors.force.rig == (rig or {})
        assert sensors.has_insoles is found
    finally:
        sensors.close()
        del outlets
