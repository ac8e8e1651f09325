"""Local mode end to end (issue 18): the virtual stimulator in its own process
on a pty, with its muscles and standing model attached and its handle units
playing a walker script; `fes program upload` and `fes program select --local`
from the command line; a monitoring host (`fes program monitor`) killed with
SIGKILL once the patient stands. The device alone stands him up, takes four
steps and sits him down, all in its own log (JSON lines, flushed per entry),
and the simulated quadriceps hold both knees throughout. The walk's exact
lengths are in tests/test_local_sim.py, in simulated time: this is the
real-process smoke."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from hal.configs import CONFIGS_DIR

# Multi-second: a walk on the device on its own, the host killed.
pytestmark = pytest.mark.slow

# The bench's short walk (configs/walker/short-walk.yaml) with four steps of
# its ten: the ten, to the transition, are walked in simulated time
# (tests/test_local_sim.py); this smoke asks that the device walk every step
# of its script on its own once the host is gone, and the six more cost 9 s
# of the suite's wall time (issue 27).
SCRIPT_TEXT = """\
schema_version: 1
kind: walker_script
name: short-walk-four-steps
settle_s: 4.0
events:
  - {t_s: 0.5, handle: right, control: run}
  - {t_s: 3.0, handle: left, control: lateral}
  - {t_s: 3.4, handle: left, control: forward}
  - {t_s: 3.8, handle: left, control: forward}
  - {t_s: 4.5, handle: left, control: swing}
  - {t_s: 6.0, handle: right, control: swing}
  - {t_s: 7.5, handle: left, control: swing}
  - {t_s: 9.0, handle: right, control: swing}
  - {t_s: 10.5, handle: right, control: run}
