"""The hardware-in-the-loop bench end to end, as with a real stimulator but
without one: the virtual device in its own process on a pty, *without*
muscles (``fes device --serial pty``), a DAQ on its outputs writing the
sampled current (``--daq-out``); ``fes bench --link ... --pulses ...`` runs the
host loop against it and a bench plant process that closes the loop from the
delivered pulses and publishes force, knee angle and EMG on LSL, which the host
reads as it would a lab's amplifiers. The report's device checks pass on a
faithful device and flag a faulty one.

Each run is a real short walk (stand, two steps, sit): about 15 s."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from tests.backends import device_process
from tests.console_fixture import fast_program

# Multi-second: each a short walk through device, host and bench plant processes.
pytestmark = pytest.mark.slow

SCRIPT = """\
schema_version: 1
kind: walker_script
name: hil-short
settle_s: 2.5
events:
  - {t_s: 0.5, handle: right, control: run}
  - {t_s: 3.0, handle: left, control: swing}
  - {t_s: 4.5, handle: right, control: swing}
  - {t_s: 6.0, handle: right, control: run}
"""
# The same walk on the console tests' program (0.6 s stand-up and sit-down
# ramps, 0.4 s swings), 3.2 s sooner: for the cases that judge the pulse
# source, not the walk's sensors, clocks or a cut (issue 27).
FAST_SCRIPT = """\
schema_version: 1
kind: walker_script
name: hil-fast
settle_s: 1.0
events:
  - {t_s: 0.5, handle: right, control: run}
  - {t_s: 1.6, handle: left, control: swing}
  - {t_s: 3.0, handle: right, control: swing}
  - {t_s: 4.3, handle: right, control: run}
"""
BENCH_TIMEOUT_S = 180  # a loaded 2-core machine; a run takes ~15 s


@pytest.fixture
def script(tmp_path: Path) -> Path:
    path = tmp_path / "hil-short.yaml"
    path.write_text(SCRIPT)
    return path


@pytest.fixture
def fast_walk(tmp_path: Path) -> tuple[Path, str, str]:
    """FAST_SCRIPT and its program, as ``bench``'s script and extra arguments."""
    path = tmp_path / "hil-fast.yaml"
    path.write_text(FAST_SCRIPT)
    return path, "--program", str(fast_program(tmp_path))


def bench(
    script: Path, link: str, pulses: str, report: Path, *extra: str
) -> tuple[int, str, dict[str, Any] | None]:
    proc = subprocess.run(
        [sys.executable, "-m", "stimulator.commands.cli", "bench", str(script), "--link", link,
         "--pulses", pulses, "--report", str(report), *extra],
        capture_output=True, text=True, timeout=BENCH_TIMEOUT_S,
    )  # fmt: skip
    data = json.loads(report.read_text()) if report.exists() else None
    return proc.returncode, proc.stdout + proc.stderr, data


