"""The walker handles' load cells over the link (issue 26, item 3): the
HandleLoad codec, the virtual device's cells on its standing model, and the
host loop feeding them to the standing controller, in simulated time on the
in-memory link (tests/sim_world.py)."""

from __future__ import annotations

import itertools
import subprocess
import sys
from collections.abc import Callable, Iterator

import pytest
from hypothesis import given
from hypothesis import strategies as st

from control.loop import HostLoop
from control.stance_control import HandleReading, StanceReading
from control.walker_fsm import WalkerState
from hal.catalog import load_catalog
from hal.config_loader import load_model
from hal.configs import CONFIGS_DIR
from hal.e2e import seal
from hal.errors import E2ECrcError, FrameLengthError, SignalDecodeError
from hal.handle_load import (
    MAX_LOAD_N,
    NO_READING_N,
    HandleCell,
    HandleLoads,
    LoadCellState,
    loads_of,
    signals_of,
)
from hal.profile import HardwareProfile
from hal.protocol import Control, Handle
from hal.walker import RawInput, ScriptedSource
from sim.handle_cells import HandleLoadCells
from sim.plant.giat import GiatMizrahiPlant
from sim.plant.leg import load_leg
from sim.plant_bank import PlantBank
from sim.standing_model import StandingModel
from stimulator.clients.client import StimulatorClient
from stimulator.prescription.patient import PatientProfile, channel_plans, load_patient
from stimulator.runtime.demo import DEFAULT_HARDWARE
from stimulator.runtime.handle_input import handle_load_n, handle_reading
from stimulator.runtime.stance_setup import on_both_quads, stance_control_for
from tests.firmware_driver import wire_frames
from tests.sim_world import SimWorld
from tests.walker_fixtures import FAST

catalog = load_catalog()
FRAME_ID = catalog.frame_id("HandleLoad")
HARDWARE = load_model(HardwareProfile, DEFAULT_HARDWARE)
CALIBRATED_PATIENT = CONFIGS_DIR / "patients" / "demo-patient.yaml"
LEG = load_leg()
ARMS_N = LEG.body_mass_kg * 9.81 * LEG.walker_share  # what the walker carries
SESSION = 0xC0FFEE42

counts = st.integers(0, round(MAX_LOAD_N / 0.5))
cells = st.one_of(
    counts.map(lambda n: HandleCell.reading(n * 0.5)),
    st.sampled_from([LoadCellState.ABSENT, LoadCellState.FAULT]).map(HandleCell.none),
)


# ------------------------------------------------------------------ codec
@given(cells, cells, st.integers(0, 2**32 - 1), st.one_of(st.none(), st.integers(0, 2**32 - 1)))
def test_handle_loads_round_trip(
    left: HandleCell, right: HandleCell, freshness: int, session: int | None
) -> None:
    loads = HandleLoads(left, right)
    frame_id, packed = catalog.pack("HandleLoad", signals_of(loads))
    data = seal(frame_id, packed, freshness, session)
    assert loads_of(catalog.unpack(frame_id, data, freshness).signals) == loads


def _frame(signals: dict[str, float | int], counter: int = 3) -> bytes:
    frame_id, packed = catalog.pack("HandleLoad", signals, strict=False)
    return seal(frame_id, packed, counter, None)


GOOD = {"left_n": 200.0, "left_state": 0, "right_n": 190.5, "right_state": 0}


def test_a_frame_of_the_wrong_length_or_crc_is_refused() -> None:
    data = _frame(GOOD)
    with pytest.raises(FrameLengthError, match="HandleLoad: 7 bytes, expected 8"):
        catalog.decode(FRAME_ID, data[:7])
    flipped = bytes([data[0], data[1], data[2] ^ 0x04, *data[3:]])
    with pytest.raises(E2ECrcError, match="HandleLoad: end-to-end CRC mismatch"):
        catalog.decode(FRAME_ID, flipped)


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"left_n": 1000.5}, "left_n 1000.5 N outside 0-1000 N"),
        ({"right_n": NO_READING_N}, "right_n 1023.5 N outside 0-1000 N"),
        ({"right_state": 3}, "right_state 3 undefined"),
        ({"left_state": 2}, "left_n 200 N with left_state fault (no reading is 1023.5)"),
        ({"right_state": 1, "right_n": 0.0}, "right_n 0 N with right_state absent"),
    ],
)
def test_an_out_of_range_or_inconsistent_load_is_a_malformed_frame(
    change: dict[str, float], words: str
) -> None:
    decoded = catalog.decode(FRAME_ID, _frame(GOOD | change))
    with pytest.raises(SignalDecodeError, match=words.replace("(", r"\(").replace(")", r"\)")):
        loads_of(decoded.signals)


