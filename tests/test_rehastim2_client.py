"""Our RehaStim 2 client against the emulator (over a pty and over TCP from
another process), the host loop on it, and the profile's new section."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from control.channel_plan import device_safety_config
from control.loop import HostLoop
from hal.config_loader import ConfigError, load_model, validate_model
from hal.errors import AddressError, CommandRejected
from hal.profile import HardwareProfile
from hal.protocol import Control, DeviceState, EStopSource, Handle, Phase
from hal.safety_config import SafetyConfig
from hal.sciencemode2.commands import StimulationMode
from hal.streams import FdStream
from hal.walker import RawInput, ScriptedSource
from sim.pty_link import open_pty
from sim.rehastim2_runner import RehaStim2Runner
from stimulator.clients.open_stimulator import open_stimulator
from stimulator.clients.rehastim2_client import NoFallbackError, RehaStim2Client
from stimulator.clients.stimulator_base import Stimulator
from stimulator.prescription.dosimetry import dose
from stimulator.prescription.limits import LimitError
from stimulator.prescription.patient import PatientProfile, channel_plans
from tests.safety_configs import unused_config
from tests.walker_fixtures import FAST

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
HARDWARE = load_model(HardwareProfile, CONFIGS / "hardware" / "rehastim2.yaml")
PATIENT = load_model(PatientProfile, CONFIGS / "patients" / "demo-patient-rehastim2.yaml")
MAP = HARDWARE.rehastim2.channel_map if HARDWARE.rehastim2 else {}


@pytest.fixture
def device() -> Iterator[tuple[RehaStim2Runner, str]]:
    pty = open_pty()
    runner = RehaStim2Runner(FdStream(pty.master_fd)).start()
    yield runner, f"rehastim2:{pty.slave_path}"
    runner.close()


Device = tuple[RehaStim2Runner, str]


def opened(address: str, allow: bool = False) -> RehaStim2Client:
    stim = open_stimulator(address, HARDWARE, allow_no_fallback=allow)
    assert isinstance(stim, RehaStim2Client) and isinstance(stim, Stimulator)
    return stim


def patient_config() -> SafetyConfig:
    return device_safety_config(channel_plans(PATIENT), FAST, HARDWARE)


def programmed(stim: RehaStim2Client) -> None:
    for ch in PATIENT.channels:
        stim.set_ceiling(ch.channel, ch.ceiling_ma)
        stim.set_channel(
            ch.channel, current_ma=0.0, pulse_width_us=ch.pulse_width_us, frequency_hz=20.0
        )


def test_arm_stimulate_and_the_host_feeds_the_watchdog(device: Device) -> None:
    runner, address = device
    emulator = runner.emulator
    with opened(address) as stim:
        assert stim.device_state is DeviceState.DISARMED and stim.device_alive
        programmed(stim)
        stim.arm()
        assert emulator.mode is StimulationMode.RUNNING
        assert sorted(emulator.outputs) == sorted(MAP.values()), "six channels, mapped"
        stim.set_intensity(1, 40.0)
        stim.set_intensity(2, 30.0)
        assert emulator.outputs[MAP[1]].current_ma == 40
        assert emulator.outputs[MAP[2]].current_ma == 30
        assert emulator.outputs[MAP[1]].pulse_width_us == 300
        assert stim.reported_ma(1) == 40.0
        time.sleep(2.0)  # idle well past the device's 1.2 s watchdog
        assert emulator.mode is StimulationMode.RUNNING and stim.device_alive
        assert emulator.counters["watchdogs"] >= 3
        assert not any(e["event"] == "watchdog_expired" for e in emulator.log)
        assert emulator.delivered[MAP[1]] >= 35  # 20 Hz
        assert emulator.delivered[MAP[3]] == 0, "0 mA: no pulse"
        stim.disarm()
        assert emulator.mode is StimulationMode.START
    assert stim.link.counters["crc_errors"] == 0


def test_what_the_device_cannot_do_is_refused_and_nothing_is_sent(device: Device) -> None:
    runner, address = device
    emulator = runner.emulator
    with opened(address) as stim:
        programmed(stim)
        with pytest.raises(CommandRejected, match="DISARMED"):
            stim.set_intensity(1, 20.0)
        stim.arm()
        stim.set_intensity(1, 40.0)
        cases: list[tuple[Callable[[], object], str]] = [
            (lambda: stim.set_channel(1, current_ma=41.0), "2 mA steps"),
            (lambda: stim.set_intensity(1, 102.0), "ceiling of 100"),
            (lambda: stim.set_channel(1, current_ma=40.0, frequency_hz=25.0), "while armed"),
            (lambda: stim.set_channel(1, current_ma=40.0, pulse_width_us=350), "100–300"),
            (lambda: stim.set_channel(7, current_ma=0.0), "1–6"),
        ]
        for call, why in cases:
            updates = sum(e["event"] == "update" for e in emulator.log)
            with pytest.raises(LimitError, match=why):
                call()
            assert sum(e["event"] == "update" for e in emulator.log) == updates
            assert emulator.outputs[MAP[1]].current_ma == 40
        stim.set_intensity(1, 43.9)  # the loop's demand: down to the grid
        assert emulator.outputs[MAP[1]].current_ma == 42 and stim.reported_ma(1) == 42.0
        stim.disarm()
        with pytest.raises(LimitError, match=r"0\.5 ms steps"):
            stim.set_channel(1, current_ma=0.0, frequency_hz=33.0)
        with pytest.raises(LimitError, match="emg"):
            stim.set_emg_stream([1], 2500)


def test_one_period_per_list(device: Device) -> None:
    runner, address = device
    with opened(address) as stim:
        programmed(stim)
        stim.set_channel(3, current_ma=0.0, frequency_hz=10.0)  # a divisor of 20 Hz
        stim.arm()
        assert runner.emulator.init is not None and runner.emulator.init.n_factor == 1
        assert runner.emulator.outputs[MAP[3]].low_frequency
        stim.disarm()
        stim.set_channel(3, current_ma=0.0, frequency_hz=16.0)  # 20/16 is no whole number
        with pytest.raises(LimitError, match="divided by one whole number"):
            stim.arm()
        assert runner.emulator.mode is StimulationMode.START


def test_standing_needs_the_explicit_flag(device: Device) -> None:
    _runner, address = device
    with opened(address) as stim:
        programmed(stim)
        with pytest.raises(NoFallbackError, match="--allow-no-fallback"):
            stim.write_safety_config(patient_config())
        stim.write_safety_config(unused_config())  # nothing held while standing
        with pytest.raises(NoFallbackError, match="STANCE"):
            stim.set_phase(Phase.STANCE)
        stim.set_phase(Phase.SIT_DOWN)  # sitting down is never refused
        stim.set_phase(Phase.STANDBY)


def test_standing_with_the_flag_is_warned_of(device: Device) -> None:
    # (A pty is opened once per test: Linux refuses pyserial's settings on
    # a second open of the same pty at 460 800 baud with EINVAL.)
    _runner, address = device
    with opened(address, allow=True) as stim:
        programmed(stim)
        stim.write_safety_config(patient_config())
        stim.set_phase(Phase.STANCE)
        assert any("no staged sit-down" in w for w in stim.warnings)


def test_emergency_stop_latches_on_the_host(device: Device) -> None:
    runner, address = device
    with opened(address) as stim:
        programmed(stim)
        stim.arm()
        stim.set_intensity(1, 40.0)
        stim.emergency_stop(EStopSource.CONSOLE)
        assert runner.emulator.mode is StimulationMode.START and not runner.emulator.outputs
        assert stim.device_state is DeviceState.ESTOP
        with pytest.raises(CommandRejected, match="ESTOP_LATCHED"):
            stim.arm()
        stim.reset_emergency_stop()
        stim.arm()
        assert runner.emulator.mode is StimulationMode.RUNNING
        assert runner.emulator.outputs[MAP[1]].current_ma == 0, "output starts at 0 mA"


def test_the_device_emergency_switch_reaches_the_host(device: Device) -> None:
    runner, address = device
    with opened(address) as stim:
        programmed(stim)
        stim.arm()
        stim.set_intensity(1, 40.0)
        runner.press_emergency_switch()
        assert stim.wait_for(lambda s: s.device_state is DeviceState.ESTOP, 1.0)
        assert any("emergency switch" in w for w in stim.warnings)
        assert stim.reported_ma(1) == 0.0


def test_the_emergency_switch_s_reason_is_there_before_the_latch_it_explains(
    device: Device,
) -> None:
    """Whoever sees ESTOP can read why at once: the reason is recorded
    before the latch is visible (a loaded run found the state and not yet
    the words, and the test above failed)."""
    runner, address = device
    with opened(address) as stim:
        programmed(stim)
        stim.arm()
        states_when_recorded: list[DeviceState | None] = []

        class Probe(list[str]):
            def append(self, text: str) -> None:
                states_when_recorded.append(stim.device_state)
                super().append(text)

        stim.warnings = Probe()
        runner.press_emergency_switch()
        assert stim.wait_for(lambda s: s.device_state is DeviceState.ESTOP, 1.0)
        assert states_when_recorded and states_when_recorded[0] is not DeviceState.ESTOP
        assert "emergency switch" in stim.warnings[0]


def test_a_silent_host_is_stopped_by_the_device_watchdog(device: Device) -> None:
    """The hazard docs/safety.md names: no staged fallback, only a stop."""
    runner, address = device
    stim = opened(address, allow=True)
    programmed(stim)
    stim.arm()
    stim.set_intensity(1, 40.0)
    stim.link.close()  # the host process is gone: no watchdog, no stop command
    time.sleep(0.9)
    assert runner.emulator.mode is StimulationMode.RUNNING
    time.sleep(0.7)
    assert runner.emulator.mode is StimulationMode.START and not runner.emulator.outputs
    expired = [e for e in runner.emulator.log if e["event"] == "watchdog_expired"]
    assert len(expired) == 1


def test_the_host_loop_stands_and_sits_on_a_rehastim2(device: Device) -> None:
    runner, address = device
    with opened(address, allow=True) as stim:
        loop = HostLoop(stim, channel_plans(PATIENT), FAST)
        loop.program_device()
        peak: dict[int, int] = {}
        pressed: list[str] = []
        seen: list[dict[int, int]] = []

        def until(h: HostLoop) -> bool:
            """Driven by the state, not the clock: a loaded machine only slows it."""
            now = {ch: out.current_ma for ch, out in list(runner.emulator.outputs.items())}
            for ch, ma in now.items():
                peak[ch] = max(peak.get(ch, 0), ma)
            state = h.state.value
            seen.append(now if state == "STANCE" else {})
            # Sat down once the stance's outputs have settled on the device
            # (the same on three looks in a row), not at once: a late tick
            # under load sampled a gluteal still on its way up (76 of 80 mA).
            settled = len(seen) >= 3 and bool(now) and seen[-3] == seen[-2] == now
            if not pressed or (state == "STANCE" and len(pressed) == 1 and settled):
                t = h.now_s()
                h.script = ScriptedSource(
                    [
                        RawInput(t + 0.05, Handle.RIGHT, Control.RUN, True),
                        RawInput(t + 0.15, Handle.RIGHT, Control.RUN, False),
                    ]
                )
                pressed.append(state)
            # The last 0 mA command is on the wire when the host reaches STANDBY:
            # run on until the emulator has applied it.
            seated_off = all(out.current_ma == 0 for out in list(runner.emulator.outputs.values()))
            return (len(pressed) == 2 and state == "STANDBY" and seated_off) or h.now_s() > 30

        stats = loop.run(until=until)
        assert stats.command_errors == 0
        assert loop.state.value == "STANDBY"
        # The programme's stance (160 mA quadriceps, 100 mA gluteals) held to
        # the patient's ceilings on the host: the device stores none.
        assert peak[MAP[1]] == peak[MAP[2]] == 100
        assert peak[MAP[5]] == peak[MAP[6]] == 80
        assert peak[MAP[3]] == 0, "no step was taken: peroneals off"
        assert runner.emulator.outputs[MAP[1]].current_ma == 0, "seated: off"


def test_the_host_loop_refuses_a_standing_programme_without_the_flag(device: Device) -> None:
    runner, address = device
    with opened(address) as stim:
        loop = HostLoop(stim, channel_plans(PATIENT), FAST)
        with pytest.raises(NoFallbackError):
            loop.program_device()
        assert runner.emulator.mode is StimulationMode.START, "nothing armed"


def test_over_tcp_from_another_process() -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "stimulator.commands.cli",
            "device",
            "--rehastim2",
            "--tcp",
            "127.0.0.1:0",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline().strip()
        assert line.startswith("READY rehastim2:socket://127.0.0.1:")
        with opened(line.removeprefix("READY ")) as stim:
            programmed(stim)
            stim.arm()
            stim.set_intensity(2, 20.0)
            assert stim.reported_ma(2) == 20.0 and stim.device_alive
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_addresses_and_profiles_must_match() -> None:
    other = load_model(HardwareProfile, CONFIGS / "hardware" / "mizrahi-6ch.yaml")
    with pytest.raises(AddressError, match="no rehastim2 section"):
        open_stimulator("rehastim2:/dev/null", other)
    with pytest.raises(AddressError, match="rehastim2:PORT"):
        open_stimulator("sim:serial", HARDWARE)


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"ranges": {"current": {"max_ma": 130}}}, "126 mA"),
        ({"ranges": {"frequency": {"max_hz": 50}}}, "40 Hz"),
        ({"waveform": "monophasic_rectangular"}, "biphasic"),
        ({"link": {"serial_baudrate": 115200}}, "460800"),
        ({"rehastim2": {"channel_map": {1: 1, 2: 2}}}, "map exactly 1–6"),
        ({"rehastim2": {"channel_map": {1: 1, 2: 1, 3: 3, 4: 4, 5: 5, 6: 6}}}, "one device output"),
        ({"rehastim2": {"channel_map": {1: 9, 2: 2, 3: 3, 4: 4, 5: 5, 6: 6}}}, "1–8"),
        ({"rehastim2": {"channel_map": dict(MAP), "watchdog_period_ms": 1000}}, "800"),
    ],
)
def test_rehastim2_profile_is_validated(change: dict[str, object], why: str) -> None:
    data = HARDWARE.model_dump()
    for key, value in change.items():
        data[key] = {**data[key], **value} if isinstance(value, dict) else value
    with pytest.raises(ConfigError, match=why):
        validate_model(HardwareProfile, data, "rehastim2.yaml")


def test_biphasic_needs_the_rehastim2_section() -> None:
    data = HARDWARE.model_dump()
    data["rehastim2"] = None
    with pytest.raises(ConfigError, match="only a rehastim2 profile is biphasic"):
        validate_model(HardwareProfile, data, "x.yaml")


def test_biphasic_dose() -> None:
    mono = dose(100, 300, 20)
    bi = dose(100, 300, 20, phases=2)
    assert bi.rms_current_ma == pytest.approx(mono.rms_current_ma * math.sqrt(2))
    assert bi.charge_per_pulse_uc == mono.charge_per_pulse_uc == 30.0
    assert bi.mean_current_ma == 0.0
    with pytest.raises(ValueError, match="phases"):
        dose(100, 300, 20, phases=3)
