"""The fes command's own bad-input paths: clear message, non-zero exit; and
its help texts: every option described, no markup, no internal references."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hal.configs import CONFIGS_DIR
from stimulator.commands.cli import main as cli_main


def fes(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "stimulator.commands.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def fes_here(capfd: pytest.CaptureFixture[str], *args: str) -> subprocess.CompletedProcess[str]:
    """``fes ARGS`` in this process (``main``, as the entry point calls it):
    its exit code and what it wrote to stdout and stderr, at the file
    descriptors as a process of its own would show them. For the commands
    that refuse before they open anything: a process start of its own is
    about a CPU-second each (issue 27), the message and the exit code are
    the same (``test_a_refusal_here_is_the_one_a_process_of_its_own_gives``).
    Not for ``fes device``: it raises its own scheduling priority."""
    capfd.readouterr()
    try:
        code: int | str | None = cli_main(list(args))
    except SystemExit as exc:  # argparse's error and --help, as the interpreter would exit
        code = exc.code
    out, err = capfd.readouterr()
    if isinstance(code, str):  # SystemExit("message"): the interpreter prints it, exits 1
        err, code = err + code + "\n", 1
    return subprocess.CompletedProcess(list(args), code or 0, out, err)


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


@pytest.mark.parametrize(
    ("extra", "named"),
    [(["--insoles"], "--insoles"), (["--cut-at", "2", "--estop-at", "3"], "--cut-at, --estop-at")],
)
def test_bench_options_of_the_hil_bench_without_link_are_refused_in_one_line(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], extra: list[str], named: str
) -> None:
    report = tmp_path / "r.json"
    result = fes_here(
        capfd, "bench", "configs/walker/short-walk.yaml", "--report", str(report), *extra
    )
    assert (result.returncode, result.stderr.strip()) == (2, f"fes bench: {named} needs --link")
    assert not report.exists(), "nothing ran"


def test_demo_refuses_a_bad_patient_before_touching_the_device(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    data = yaml.safe_load((CONFIGS_DIR / "patients" / "demo-patient.yaml").read_text())
    data["channels"][0]["ceiling_ma"] = -5
    bad = tmp_path / "p.yaml"
    bad.write_text(yaml.safe_dump(data))
    result = fes_here(capfd, "demo", "--patient", str(bad))
    assert result.returncode == 2
    assert "channels[0].ceiling_ma = -5" in result.stderr
    assert "opening" not in result.stdout


def test_demo_reports_an_unreachable_device(capfd: pytest.CaptureFixture[str]) -> None:
    result = fes_here(capfd, "limits-demo", "--link", "serial:/dev/does-not-exist")
    assert result.returncode == 3
    assert "cannot open 'serial:/dev/does-not-exist'" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.realtime_flaky(
    reason="the embedded device and the host loop on real time: a starved loop's sit-down "
    "lags the device's output by more than the supervisor's 1 s"
)
def test_limits_demo_runs_on_the_simulated_stimulator() -> None:
    result = fes("limits-demo", "--stance-s", "0.5")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "all outputs 0 mA: yes; pulses after the stop: 0" in result.stdout
    assert "device refused on its own" in result.stdout


def test_demo_reports_an_unknown_address_scheme(capfd: pytest.CaptureFixture[str]) -> None:
    result = fes_here(capfd, "limits-demo", "--link", "usb:x")
    assert result.returncode == 3 and "unknown link scheme 'usb'" in result.stderr
    assert "Traceback" not in result.stderr


def quick_program(tmp: Path) -> Path:
    """The standard walk with its 2 s stand-up and 3 s sit-down ramps at
    0.6 s (as the console tests' program), its 0.8 s swing kept: the walks
    below last 5-6 s instead of 8-10, with the same steps, the same gaps
    between a swing's end and the next press, the same swing refused
    mid-swing (0.5 s into it, 0.3 s before its end) and the same checks."""
    prog = yaml.safe_load((CONFIGS_DIR / "programs" / "standard-walk.yaml").read_text())
    prog["stand_up"]["ramp_s"] = 0.6
    prog["sit_down"]["ramp_s"] = 0.6
    prog["limits"]["min_sit_down_s"] = 0.5
    path = tmp / "quick-walk.yaml"
    path.write_text(yaml.safe_dump(prog))
    return path


@pytest.mark.slow
@pytest.mark.exclusive  # a real-time smoke test: beside the other worker's SCHED_FIFO
# devices and loops (phase 1) its loop was 96 ms late and the device lost
# its heartbeat (suite_under_load, stop 36); alone it meets its deadlines.
@pytest.mark.realtime_flaky(reason="a walk of the embedded device and the host loop on real time")
def test_walker_demo_on_the_embedded_stimulator(tmp_path: Path) -> None:
    script = tmp_path / "walk.yaml"
    script.write_text(
        yaml.safe_dump(
            {
                "schema_version": 1,
                "kind": "walker_script",
                "name": "t",
                "settle_s": 1.5,
                "events": [
                    {"t_s": 0.3, "handle": "right", "control": "run"},
                    # 1.8 s between the swings, as the demo's own script
                    # (configs/walker/walk-then-stand.yaml): 1.5 s left a
                    # late swing's quadriceps still coming back on.
                    {"t_s": 1.5, "handle": "left", "control": "swing"},
                    {"t_s": 3.3, "handle": "right", "control": "swing"},
                    {"t_s": 4.8, "handle": "right", "control": "run"},
                ],
            }
        )
    )
    program = str(quick_program(tmp_path))
    result = fes(
        "demo", "--script", str(script), "--program", program, "--out", str(tmp_path / "out")
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "steps taken          2" in result.stdout and "demo finished: ok" in result.stdout
    assert (tmp_path / "out" / "demo-timeline.png").read_bytes()[:4] == b"\x89PNG"
    report = json.loads((tmp_path / "out" / "demo-report.json").read_text())
    assert report["timing"]["input_to_device_ms"]["n"] >= 3


@pytest.mark.slow
@pytest.mark.realtime_flaky(reason="device, bench and host-loop processes over a pty on real time")
def test_bench_report_over_a_pty(tmp_path: Path) -> None:
    script = tmp_path / "walk.yaml"
    script.write_text(
        yaml.safe_dump(
            {
                "schema_version": 1,
                "kind": "walker_script",
                "name": "b",
                "settle_s": 1.5,
                "events": [
                    {"t_s": 0.3, "handle": "right", "control": "run"},
                    {"t_s": 1.5, "handle": "left", "control": "swing"},
                    {"t_s": 2.0, "handle": "right", "control": "swing"},
                    {"t_s": 3.5, "handle": "right", "control": "run"},
                ],
            }
        )
    )
    report_path = tmp_path / "report.json"
    program = str(quick_program(tmp_path))
    result = fes("bench", str(script), "--report", str(report_path), "--program", program)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(report_path.read_text())
    assert report["steps"] == 1, "the second swing came mid-swing"
    assert [r["detail"] for r in report["refused"]] == ["right swing: another swing in progress"]
    assert report["final_state"] == "STANDBY"
    assert [s[1] for s in report["states"]][:3] == ["STANDBY", "STAND_UP", "STANCE"]
    forces = report["device"]["plant_force_n"]
    assert forces, "the plant closed the loop on the device"
    assert not any(f["buckled_l"] or f["buckled_r"] for f in forces), "the knees held"
    assert report["timing"]["input_to_device_ms"]["n"] >= 3


COMMANDS = [
    "demo", "bench", "limits-demo", "console", "sessions", "report", "calibrate", "evaluate",
    "simulate", "device", "fault-proxy", "config", "config check", "progress",
]  # fmt: skip


def undocumented(text: str) -> list[str]:
    """Options and positionals in an argparse help text that have no description."""
    lines = text.splitlines()
    missing, in_args = [], False
    for i, line in enumerate(lines):
        if re.match(r"^(options|optional arguments|positional arguments):", line):
            in_args = True
            continue
        if in_args and line and not line.startswith(" "):
            in_args = False
        match = re.match(r"^  (\S.*?)(\s{2,}(\S.*))?$", line) if in_args else None
        if match is None or match.group(3):
            continue
        following = lines[i + 1] if i + 1 < len(lines) else ""
        if not re.match(r"^ {10,}\S", following):
            missing.append(match.group(1))
    return missing


@pytest.mark.parametrize("command", COMMANDS)
def test_help_describes_every_option_without_markup_or_issue_numbers(
    command: str, capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # argparse wraps at the terminal's width: a process of its own on a pipe has
    # none and wraps at 80, this one may be on a terminal.
    monkeypatch.setenv("COLUMNS", "80")
    result = fes_here(capfd, *command.split(), "--help")
    assert result.returncode == 0, result.stderr
    text = result.stdout
    assert undocumented(text) == [], text
    assert not re.search(r"\bissue\s*\d", text, re.IGNORECASE), text
    if command not in ("device",):  # sim/device_main.py: not this package's text
        assert "``" not in text, text


def test_the_help_checker_sees_a_missing_description() -> None:
    assert undocumented("options:\n  -h, --help  show help\n  --out OUT\n  --x X       x\n") == [
        "--out OUT"
    ]


def test_simulate_refuses_an_output_format_it_does_not_write(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "x.xlsx"
    minimal = str(CONFIGS_DIR / "scenarios" / "minimal.yaml")
    result = fes_here(capfd, "simulate", minimal, "--out", str(out))
    assert result.returncode == 2
    assert "unknown format '.xlsx'" in result.stderr and "JSON or CSV" in result.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    "args",
    [
        ("console", "--help"),  # the help texts above
        ("limits-demo", "--link", "usb:x"),  # the refusals above
        ("device", "--bogus"),  # a plugin's argparse error (SystemExit(2))
    ],
    ids=["help", "refusal", "plugin-usage"],
)
def test_a_refusal_here_is_the_one_a_process_of_its_own_gives(
    args: tuple[str, ...], capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The real-process smoke of ``fes_here``: the same exit code, stdout and
    stderr as ``python -m stimulator.commands.cli`` on a pipe (but for the
    clock times its lines begin with)."""
    monkeypatch.setenv("COLUMNS", "80")
    here = fes_here(capfd, *args)
    alone = fes(*args)

    def said(text: str) -> str:
        return re.sub(r"(?m)^\[\d\d:\d\d:\d\d\] ", "[time] ", text)

    assert (here.returncode, said(here.stdout), said(here.stderr)) == (
        alone.returncode,
        said(alone.stdout),
        said(alone.stderr),
    )
    assert here.stdout or here.stderr, "it said something"