def test_the_device_side_refuses_a_load_outside_the_cell_s_range() -> None:
    with pytest.raises(ValueError, match=r"left handle: 1000\.5 N outside 0-1000 N"):
        signals_of(HandleLoads(HandleCell.reading(1000.5), HandleCell.reading(0.0)))
    with pytest.raises(ValueError, match="absent or faulted"):
        HandleCell.none(LoadCellState.OK)


# ------------------------------------------------------- the device's cells
class Fixed:
    def __init__(self, left_n: float, right_n: float) -> None:
        self.loads = (left_n, right_n)

    def handle_loads_n(self) -> tuple[float, float]:
        return self.loads


def test_the_cells_sample_every_20_ms_with_seeded_noise_and_report_a_fault() -> None:
    def run(cells: HandleLoadCells) -> list[HandleLoads]:
        out = []
        for now_us in range(0, 2_000_000, 1_000):
            signals = cells.sample(now_us, Fixed(150.0, 250.0))
            if signals is not None:
                out.append(loads_of(signals))
        return out

    a, b = run(HandleLoadCells(seed=7)), run(HandleLoadCells(seed=7))
    assert a == b and len(a) == 100, "50 Hz, deterministic"
    lefts = [x.left.force_n for x in a if x.left.force_n is not None]
    mean = sum(lefts) / len(lefts)
    sd = (sum((v - mean) ** 2 for v in lefts) / (len(lefts) - 1)) ** 0.5
    assert abs(mean - 150.0) < 1.5 and 3.5 < sd < 6.5, (mean, sd)
    faulted = HandleLoadCells(seed=7)
    faulted.fail("r")
    seen = run(faulted)
    assert all(x.right == HandleCell.none(LoadCellState.FAULT) for x in seen)
    assert [x.left for x in seen] == [x.left for x in a], "the other cell reads on, unchanged"


def test_the_walker_bench_s_handles_carry_the_walker_share_and_shift_in_a_swing() -> None:
    bank = PlantBank({1: GiatMizrahiPlant(), 2: GiatMizrahiPlant(), 3: GiatMizrahiPlant()})
    model = StandingModel(bank)
    roles = {"quad_l": 1, "quad_r": 2, "peroneal_l": 3}
    model.step(0, "STANDBY", roles, True)
    assert model.handle_loads_n() == (0.0, 0.0), "seated: nothing on the handles"
    model.step(100_000, "STANCE", roles, True)
    left, right = model.handle_loads_n()
    assert left == pytest.approx(ARMS_N / 2) and right == pytest.approx(ARMS_N / 2)
    model.step(200_000, "SWING_LEFT", roles, True)
    left, right = model.handle_loads_n()
    assert left + right == pytest.approx(ARMS_N)
    assert right == pytest.approx(0.75 * ARMS_N), "leaning on the stance side"


# --------------------------------------------------- device and host, sim time
def press(t: float, handle: Handle, control: Control, hold: float = 0.1) -> list[RawInput]:
    return [RawInput(t, handle, control, True), RawInput(t + hold, handle, control, False)]


def _patient() -> PatientProfile:
    """The demo patient (calibrated, with a standing set-up) with the mass
    and walker share of the walker bench's patient (its own, today)."""
    patient = load_patient(str(CALIBRATED_PATIENT))
    data = patient.model_dump()
    data["standing"] |= {"body_mass_kg": LEG.body_mass_kg, "walker_share": LEG.walker_share}
    return PatientProfile.model_validate(data)


@pytest.fixture
def world() -> Iterator[SimWorld]:
    plants = PlantBank({c: GiatMizrahiPlant() for c in range(1, 5)})
    world = SimWorld(HARDWARE, plants=plants)
    world.device.handle_cells = HandleLoadCells(seed=3)
    yield world