def checks(report: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {c["name"]: c for c in report["device_checks"]}


@contextmanager
def device_with_daq(tmp_path: Path, *faults: str) -> Iterator[tuple[str, Path]]:
    capture = tmp_path / "outputs.raw"
    with device_process("--serial", "pty", "--daq-out", str(capture), *faults) as address:
        yield address, capture


def test_capture_closes_the_loop_and_the_checks_pass(tmp_path: Path, script: Path) -> None:
    with device_with_daq(tmp_path) as (address, capture):
        rc, out, report = bench(script, address, f"capture:{capture}", tmp_path / "r.json")
    assert report is not None, out
    failed = [c for c in report["device_checks"] if not c["passed"]]
    assert rc == 0 and not failed, (out, failed)
    walk = report["walk"]
    assert walk["completed"] and walk["steps"] == 2 and walk["final_state"] == "STANDBY"
    # The loop was closed through the sensor interfaces: the host read the
    # rig's force and knee angles, and gated the rig's EMG on the device's
    # pulses into valid M-waves.
    sensors = report["host_sensors"]
    assert sensors["readings"] > 0.8 * sensors["telemetry"] > 0
    assert sensors["max_age_s"] < 1.0
    assert sensors["mwave_valid"] > 20
    # The DAQ's clock is its own (+50 ppm); the bench measured it.
    capture_clock = report["alignment"]["capture_to_device"]
    assert capture_clock["rate_ppm"] == pytest.approx(50, abs=5)
    assert capture_clock["residual_ms"] < 0.1
    assert report["independent_capture"] is True
    assert "traceback" not in out.lower()


def test_link_cut_fallback_on_time(tmp_path: Path, script: Path) -> None:
    """The host stalls (SIGSTOP) for 3 s while he stands: the device holds
    and ramps on its own, and the bench passes it. The output stage at half
    its demand, a fallback 400 ms late (failed, 400 ms later on the
    outputs) and the DAQ clock are judged in simulated time
    (tests/test_hil_bench_sim.py); this walk is what only processes show:
    the presses made while the host was stopped."""
    with device_with_daq(tmp_path) as (address, capture):
        _, out, report = bench(
            script, address, f"capture:{capture}", tmp_path / "r.json",
            "--cut-at", "2.5", "--cut-for", "3",
        )  # fmt: skip
    assert report is not None, out
    on_time = checks(report)["link-loss fallback on the outputs"]
    assert on_time["passed"], on_time
    # Seated by the device's fallback, not buckled.
    assert report["walk"]["final_state"] == "STANDBY" and not report["walk"]["buckled"]
    # The two swings pressed during the stall reached the host in one go
    # when it ran again: too old, dropped, never the two-button chord
    # (issue 29); nobody cut the outputs while the fallback had him.
    details = [e["detail"] for e in report["events"]]
    assert report["walk"]["inputs_dropped"] == 2, details
    assert not any("both swing buttons" in d for d in details)
    assert checks(report)["no cut during the fallback"]["passed"], checks(report)


def test_pulsesync_source(tmp_path: Path, fast_walk: tuple[Path, str, str]) -> None:
    """Trusting the device: the bench muscles take its PulseSync reports."""
    script, *program = fast_walk
    with device_process("--serial", "pty") as address:
        rc, out, report = bench(script, address, "pulsesync", tmp_path / "r.json", *program)
    assert report is not None, out
    assert rc == 0, out
    assert report["walk"]["completed"]
    assert report["independent_capture"] is False
    assert "a capture is what checks delivery" in out


def test_lsl_pulse_stream_from_a_capture(tmp_path: Path, fast_walk: tuple[Path, str, str]) -> None:
    """A lab's capture app on LSL: ``fes capture-lsl`` publishes the DAQ's
    pulses as markers on loopback; the bench takes them from there."""
    pytest.importorskip("pylsl")
    script, *program = fast_walk
    name = f"fes-test-capture-{os.getpid()}"
    with device_with_daq(tmp_path) as (address, capture):
        # Started as a shell starts a background job (SIGINT ignored): its
        # Ctrl-C must still end it with its count.
        publisher = subprocess.Popen(
            [sys.executable, "-m", "stimulator.benches.capture_publisher", str(capture),
             "--name", name],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
        )  # fmt: skip
        try:
            rc, out, report = bench(script, address, f"lsl:{name}", tmp_path / "r.json", *program)
        finally:
            publisher.send_signal(signal.SIGINT)  # its Ctrl-C: it says what it published
            published = publisher.communicate(timeout=10)
    assert "pulses published" in published[0], published
    assert report is not None, out
    failed = [c for c in report["device_checks"] if not c["passed"]]
    if rc != 0 or failed:  # printed whole: an assertion message is cut short
        print(out, published, json.dumps(failed, indent=1), report.get("pulses"), sep="\n")
    assert rc == 0 and not failed, (out, failed)
    assert report["walk"]["completed"]
    assert report["pulses"]["captured"] > 100


@pytest.fixture(scope="module")
def idle_device() -> Iterator[str]:
    """A good link for the cases whose pulse source is bad: the bench stops
    at its plant, before the host loop opens the link, so one device process
    serves them all instead of one each (issue 27)."""
    with device_process("--serial", "pty") as address:
        yield address


@pytest.mark.parametrize(
    ("link", "pulses", "says"),
    [
        ("serial:/dev/fes-no-such-port", "pulsesync", "the host loop"),
        (None, "capture:/nonexistent/outputs.raw", "the bench plant"),
        (None, "scope:1", "pulse source"),
    ],
)
def test_bad_addresses_and_sources_are_one_line(
    tmp_path: Path, script: Path, link: str | None, pulses: str, says: str, idle_device: str
) -> None:
    rc, out, report = bench(script, link or idle_device, pulses, tmp_path / "r.json")
    assert rc == 3, out
    assert says in out and "Traceback" not in out
    assert report is None
