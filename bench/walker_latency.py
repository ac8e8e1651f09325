"""Walker input to device: the device's handle units press forward/backward
(alternately, so the intensity stays put) N times while standing; latency is
input event -> first command the device applies after it, both on the device
clock, through pty -> host loop process path -> pty. Also the loop's own
lateness, with and without a CPU-busy neighbour process.

    python bench/walker_latency.py [--events 1000] [--gap-s 0.06] [--trace]

``--trace``: also where the time of each press goes, stage by stage, from
marks both processes stamp on one clock (hal/latency_trace.py,
stimulator/benches/latency_breakdown.py): wall and thread CPU per stage,
which stages are hand-offs between threads.

Targets: input-to-device p99 <= 2 ms and max <= 10 ms in both conditions
(issue 27: a step request must not wait behind a neighbour; issue 4 had
asked p99 <= 20 ms, one period at 50 Hz), loop lateness p99 <= 1 ms."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

from control.program import WalkingProgram
from hal import latency_trace
from hal.config_loader import load_model
from hal.configs import CONFIGS_DIR
from hal.profile import HardwareProfile
from stimulator.benches.latency_breakdown import WALKER_PATH, breakdown, table
from stimulator.clients.pairing_store import provision_virtual_devices
from stimulator.prescription.patient import PatientProfile
from stimulator.runtime.walk_session import (
    input_latencies_ms,
    percentiles,
    read_device_log,
    run_session,
)


def script(events: int, gap_s: float) -> dict:  # type: ignore[type-arg]
    evs = [
        {"t_s": 0.3, "handle": "right", "control": "run"},
        {"t_s": 2.8, "handle": "left", "control": "lateral", "hold_s": 0.05},
    ]
    t = 3.0
    for i in range(events):
        evs.append(
            {
                "t_s": round(t, 3),
                "handle": "left",
                "control": "forward" if i % 2 == 0 else "backward",
                "hold_s": gap_s / 2,
            }
        )
        t += gap_s
    evs.append({"t_s": round(t + 0.5, 3), "handle": "right", "control": "run"})
    return {
        "schema_version": 1,
        "kind": "walker_script",
        "name": "latency",
        "settle_s": 3.5,
        "events": evs,
    }


def one_run(
    busy: bool, events: int, gap_s: float, trace: list[str] | None = None
) -> tuple[dict, dict]:  # type: ignore[type-arg]
    """``trace``: the breakdown's lines are appended to it (None: no trace)."""
    hardware = load_model(HardwareProfile, CONFIGS_DIR / "hardware" / "mizrahi-6ch.yaml")
    patient = load_model(PatientProfile, CONFIGS_DIR / "patients" / "demo-patient.yaml")
    program = load_model(WalkingProgram, CONFIGS_DIR / "programs" / "standard-walk.yaml")
    with tempfile.TemporaryDirectory() as tmp:
        spath = Path(tmp) / "script.yaml"
        doc = script(events, gap_s)
        spath.write_text(yaml.safe_dump(doc))
        log = Path(tmp) / "device.jsonl"
        marks = Path(tmp) / "marks"
        env = dict(os.environ)
        if trace is not None:
            env[latency_trace.ENV] = str(marks)
            latency_trace.start(marks)
        device = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sim.device_main",
                "--serial",
                "pty",
                "--walker-script",
                str(spath),
                "--log",
                str(log),
            ],
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        neighbour = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
        try:
            assert device.stdout is not None
            address = device.stdout.readline().split()[1]
            duration = max(e["t_s"] + e.get("hold_s", 0.1) for e in doc["events"]) + 4.0
            report = run_session(address, hardware, patient, program, duration, log)
            latency = percentiles(input_latencies_ms(read_device_log(log)))
        finally:
            device.terminate()
            device.wait(timeout=10)
            if neighbour is not None:
                neighbour.kill()
                neighbour.wait()
            latency_trace.stop()
        if trace is not None:
            trace.extend(table(breakdown(latency_trace.load(marks), WALKER_PATH)))
    return latency, report["timing"]["loop"]


def main() -> int:
    provision_virtual_devices()  # the device this script starts is its own
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--events", type=int, default=1000)
    parser.add_argument("--gap-s", type=float, default=0.06)
    parser.add_argument("--trace", action="store_true", help="also the per-stage breakdown")
    args = parser.parse_args()
    print(
        f"{args.events} walker events, one every {args.gap_s * 1000:.0f} ms, pty serial, "
        "device and host loop in separate processes\n"
    )
    print(
        "| neighbour | events measured | input->device p50 / p99 / max ms | target p99 | "
        "loop lateness p50 / p99 / max ms | target p99 |"
    )
    print("|---|---|---|---|---|---|")
    traces: dict[bool, list[str]] = {}
    for busy in (False, True):
        trace: list[str] | None = [] if args.trace else None
        lat, loop = one_run(busy, args.events, args.gap_s, trace)
        if trace is not None:
            traces[busy] = trace
        print(
            f"| {'CPU-busy process' if busy else 'none'} | {lat['n']} | "
            f"{lat['p50']:.2f} / {lat['p99']:.2f} / {lat['max']:.2f} | <= 2 (max <= 10) | "
            f"{loop['lateness_p50_ms']:.3f} / {loop['lateness_p99_ms']:.3f} / "
            f"{loop['lateness_max_ms']:.3f} | <= 1 |",
            flush=True,
        )
    for busy, lines in traces.items():
        print(f"\nWhere a press's time goes, {'beside a CPU-busy process' if busy else 'alone'}:")
        print("\n".join(lines))
    print(f"\nload average: {Path('/proc/loadavg').read_text().split()[:3]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