def _loop(world: SimWorld, controlled: bool) -> HostLoop:
    patient = _patient()
    stim = world.open_client()
    loop = world.host_loop(stim, channel_plans(patient), FAST)
    loop.program_device()
    if controlled:
        kinds = on_both_quads(patient, ["handle_load"])
        choice = stance_control_for(patient, kinds, "feedforward_feedback", loop.program.limits)
        assert choice.control is not None, choice.summary
        assert "on handle_load" in choice.summary, choice.summary
        loop.stance = choice.control

        def readings() -> list[StanceReading]:
            reading = handle_reading(stim)
            return [] if reading is None else [reading]

        loop.stance_sensors = readings
    return loop


def _run(world: SimWorld, loop: HostLoop, until: Callable[[HostLoop], bool]) -> None:
    world.clock.attach_loop(loop)
    try:
        assert world.clock.run_until(lambda: until(loop), 60.0)
    finally:
        world.clock.detach_loop()


def _client(loop: HostLoop) -> StimulatorClient:
    assert isinstance(loop.stim, StimulatorClient)
    return loop.stim


def test_the_host_reads_the_device_s_handle_loads_as_the_patient_stands_and_steps(
    world: SimWorld,
) -> None:
    loop = _loop(world, controlled=False)
    stim = _client(loop)
    loop.script = ScriptedSource(
        sorted(press(0.2, Handle.RIGHT, Control.RUN) + press(2.0, Handle.LEFT, Control.SWING),
               key=lambda r: r.t_s)
    )  # fmt: skip
    seen: dict[WalkerState, list[tuple[float, float, float]]] = {}
    entered: dict[WalkerState, float] = {}  # the present state only: since when
    last_rx: list[int] = [0]

    def until(h: HostLoop) -> bool:
        if h.state not in entered:
            entered.clear()
            entered[h.state] = h.now_s()
        report = stim.handle_loads()
        if report is not None and report.host_rx_ns != last_rx[0]:
            last_rx[0] = report.host_rx_ns
            left, right = report.loads.left.force_n, report.loads.right.force_n
            assert left is not None and right is not None
            since = h.now_s() - entered[h.state]
            seen.setdefault(h.state, []).append((since, left, right))
        return h.now_s() > 2.6

    _run(world, loop, until)
    # The host sees a phase change a little after the device (and a
    # landing leg takes its half back over 0.4 s): the first samples of a
    # phase may still be the last one's.
    stance = [(lt, rt) for since, lt, rt in seen[WalkerState.STANCE] if since > 0.5]
    swing = [(lt, rt) for since, lt, rt in seen[WalkerState.SWING_LEFT] if since > 0.15]
    assert len(stance) > 30 and len(swing) >= 5, (len(stance), len(swing))
    seated = seen[WalkerState.STANDBY]
    assert seated and all(lt < 20 and rt < 20 for _s, lt, rt in seated), "seated: noise only"
    # 5 N noise per sample: every sample within 4 SD of the truth.
    for left, right in stance:
        assert abs(left - ARMS_N / 2) < 20 and abs(right - ARMS_N / 2) < 20, (left, right)
    for left, right in swing:
        assert abs(left - 0.25 * ARMS_N) < 20 and abs(right - 0.75 * ARMS_N) < 20, (left, right)
    assert stim.link.counters["handle_load_refused"] == 0
    shown = handle_load_n(stim)
    assert shown is not None and set(shown) == {"l", "r"}
    stim.close()


def test_a_malformed_handle_load_is_refused_and_changes_nothing(world: SimWorld) -> None:
    loop = _loop(world, controlled=False)
    stim = _client(loop)
    world.device.handle_cells = None  # only the frame below from now on
    fw = world.device.firmware
    good = fw.seal("HandleLoad", GOOD)
    for frame in wire_frames(good):  # with its DeviceAuthenticator, as the wire has it
        world.device.transport.send(*frame)
    world.run_for(0.05)
    before = stim.handle_loads()
    assert before is not None and before.loads == loads_of(GOOD)
    bad = fw.seal("HandleLoad", GOOD | {"left_n": 1010.0})
    for frame in wire_frames(bad):
        world.device.transport.send(*frame)
    world.run_for(0.05)
    assert stim.handle_loads() == before
    assert stim.link.counters["handle_load_refused"] == 1
    stim.close()


