"""Issue 29 item 4: the commands docs/rehastim2.md and docs/console.md show
work as written, run on the simulated devices (a long-running one until it
is ready, then Ctrl-C); and a refused set-up says the device's reason, not
"cannot reach the stimulator"."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.doc_commands import Outcome, argv, commands, run, start

ROOT = Path(__file__).resolve().parent.parent
REHASTIM2_DOC = ROOT / "docs" / "rehastim2.md"
CONSOLE_DOC = ROOT / "docs" / "console.md"
EMULATOR = "fes device --rehastim2 pty"
REAL_PORT = "/dev/ttyUSB0"  # the docs' port: the emulator's pty stands in for it

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _said(outcome: Outcome) -> str:
    return "\n".join(outcome.lines)


def test_the_docs_show_the_commands_the_tests_run() -> None:
    rs2 = commands(REHASTIM2_DOC)
    assert [c.split(" --")[0] for c in rs2] == [
        "fes device", "fes device", "python -m stimulator.runtime.loop_main", "fes console",
    ]  # fmt: skip
    assert all(c.startswith(("fes ", "python ")) for c in commands(CONSOLE_DOC))
    assert len(commands(CONSOLE_DOC)) >= 4


@pytest.mark.parametrize("command", commands(REHASTIM2_DOC))
def test_each_rehastim2_doc_command_works_as_written(command: str) -> None:
    if command.startswith("fes device"):
        port = _free_port()  # the doc's 7001 may be taken on a shared machine
        out = run(command.replace("127.0.0.1:7001", f"127.0.0.1:{port}"), ROOT)
        assert out.ready_line is not None, _said(out)
        address = out.ready_line.split()[1]
        if "--tcp" in command:
            assert address == f"rehastim2:socket://127.0.0.1:{port}"
        else:
            assert re.fullmatch(r"rehastim2:/dev/pts/\d+", address), address
        assert "Traceback" not in _said(out)
        return
    emulator = start(EMULATOR, ROOT)
    try:
        pty = emulator.ready_line.split("rehastim2:", 1)[1]
        extra = " --no-browser" if command.startswith("fes console") else ""
        out = run(command.replace(REAL_PORT, pty) + extra, ROOT)
    finally:
        emulator.stop()
    said = _said(out)
    assert out.ready_line is not None, said
    if command.startswith("python -m stimulator.runtime.loop_main"):
        # the loop's own protocol: its done line says how, exit 0
        assert out.returncode == 0 and '"reason": "Ctrl-C (SIGINT)"' in said, said
    else:
        assert out.returncode == 130, said  # Ctrl-C: ended safely
    assert "Traceback" not in said and "cannot reach" not in said
    if command.startswith("fes console"):
        # the default EMG is left out on a RehaStim 2, and the console says so
        assert "a RehaStim 2 has no EMG suppressor: no EMG is streamed" in said


def test_the_console_doc_commands_work_as_written_in_order(tmp_path: Path) -> None:
    """In the doc's order, on a data folder of their own: the console
    records session 1, which the later commands list, show, export and
    report."""
    env = {**os.environ, "FES_DATA_DIR": str(tmp_path / "data")}
    for command in commands(CONSOLE_DOC):
        out = run(command, tmp_path, timeout_s=120, env=env)
        said = _said(out)
        assert "Traceback" not in said, (command, said)
        if command.startswith("fes console"):
            assert out.ready_line is not None and out.returncode == 130, (command, said)
        else:
            assert out.returncode == 0, (command, said)
    assert (tmp_path / "session-1" / "records.csv").exists()
    assert (tmp_path / "report-1" / "report.html").exists()


# ------------------------------------------------ refusals say their cause
def _console(address: str, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        argv(f"fes console --link {address} --no-browser") + list(extra),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _one_line(result: subprocess.CompletedProcess[str]) -> str:
    lines = [x for x in result.stderr.splitlines() if x.startswith("fes console: ")]
    assert "Traceback" not in result.stderr and "cannot reach" not in result.stderr, result.stderr
    assert not result.stdout.startswith("CONSOLE"), "no session was started"
    return lines[-1]


def test_a_device_in_local_mode_is_named_as_the_cause() -> None:
    device = start("fes device --serial pty", ROOT)
    try:
        address = device.ready_line.split()[1]
        for step in (
            "fes program upload configs/programs/standard-walk.yaml "
            f"--patient configs/patients/demo-patient.yaml --slot 1 --link {address}",
            f"fes program select 1 --local --link {address}",
        ):
            done = subprocess.run(argv(step), cwd=ROOT, capture_output=True, text=True, timeout=120)
            assert done.returncode == 0, done.stderr
        result = _console(address)
    finally:
        device.stop()
    assert result.returncode == 4, result.stderr
    line = _one_line(result)
    assert f"the stimulator at {address} is in local mode" in line
    assert f"'fes program select --remote --link {address}'" in line and "LOCAL_MODE" in line


@pytest.fixture(scope="module")
def idle_emulator() -> Iterator[str]:
    """One RehaStim 2 emulator for the consoles that are refused before they
    start a session: each only opens the link and leaves, so one emulator
    serves them all instead of one each (issue 27)."""
    emulator = start(EMULATOR, ROOT)
    try:
        yield emulator.ready_line.split()[1]
    finally:
        emulator.stop()


def test_emg_asked_of_a_rehastim2_is_refused_naming_the_suppressor(idle_emulator: str) -> None:
    result = _console(
        idle_emulator,
        "--hardware", "configs/hardware/rehastim2.yaml",
        "--patient", "configs/patients/demo-patient-rehastim2.yaml",
        "--allow-no-fallback", "--emg", "1",
    )  # fmt: skip
    assert result.returncode == 4, result.stderr
    line = _one_line(result)
    assert "--emg 1:" in line and "no suppressor" in line and "--emg ''" in line


def test_a_rehastim2_without_its_hardware_profile_says_which_profile(idle_emulator: str) -> None:
    result = _console(idle_emulator)
    assert result.returncode == 2, result.stderr
    line = _one_line(result)
    assert "hardware profile 'mizrahi-6ch' has no rehastim2 section" in line
    assert "--hardware configs/hardware/rehastim2.yaml" in line


def test_the_runner_reads_continuations_and_comments(tmp_path: Path) -> None:
    doc = tmp_path / "d.md"
    doc.write_text("x\n```sh\nfes a \\\n    --b c   # note\n# only a comment\nfes d\n```\n")
    assert commands(doc) == ["fes a --b c", "fes d"]
    assert argv("fes d")[:3] == [sys.executable, "-m", "stimulator.commands.cli"]
