"""The hardware-in-the-loop bench's device checks (``stimulator.benches.
bench_checks``) against the virtual stimulator's firmware in simulated time:
the host loop and the device on one clock over an in-memory link
(tests/sim_world.py), a DAQ tap on the device's outputs (``sim.daq_tap``)
read back by the bench's own capture source, and the checks judged on the
host clock as ``fes bench --link ... --pulses capture:...`` judges them.

Moved from tests/test_hil_bench.py (where each case was a 15 s walk through
a device, a host loop and a bench plant process on the wall clock, and a
late fallback was told from an on-time one by 400 +- 120 ms of real time):
the output stage at half its demand, the link-loss fallback on time and
400 ms late. Here the lengths are exact; the processes, the pty and the
SIGSTOP stay there as real-time smoke."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from control.channel_plan import ChannelPlan, device_safety_config
from control.loop import HostLoop
from control.program import WalkingProgram
from hal.capture_file import CaptureSource
from hal.config_loader import load_model
from hal.link_listeners import CommandRecord
from hal.profile import HardwareProfile
from hal.protocol import Control, DeviceState, Handle
from hal.walker import RawInput
from hal.walker_core import WalkerState
from sim.daq_tap import DaqSettings, DaqTap
from stimulator.benches.bench_checks import (
    Alignment,
    Check,
    Command,
    FallbackExpectation,
    Pulse,
    align,
    device_to_host,
    fallback_not_cut,
    run_checks,
)
from stimulator.clients.client import StimulatorClient
from stimulator.clients.stimulator_base import PulseEvent
from stimulator.defaults import DEFAULT_HARDWARE, DEFAULT_PATIENT, DEFAULT_PROGRAM
from stimulator.prescription.patient import channel_plans, load_patient
from stimulator.runtime.sim_time import MAX_IDLE_STEP_S, SimTime
from tests.sim_world import START_NS, SimWorld

pytestmark = pytest.mark.sim_time

AMPLITUDE = "amplitude delivered vs commanded"
FALLBACK = "link-loss fallback on the outputs"
NOT_CUT = "no cut during the fallback"
# The bench's cut in tests/test_hil_bench.py: 3 s of a stopped host, standing.
CUT_FOR_S = 3.0


@dataclass
class Bench:
    """A walk on the simulated clock with what the bench records of it."""

    world: SimWorld
    stim: StimulatorClient
    loop: HostLoop
    plans: list[ChannelPlan]
    program: WalkingProgram
    capture: Path
    daq: DaqTap
    reports: list[PulseEvent] = field(default_factory=list)
    commands: list[CommandRecord] = field(default_factory=list)
    # The capture's clock onto the device's, as the bench found it (judged).
    alignment: Alignment | None = None

    @property
    def now_s(self) -> float:
        return self.world.clock.seconds()

    def until(self, done: Callable[[], bool], timeout_s: float) -> None:
        assert self.world.clock.run_until(done, timeout_s), "timed out on the simulated clock"

    def stand(self) -> None:
        """The run press held until the loop takes it, then on to STANCE."""
        loop = self.loop
        loop.press(RawInput(loop.now_s(), Handle.RIGHT, Control.RUN, True))
        self.until(lambda: loop.state is not WalkerState.STANDBY, 10.0)
        loop.press(RawInput(loop.now_s(), Handle.RIGHT, Control.RUN, False))
        self.until(lambda: loop.state is WalkerState.STANCE, 10.0)

    def said(self, text: str) -> bool:
        return any(text in e["detail"] for e in list(self.loop.events))

    def judged(self, fallback: FallbackExpectation | None = None) -> dict[str, Check]:
        """The bench's checks on what the capture saw, on the host clock, as
        ``stimulator.benches.hil_bench`` maps and judges them."""
        self.world.device.daq = None  # the capture ends here, and is read whole
        self.daq.close()
        source = CaptureSource(self.capture)
        captured = [Pulse(p.channel, p.t_s, p.amplitude_ma, p.width_us) for p in source.poll()]
        source.close()
        reports = self.reports
        device = [Pulse(e.channel, e.device_time_us / 1e6, e.current_ma, None) for e in reports]
        alignment = self.alignment = align(captured, device)
        device_clock = device_to_host(
            [e.device_time_us / 1e6 for e in reports], [e.host_rx_ns / 1e9 for e in reports]
        )
        pulses = [
            Pulse(p.channel, device_clock.to_host(alignment.to_host(p.t_s)), p.amplitude_ma,
                  p.width_us)
            for p in captured
        ]  # fmt: skip
        commands = [
            Command(
                int(r.signals["channel"]),
                r.sent_ns / 1e9,
                float(r.signals["current_ma"]),
                float(r.signals["pulse_width_us"]),
                float(r.signals["frequency_hz"]),
            )
            for r in self.commands
            if r.name == "SetChannel" and r.outcome == "ack"
        ]
        period_us = round(1e6 / max(p.frequency_hz for p in self.plans))
        offsets = {p.channel: i * period_us // len(self.plans) for i, p in enumerate(self.plans)}
        quiet = [] if fallback is None else [(fallback.cut_s, (fallback.host_back_s or 0) + 1.5)]
        checks = run_checks(
            pulses, commands, self.world.hardware.bench, offsets, quiet, fallback,
            width_min_ma=10.0, width_resolution_us=source.detector.resolution_us,
        )  # fmt: skip
        if fallback is not None:
            periods = {p.channel: 1.0 / p.frequency_hz for p in self.plans}
            tol = self.world.hardware.bench
            checks.append(fallback_not_cut(pulses, fallback, tol, periods, record_end_s=self.now_s))
        return {c.name: c for c in checks}


@pytest.fixture
def bench(tmp_path: Path) -> Iterator[Callable[..., Bench]]:
    made: list[Bench] = []

    def make(output_scale: dict[int, float] | None = None, late_fallback_ms: int = 0) -> Bench:
        hardware = load_model(HardwareProfile, DEFAULT_HARDWARE)
        plans = channel_plans(load_patient(DEFAULT_PATIENT))
        program = load_model(WalkingProgram, DEFAULT_PROGRAM)
        # Idle jumps (SimTime) between pulses: each bench is a walk of simulated seconds.
        world = SimWorld(hardware, clock=SimTime(START_NS, idle_step_s=MAX_IDLE_STEP_S))
        # As ``fes device --output-fault`` and ``--late-fallback-ms`` set them.
        world.device.faults.output_scale.update(output_scale or {})
        world.device.faults.link_loss_delay_ms = late_fallback_ms
        capture = tmp_path / f"outputs-{len(made)}.raw"
        channels = list(range(1, hardware.channel_count + 1))
        daq = DaqTap(capture, channels, DaqSettings())
        world.device.daq = daq
        stim = world.open_client()
        loop = world.host_loop(stim, plans, program)
        b = Bench(world, stim, loop, plans, program, capture, daq)
        stim.on_pulse(b.reports.append)
        stim.link.on_command(b.commands.append)
        loop.program_device()
        world.clock.attach_loop(loop)
        made.append(b)
        return b

    try:
        yield make
    finally:
        for b in made:
            b.world.clock.detach_loop()
            b.stim.close()


def test_a_faithful_device_passes_and_the_daq_clock_is_measured(
    bench: Callable[..., Bench],
) -> None:
    b = bench()
    b.stand()
    b.world.run_for(2.0)
    checks = b.judged()
    failed = [c for c in checks.values() if not c.passed]
    assert not failed, failed
    # The DAQ's clock is its own (+50 ppm); the bench measured it.
    assert b.alignment is not None
    assert (1 / b.alignment.ratio - 1) * 1e6 == pytest.approx(50, abs=5)
    assert b.alignment.residual_ms is not None and b.alignment.residual_ms < 0.1


def test_an_output_stage_at_half_its_demand_is_flagged(bench: Callable[..., Bench]) -> None:
    """Channel 5 (a gluteal) delivers half its demand. The host itself sees
    it in the device's reports and hands over to the device's fallback; the
    bench's capture names the channel (judged up to the host's finding: from
    there the device is in charge)."""
    b = bench(output_scale={5: 0.5})
    b.stand()
    b.until(lambda: b.said("does not follow"), 5.0)
    finding = next(e["detail"] for e in b.loop.events if "does not follow" in e["detail"])
    assert finding.startswith("channel 5"), finding
    fallback = (DeviceState.FALLBACK_HOLD, DeviceState.FALLBACK_RAMP)
    assert b.stim.wait_for(lambda s: s.device_state in fallback, 2.0), "handed over"
    amplitude = b.judged()[AMPLITUDE]
    assert not amplitude.passed
    assert amplitude.detail["failing_channels"] == [5]


def cut_and_judged(b: Bench) -> tuple[Check, Check]:
    """Standing, the host stalls for CUT_FOR_S (no tick, no heartbeat: a
    stopped process); the fallback judged on the outputs up to its return,
    against the configuration the host stored; and whether anybody cut
    the standing channels while the fallback had him (no e-stop either)."""
    b.stand()
    b.world.run_for(2.0)
    cut_s = b.now_s
    b.world.clock.stall_loop(CUT_FOR_S)
    b.world.run_for(CUT_FOR_S)
    back_s = b.now_s
    # Seated by the device's fallback or the host's take-over of it.
    b.until(lambda: b.loop.state is WalkerState.STANDBY, 5.0)
    stored = device_safety_config(b.plans, b.program, b.world.hardware)
    expect = FallbackExpectation(
        cut_s,
        stored.heartbeat_timeout_ms / 1000,
        stored.grace_ms / 1000,
        stored.ramp_down_ms / 1000,
        {c.channel: c.hold_ma for c in stored.channels if c.role.is_standing},
        back_s,
    )
    checks = b.judged(expect)
    assert not [e for e in b.world.device.firmware.log if e.event == "estop"]
    return checks[FALLBACK], checks[NOT_CUT]


def test_link_cut_fallback_on_time_and_late(bench: Callable[..., Bench]) -> None:
    """On time it passes; 400 ms late (``--late-fallback-ms 400``) it fails,
    and the ramp's start measured on the outputs is 400 ms later."""
    on_time, on_time_not_cut = cut_and_judged(bench())
    late, late_not_cut = cut_and_judged(bench(late_fallback_ms=400))
    assert on_time_not_cut.passed and late_not_cut.passed, (on_time_not_cut, late_not_cut)
    assert on_time.passed, on_time
    assert not late.passed, late
    late_by = late.detail["ramp_start_ms"] - on_time.detail["ramp_start_ms"]
    # Exact in simulated time; 6 ms over here: the ramp's start is a line
    # fitted through pulses of a 40 Hz train (was 400 +- 120 ms on the wall
    # clock, between two walks of two processes each).
    assert late_by == pytest.approx(400, abs=10)