def test_the_controller_stands_on_the_handle_loads_and_falls_back_without_a_step_on_a_fault(
    world: SimWorld,
) -> None:
    loop = _loop(world, controlled=True)
    stim = _client(loop)
    loop.script = ScriptedSource(press(0.2, Handle.RIGHT, Control.RUN))
    cells = world.device.handle_cells
    assert cells is not None and loop.stance is not None
    stance = loop.stance

    _run(world, loop, lambda h: h.state is WalkerState.STANCE and h.now_s() > 4.0)
    status = stance.status()["channels"]
    assert isinstance(status, dict)
    for ch in ("1", "2"):
        assert status[ch]["sensors"] == ["handle_load"]
        assert status[ch]["active"] and status[ch]["mode"] != "programme (sensors lost)"
    # The loads it got are the nominal ones within noise: the ratio of the
    # leg's load to the set-up's stays near 1, and it was read (moved off 1).
    ratios = [q.controller.load_ratio for q in stance.quads.values()]
    assert all(0.9 < r < 1.1 and r != 1.0 for r in ratios), ratios
    n = len(loop.timeline)
    cells.fail("l")
    _run(world, loop, lambda h: h.now_s() > 7.0)
    assert loop.state is WalkerState.STANCE
    status = stance.status()["channels"]
    assert isinstance(status, dict)
    assert status["1"]["mode"] == "programme (sensors lost)"
    assert any("no handle_load reading" in e["detail"] for e in loop.events)
    rows = list(loop.timeline)[n - 1 :]
    rate = stance.settings.fallback_rate_ma_per_s
    for a, b in itertools.pairwise(rows):
        for quad in (1, 2):
            step = abs(b.commanded_ma[quad] - a.commanded_ma[quad])
            assert step <= rate * (b.t_s - a.t_s) + 0.5, (a, b)
    stim.close()


def test_a_handle_without_its_reading_is_no_handle_load() -> None:
    """One handle alone cannot give the leg's share: nothing is delivered."""
    patient = _patient()
    choice = stance_control_for(patient, on_both_quads(patient, ["handle_load"]), None)
    assert choice.control is not None
    HandleReading(120.0, None).deliver(choice.control, 1.0)
    assert all(q.last_reading_s is None for q in choice.control.quads.values())
    HandleReading(120.0, 110.0).deliver(choice.control, 1.0)
    assert all(q.last_reading_s == 1.0 for q in choice.control.quads.values())


def test_without_the_patient_s_mass_the_handle_loads_are_not_used() -> None:
    data = load_patient(str(CALIBRATED_PATIENT)).model_dump()
    data["standing"] |= {"body_mass_kg": None, "walker_share": None}
    patient = PatientProfile.model_validate(data)
    choice = stance_control_for(patient, on_both_quads(patient, ["emg", "handle_load"]), None)
    assert choice.control is not None and choice.control.sensors == ["emg"]
    assert "handle loads not used: the profile's standing: setup has no body_mass_kg" in (
        choice.summary
    )


def test_a_device_with_load_cells_and_no_patient_is_refused_in_one_line() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "sim.device_main", "--serial", "pty", "--handle-loads"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.strip() == "fes device: --handle-loads needs --plant (a patient to stand on)"


def test_the_embedded_stimulator_has_load_cells_on_its_handles_when_asked() -> None:
    """``fes demo``'s device (sim:serial?plant=1&handles=1): its handles carry
    load cells, as an instrumented walker's do, so the demo's standing
    controller reads them; without a patient there is nothing to weigh."""
    from hal.errors import AddressError
    from hal.link import LinkSettings
    from sim.backend import open_sim_transport

    transport = open_sim_transport("serial?plant=1&handles=1", LinkSettings())
    try:
        assert isinstance(transport.device.handle_cells, HandleLoadCells)
    finally:
        transport.close()
    plain = open_sim_transport("serial?plant=1", LinkSettings())
    try:
        assert plain.device.handle_cells is None
    finally:
        plain.close()
    with pytest.raises(AddressError, match=r"handles=1 needs plant=1 \(a patient to stand on\)"):
        open_sim_transport("serial?handles=1", LinkSettings())
