"""Command round-trip time (command sent -> its ack received) over each link,
p50/p99, beside the physical floor (bits on the wire / line rate), plus the
time from a host going quiet to the host seeing the device's fallback.

    python bench/link_latency.py [--n 500] [--trace]

``--trace``: only the 1 Mbaud pty, and where each round trip's time goes,
stage by stage (hal/latency_trace.py, stimulator/benches/latency_breakdown.py).

A pty has no baud rate: it moves bytes as fast as the kernel does, so over a
pty the measured time can be *below* the floor a real UART at that rate would
impose. The floor column says what the wire itself would cost."""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import can

from control.channel_plan import device_safety_config
from control.program import load_program
from hal import latency_trace
from hal.can_transport import CanFrameTransport
from hal.config_loader import load_model
from hal.configs import CONFIGS_DIR
from hal.framing import MAX_WIRE_BYTES
from hal.profile import default_hardware_profile
from hal.protocol import DeviceState, Phase
from sim.device_runner import DeviceRunner
from stimulator.benches.latency_breakdown import COMMAND_PATH, breakdown, table
from stimulator.clients.client import StimulatorClient
from stimulator.clients.pairing_store import provision_virtual_devices
from stimulator.prescription.patient import PatientProfile, channel_plans

CAN_BITS = 47 + 64 + 19  # classic 8-byte frame with worst-case bit stuffing
SLCAN_CHARS = 1 + 3 + 1 + 16 + 1  # tIIIL<16 hex>\r


@dataclass
class Link:
    name: str
    open_device: Callable[[], Iterator[str]]
    baudrate: int | None
    floor_ms: float


@contextmanager
def device_process(*args: str, env: dict[str, str] | None = None) -> Iterator[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.device_main", *args],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stdout is not None
    try:
        yield proc.stdout.readline().split()[1]
    finally:
        proc.terminate()
        proc.wait(timeout=5)


@contextmanager
def can_virtual() -> Iterator[str]:
    channel = f"bench-{uuid.uuid4().hex[:6]}"
    runner = DeviceRunner(CanFrameTransport(can.Bus(interface="virtual", channel=channel)))
    runner.start()
    try:
        yield f"can:virtual:{channel}"
    finally:
        runner.close()


def serial_floor_ms(baud: int) -> float:
    return 2 * MAX_WIRE_BYTES * 10 / baud * 1000


LINKS = [
    Link(
        "serial pty 115200 (other process)",
        lambda: device_process("--serial", "pty"),
        115_200,
        serial_floor_ms(115_200),
    ),
    Link(
        "serial pty 1000000 (other process)",
        lambda: device_process("--serial", "pty"),
        1_000_000,
        serial_floor_ms(1_000_000),
    ),
    Link(
        "serial TCP loopback (other process)",
        lambda: device_process("--tcp", "127.0.0.1:0"),
        None,
        0.0,
    ),
    Link("CAN virtual 500k (in process)", can_virtual, None, 2 * CAN_BITS / 500_000 * 1000),
    Link(
        "CAN slcan pty 500k (other process)",
        lambda: device_process("--can", "slcan"),
        115_200,
        (2 * SLCAN_CHARS + 2) * 10 / 115_200 * 1000 + 2 * CAN_BITS / 500_000 * 1000,
    ),
]


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def measure_rtt(address: str, baud: int | None, n: int) -> list[float]:
    hardware = default_hardware_profile()
    if baud:
        hardware = hardware.model_copy(
            update={"link": hardware.link.model_copy(update={"serial_baudrate": baud})}
        )
    with StimulatorClient.open(address, hardware) as stim:
        samples = []
        for i in range(n):
            t0 = time.perf_counter_ns()
            stim.set_sequence(1 + i % 6, 100 + i % 50)
            samples.append((time.perf_counter_ns() - t0) / 1e6)
        return samples


def measure_fallback(address: str, trials: int) -> list[float]:
    out = []
    patient = load_model(PatientProfile, CONFIGS_DIR / "patients" / "demo-patient.yaml")
    program = load_program(str(CONFIGS_DIR / "programs" / "standard-walk.yaml"))
    config = replace(
        device_safety_config(channel_plans(patient), program, default_hardware_profile()),
        heartbeat_timeout_ms=100,
        grace_ms=100,
        ramp_down_ms=500,
        min_sit_down_ms=500,
    )
    with StimulatorClient.open(address) as stim:
        stim.write_safety_config(config)
        for _ in range(trials):
            stim.arm()
            stim.set_phase(Phase.STAND_UP)
            for ch in (1, 2):
                stim.set_channel(ch, current_ma=80, pulse_width_us=300, frequency_hz=20)
            time.sleep(0.1)
            stim.set_phase(Phase.STANCE)
            t0 = time.perf_counter_ns()
            stim.link.pause_heartbeat()
            stim.wait_for(lambda s: s.device_state is DeviceState.FALLBACK_HOLD, 2.0)
            out.append((time.perf_counter_ns() - t0) / 1e6)
            stim.link.resume_heartbeat()
            stim.wait_for(lambda s: s.device_state is DeviceState.DISARMED, 2.0)
            stim.connect()  # the session ended with the link: a new one
    return out


def trace_rtt(n: int) -> int:
    """The 1 Mbaud pty's round trip, and where its time goes."""
    with tempfile.TemporaryDirectory() as tmp:
        marks = Path(tmp) / "marks"
        env = {**os.environ, latency_trace.ENV: str(marks)}
        with device_process("--serial", "pty", env=env) as address:
            latency_trace.start(marks)
            try:
                rtt = measure_rtt(address, 1_000_000, n)
            finally:
                latency_trace.stop()
        rows = latency_trace.load(marks)
    print(
        f"Command round trip, 1 Mbaud pty (other process), {n} commands (SetSequence -> "
        f"CommandAck): p50 / p99 / max {statistics.median(rtt):.2f} / "
        f"{percentile(rtt, 0.99):.2f} / {max(rtt):.2f} ms, wire floor "
        f"{serial_floor_ms(1_000_000):.2f} ms\n"
    )
    print("\n".join(table(breakdown(rows, COMMAND_PATH))))
    print(f"\nload average: {Path('/proc/loadavg').read_text().split()[:3]}")
    return 0


def main() -> int:
    provision_virtual_devices()  # the devices this script starts are its own
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=500, help="commands per link")
    parser.add_argument("--trials", type=int, default=5, help="heartbeat-loss trials per link")
    parser.add_argument(
        "--trace", action="store_true", help="the 1 Mbaud pty only, with its per-stage breakdown"
    )
    args = parser.parse_args()
    if args.trace:
        return trace_rtt(args.n)
    print(
        f"Command round trip, {args.n} commands per link (SetCeiling -> CommandAck); "
        f"heartbeat loss: device timeout 100 ms, host heartbeat 50 ms, status 50 ms\n"
    )
    print(
        "| link | RTT p50 ms | RTT p99 ms | RTT max ms | wire floor ms | "
        "link loss -> fallback seen p50 / max ms |"
    )
    print("|---|---|---|---|---|---|")
    for link in LINKS:
        with link.open_device() as address:
            rtt = measure_rtt(address, link.baudrate, args.n)
            fb = measure_fallback(address, args.trials)
        floor = f"{link.floor_ms:.2f}" if link.floor_ms else "n/a"
        print(
            f"| {link.name} | {statistics.median(rtt):.2f} | {percentile(rtt, 0.99):.2f} | "
            f"{max(rtt):.2f} | {floor} | {statistics.median(fb):.0f} / {max(fb):.0f} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
