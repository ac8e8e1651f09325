"""The fes command's own bad-input paths: clear message, non-zero exit."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from hal.catalog import CONFIGS_DIR


def fes(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "stimulator.cli", *args], capture_output=True, text=True, timeout=60
    )


def test_device_serves_loopback_only() -> None:
    result = fes("device", "--tcp", "0.0.0.0:7000")
    assert result.returncode != 0 and "loopback only" in result.stderr


def test_device_rejects_unknown_can_mode() -> None:
    result = fes("device", "--can", "usb")
    assert result.returncode != 0 and "use slcan or virtual:CHANNEL" in result.stderr


def test_device_refuses_a_bad_profile(tmp_path: Path) -> None:
    bad = tmp_path / "hw.yaml"
    bad.write_text("schema_version: 1\nkind: hardware_profile\nname: x\nchannel_count: 9\n")
    result = fes("device", "--serial", "pty", "--profile", str(bad))
    assert result.returncode == 2 and "channel_count = 9" in result.stderr


def test_demo_refuses_a_bad_patient_before_touching_the_device(tmp_path: Path) -> None:
    data = yaml.safe_load((CONFIGS_DIR / "patients" / "demo-patient.yaml").read_text())
    data["channels"][0]["ceiling_ma"] = -5
    bad = tmp_path / "p.yaml"
    bad.write_text(yaml.safe_dump(data))
    result = fes("demo", "--patient", str(bad))
    assert result.returncode == 2
    assert "channels[0].ceiling_ma = -5" in result.stderr
    assert "opening" not in result.stdout


def test_demo_reports_an_unreachable_device() -> None:
    result = fes("demo", "--link", "serial:/dev/does-not-exist")
    assert result.returncode == 3
    assert "cannot open 'serial:/dev/does-not-exist'" in result.stderr
    assert "Traceback" not in result.stderr


def test_demo_runs_on_the_simulated_stimulator() -> None:
    result = fes("demo", "--stance-s", "0.5")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "all outputs 0 mA: yes; pulses after the stop: 0" in result.stdout
    assert "device refused on its own" in result.stdout


def test_demo_reports_an_unknown_address_scheme() -> None:
    result = fes("demo", "--link", "usb:x")
    assert result.returncode == 3 and "unknown link scheme 'usb'" in result.stderr
    assert "Traceback" not in result.stderr
