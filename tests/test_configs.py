"""Invalid configuration: the program refuses and names the file, the field,
the value and the allowed range."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from hal.config_loader import ConfigError, load_model, parse_yaml
from hal.configs import CONFIGS_DIR
from hal.profile import HardwareProfile
from stimulator.commands.config_check import check_file
from stimulator.prescription.patient import PatientProfile

PATIENT = CONFIGS_DIR / "patients" / "demo-patient.yaml"
HARDWARE = CONFIGS_DIR / "hardware" / "mizrahi-6ch.yaml"


def patient_data() -> dict[str, Any]:
    data = yaml.safe_load(PATIENT.read_text())
    assert isinstance(data, dict)
    return data


def write(tmp_path: Path, data: object, name: str = "p.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def test_shipped_configs_are_valid() -> None:
    for path in sorted(CONFIGS_DIR.rglob("*.yaml")):
        check_file(path)


def test_out_of_range_names_file_field_value_and_range(tmp_path: Path) -> None:
    data = patient_data()
    data["channels"][1]["ceiling_ma"] = 450
    path = write(tmp_path, data)
    with pytest.raises(ConfigError) as info:
        load_model(PatientProfile, path)
    text = str(info.value)
    assert str(path) in text
    assert "channels[1].ceiling_ma" in text and "450" in text and "0–400 mA" in text


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda d: d.update(colour="red"), "colour: unknown key"),
        (lambda d: d.pop("patient_id"), "patient_id: missing required field"),
        (lambda d: d["channels"][0].pop("role"), "channels[0].role: missing required field"),
        (lambda d: d["channels"][0].update(role="biceps"), "channels[0].role = 'biceps'"),
        (lambda d: d["channels"][2].update(frequency_hz=5), "allowed 10–50 Hz"),
        (lambda d: d["channels"][2].update(pulse_width_us=500), "allowed 100–300 µs"),
        (lambda d: d["channels"][2].update(electrode_area_cm2=0), "allowed >0–400 cm²"),
        (lambda d: d["channels"][0].update(hold_current_ma=300), "above this channel's ceiling"),
        (lambda d: d["channels"][1].update(channel=1), "channel 1 is configured twice"),
        (lambda d: d["channels"].pop(3), "not mapped: peroneal_r"),
        (lambda d: d.update(schema_version=2), "schema_version = 2"),
        (lambda d: d["channels"][0].update(ceiling_ma="lots"), "ceiling_ma = 'lots'"),
    ],
)
def test_bad_patient_profiles(
    tmp_path: Path, mutate: Callable[[dict[str, Any]], object], expected: str
) -> None:
    data = patient_data()
    mutate(data)
    with pytest.raises(ConfigError) as info:
        load_model(PatientProfile, write(tmp_path, data))
    assert expected in str(info.value)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("schema_version: 1\nkind: patient_profile\nchannels: [\n", "line "),
        ("- just\n- a list\n", "top level must be a mapping"),
        ("", "top level must be a mapping"),
        ("\tkind: x\n", "YAML syntax error"),
    ],
)
def test_broken_yaml(tmp_path: Path, text: str, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_model(PatientProfile, write(tmp_path, text))
    assert expected in str(info.value)


def test_not_utf8_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "bin.yaml"
    path.write_bytes(b"\xff\xfe\x00kind")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_model(HardwareProfile, path)
    with pytest.raises(ConfigError, match="cannot read file"):
        load_model(HardwareProfile, tmp_path / "absent.yaml")


def test_hardware_profile_cannot_widen_the_absolute_range(tmp_path: Path) -> None:
    data = yaml.safe_load(HARDWARE.read_text())
    data["ranges"]["current"]["max_ma"] = 500
    with pytest.raises(ConfigError, match=r"ranges.current.max_ma = 500.*0–400 mA"):
        load_model(HardwareProfile, write(tmp_path, data))


def test_heartbeat_timeout_must_cover_three_periods(tmp_path: Path) -> None:
    data = yaml.safe_load(HARDWARE.read_text())
    data["link"]["heartbeat_timeout_ms"] = 100
    with pytest.raises(ConfigError, match="at least 3 × heartbeat_period_ms"):
        load_model(HardwareProfile, write(tmp_path, data))


def test_patient_checked_against_a_narrower_hardware(tmp_path: Path) -> None:
    hw = yaml.safe_load(HARDWARE.read_text())
    hw["name"] = "small-stim"
    hw["ranges"]["current"]["max_ma"] = 150
    (tmp_path / "hardware").mkdir()
    write(tmp_path / "hardware", hw, "small.yaml")
    data = patient_data()
    data["hardware_profile"] = "small-stim"
    (tmp_path / "patients").mkdir()
    path = write(tmp_path / "patients", data)
    with pytest.raises(ConfigError) as info:
        check_file(path)
    assert "channels[0].ceiling_ma = 220: outside the hardware range (allowed 0–150 mA)" in str(
        info.value
    )


def test_unknown_kind(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="kind = 'recipe': unknown"):
        check_file(write(tmp_path, {"schema_version": 1, "kind": "recipe"}))


def run_fes(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "stimulator.commands.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_cli_config_check(tmp_path: Path) -> None:
    ok = run_fes("config", "check", str(HARDWARE), str(PATIENT))
    assert ok.returncode == 0, ok.stdout + ok.stderr
    data = patient_data()
    data["channels"][0]["frequency_hz"] = 70
    bad = write(tmp_path, data)
    result = run_fes("config", "check", str(HARDWARE), str(bad))
    assert result.returncode == 1
    assert "FAIL" in result.stdout and "channels[0].frequency_hz = 70" in result.stdout
    assert f"ok   {HARDWARE}" in result.stdout, "the good file is still reported good"


def test_cli_warns_about_current_density(tmp_path: Path) -> None:
    data = patient_data()
    data["channels"][2].update(
        ceiling_ma=120, pulse_width_us=300, frequency_hz=50, electrode_area_cm2=4
    )
    result = run_fes("config", "check", str(write(tmp_path, data, "dense.yaml")))
    assert result.returncode == 0
    assert "warning: channel 3" in result.stdout and "mA/cm²" in result.stdout


def test_range_minimum_above_maximum(tmp_path: Path) -> None:
    data = yaml.safe_load(HARDWARE.read_text())
    data["ranges"]["frequency"] = {"min_hz": 40, "max_hz": 20}
    with pytest.raises(ConfigError, match="min_hz 40 is above max_hz 20"):
        load_model(HardwareProfile, write(tmp_path, data))


def test_a_parsed_text_is_remembered_as_a_copy_and_a_bad_one_refused_every_time() -> None:
    """parse_yaml remembers what it parsed (the evaluation reads the same
    plant files once per stand): what it hands out is a fresh copy, so one
    caller's change never reaches the next, and a text that failed is
    parsed, and refused, again."""
    text = "schema_version: 1\nlimits: {ceiling_ma: [100, 120]}\n"
    first = parse_yaml(text, "a.yaml")
    first["limits"]["ceiling_ma"].append(999)
    first["added"] = True
    second = parse_yaml(text, "b.yaml")
    assert second == {"schema_version": 1, "limits": {"ceiling_ma": [100, 120]}}
    assert second is not first and second["limits"] is not first["limits"]
    for _ in range(2):
        with pytest.raises(ConfigError, match="line 3, column 1: YAML syntax error"):
            parse_yaml("a: 1\nb: [1, 2\n", "bad.yaml")
        with pytest.raises(ConfigError, match="top level must be a mapping"):
            parse_yaml("- 1\n- 2\n", "list.yaml")