"""
PATIENT = CONFIGS_DIR / "patients" / "demo-patient.yaml"
WALK = CONFIGS_DIR / "programs" / "standard-walk.yaml"


def fes(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "stimulator.commands.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def read_log(path: Path) -> list[dict[str, Any]]:
    rows = []
    for line in path.read_text().splitlines():
        with contextlib.suppress(json.JSONDecodeError):  # a line being written
            rows.append(json.loads(line))
    return rows


def wait_for(path: Path, predicate: Any, timeout_s: float) -> list[dict[str, Any]]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        rows = read_log(path) if path.exists() else []
        if predicate(rows):
            return rows
        time.sleep(0.1)
    raise AssertionError(f"not in the device log within {timeout_s} s")


def transitions(rows: list[dict[str, Any]]) -> list[str]:
    return [str(r["detail"]).split(":")[0] for r in rows if r["event"] == "local_transition"]


def test_the_device_walks_the_patient_on_its_own_after_the_host_is_killed(
    tmp_path: Path,
) -> None:
    log, store = tmp_path / "device.jsonl", tmp_path / "store.bin"
    script = tmp_path / "walk.yaml"
    script.write_text(SCRIPT_TEXT)
    swings = sum(1 for ev in yaml.safe_load(SCRIPT_TEXT)["events"] if ev["control"] == "swing")
    device = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim.device_main",
            "--serial",
            "pty",
            "--plant",
            "--walker-script",
            str(script),
            "--log",
            str(log),
            "--store",
            str(store),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    monitor: subprocess.Popen[str] | None = None
    try:
        assert device.stdout is not None
        ready = device.stdout.readline().strip()
        assert ready.startswith("READY "), ready
        address = ready.removeprefix("READY ")
        up = fes("program", "upload", str(WALK), "--patient", str(PATIENT), "--slot", "1",
                 "--link", address)  # fmt: skip
        assert up.returncode == 0, up.stderr
        assert "slot 1: standard-walk (walk), 124 bytes" in up.stdout
        listed = fes("program", "list", "--link", address)
        assert listed.returncode == 0 and "valid" in listed.stdout, listed.stdout + listed.stderr
        chosen = fes("program", "select", "1", "--local", "--link", address)
        assert chosen.returncode == 0, chosen.stderr
        monitor = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "stimulator.commands.cli",
                "program",
                "monitor",
                "--link",
                address,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        seen_lines: list[str] = []
        reader = threading.Thread(
            target=lambda: seen_lines.extend(iter(monitor.stdout.readline, "")),  # type: ignore[union-attr]
            daemon=True,
        )
        reader.start()
        # Killed only once it is really monitoring (a loaded machine starts
        # it slowly) and the patient stands.
        deadline = time.monotonic() + 30
        while not any("ProgramStatus: mode LOCAL, slot 1" in x for x in seen_lines):
            assert time.monotonic() < deadline, "the monitor never saw the programme"
            time.sleep(0.05)
        wait_for(log, lambda rows: "STAND_UP -> STANCE" in transitions(rows), 20)
        os.kill(monitor.pid, signal.SIGKILL)
        monitor.wait(timeout=5)
        reader.join(timeout=5)
        rows = wait_for(log, lambda rows: "SIT_DOWN -> STANDBY" in transitions(rows), 60)
        seated_at = next(
            r["t_us"] for r in rows if r["event"] == "local_transition"
            and str(r["detail"]).startswith("SIT_DOWN -> STANDBY")
        )  # fmt: skip

        # The muscles' record runs on past the sit-down (whether the device
        # logged the outputs' last fall as sit_down_complete depends on its tick).
        def settled(rows: list[dict[str, Any]]) -> bool:
            return any(r["event"] == "plant_force_n" and r["t_us"] > seated_at + 200_000
                       for r in rows)  # fmt: skip

        rows = wait_for(log, settled, 10)
    finally:
        if monitor is not None and monitor.poll() is None:
            monitor.kill()
        device.send_signal(signal.SIGTERM)
        device.communicate(timeout=10)
    seen = "".join(seen_lines)
    assert "ProgramStatus: mode LOCAL, slot 1" in seen, seen
    names = [r["event"] for r in rows]
    steps = [t for t in transitions(rows) if t.startswith("STANCE -> SWING_")]
    assert len(steps) == swings == 4, transitions(rows)
    assert transitions(rows)[0] == "STANDBY -> STAND_UP" and transitions(rows)[-1] == (
        "SIT_DOWN -> STANDBY"
    )
    killed_at = next(r["t_us"] for r in rows if r["event"] == "host_link_lost")
    stance_at = next(
        r["t_us"] for r in rows if r["event"] == "local_transition"
        and str(r["detail"]).startswith("STAND_UP -> STANCE")
    )  # fmt: skip
    assert killed_at > stance_at, "the host died with the patient standing"
    # The device walked on after it lost the host, to the sit-down, with no
    # fallback (below): it never dropped him. How much of the walk (all its steps)
    # is exact in simulated time (tests/test_local_sim.py): here it depends
    # on when a loaded machine got round to the kill and the device to its
    # heartbeat timeout (3 of 20 here beside a busy neighbour).
    after = [
        t for r, t in zip([r for r in rows if r["event"] == "local_transition"],
                          transitions(rows), strict=True)
        if r["t_us"] > killed_at
    ]  # fmt: skip
    assert after and after[-1] == "SIT_DOWN -> STANDBY", transitions(rows)
    assert "local_mode_unaffected" in names
    for bad in ("fallback_hold", "nack", "local_kernel_refused", "brown_out", "estop"):
        assert bad not in names, bad
    # The loop through the simulated patient: the device's pulses drive the
    # muscles, the standing model loads each knee with its share of the body.
    forces = [r for r in rows if r["event"] == "plant_force_n"]
    assert forces and all(r["buckled_l"] == 0 and r["buckled_r"] == 0 for r in forces)
    upright = [r for r in forces if stance_at + 500_000 < r["t_us"] < killed_at + 1_000_000]
    assert upright and min(max(r["ch1"], r["ch2"]) for r in upright) > 200, "the knees are held"
