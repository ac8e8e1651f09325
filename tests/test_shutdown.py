"""Ctrl-C as a terminal sends it (SIGINT to the foreground process group)
and SIGTERM, in ``fes console`` and ``fes demo``, seated and standing: no
traceback, no process left behind, a standing patient sat down by the
program before the session ends, and the record saying how it ended. And a
wrong device address: one line, exit code 3, nothing recorded."""

from __future__ import annotations

import importlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import Any

import pytest

from stimulator import exit_codes
from tests.console_fixture import children_of, console, fast_program
from tests.proc_status import catches, cpu_s
from tests.session_records import (
    assert_sat_down_by_the_run_button,
    assert_the_device_sat_him_down,
    records,
    stand,
    wait_records,
)
from tests.waiting import eventually
from tests.walker_fixtures import write_walker_script


def _ctrl_c(proc: subprocess.Popen[str]) -> None:
    os.killpg(proc.pid, signal.SIGINT)  # the whole group, as a terminal does


def _long_scenario(tmp: Path) -> Path:
    """configs/scenarios/recovery.yaml with its three muscles four times over."""
    import yaml

    root = Path(__file__).resolve().parent.parent
    scenario = yaml.safe_load((root / "configs/scenarios/recovery.yaml").read_text())
    base_muscles, base_trains = scenario["muscles"], scenario["stimulation"]
    scenario["muscles"] = [{"name": f"{m['name']}_{k}"} for k in range(4) for m in base_muscles]
    scenario["stimulation"] = [
        {**t, "muscle": f"{t['muscle']}_{k}"} for k in range(4) for t in base_trains
    ]
    path = tmp / "recovery-x4.yaml"
    path.write_text(yaml.safe_dump(scenario))
    return path


def _finish(proc: subprocess.Popen[str], timeout_s: float = 30) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout_s)
    return proc.returncode, out, err


@pytest.mark.slow
def test_ctrl_c_in_the_console_while_seated(tmp_path: Path) -> None:
    with console(tmp_path) as c:
        wait_records(c.db, lambda rows: any(k == "telemetry" for k, _ in rows))
        assert len(children_of(tmp_path)) == 3
        _ctrl_c(c.proc)
        code, out, err = _finish(c.proc)
    assert code == exit_codes.INTERRUPTED, out + err
    assert "Traceback" not in err and "Traceback" not in out
    assert "fes console: Ctrl-C (SIGINT): seated and disarmed" in out
    assert children_of(tmp_path) == []
    end = [p for k, p in records(c.db) if k == "session_end"]
    assert end and end[0]["ended"] == "seated and disarmed"
    assert end[0]["reason"] == "Ctrl-C (SIGINT)"


@pytest.mark.slow
def test_ctrl_c_in_the_console_while_standing_sits_the_patient_down_first(tmp_path: Path) -> None:
    with console(tmp_path) as c:
        stand(c)
        wait_records(
            c.db,
            lambda rows: any(k == "telemetry" and p["state"] == "STANCE" for k, p in rows),
        )
        _ctrl_c(c.proc)
        time.sleep(0.3)
        _ctrl_c(c.proc)  # impatient: a second Ctrl-C does not cut the sit-down short
        code, out, err = _finish(c.proc)
    assert code == exit_codes.INTERRUPTED, out + err
    assert "Traceback" not in err and "Traceback" not in out
    assert "the patient is standing (STANCE): sitting him down" in out
    assert "still ending the session" in out
    assert "Ctrl-C (SIGINT): sat the patient down first; seated and disarmed" in out
    assert children_of(tmp_path) == []
    rows = records(c.db)
    assert_sat_down_by_the_run_button(rows)
    (done,) = [p for k, p in rows if k == "done"]
    assert done["sat_down"] and done["ended"] == "seated and disarmed"
    (end,) = [p for k, p in rows if k == "session_end"]
    assert end["ended"] == "sat the patient down first; seated and disarmed"
    assert_the_device_sat_him_down(tmp_path)


@pytest.mark.slow
def test_sigterm_to_the_console_ends_it_the_same_way(tmp_path: Path) -> None:
    with console(tmp_path) as c:
        stand(c)
        wait_records(
            c.db,
            lambda rows: any(k == "telemetry" and p["state"] == "STANCE" for k, p in rows),
        )
        c.proc.send_signal(signal.SIGTERM)
        code, out, err = _finish(c.proc)
    assert code == exit_codes.TERMINATED, out + err
    assert "Traceback" not in err
    assert "SIGTERM: sat the patient down first; seated and disarmed" in out
    assert children_of(tmp_path) == []


def _demo(tmp: Path, script: Path) -> subprocess.Popen[str]:
    # The console tests' program (0.6 s stand-up and sit-down ramps): the
    # same sit-down on a signal, 4 s sooner than the standard walk's.
    return subprocess.Popen(
        [sys.executable, "-m", "stimulator.commands.cli", "demo", "--script", str(script),
         "--program", str(fast_program(tmp)), "--out", str(tmp / "out")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )  # fmt: skip


def _session_end(db: Path) -> dict[str, Any]:
    (end,) = [p for k, p in records(db) if k == "session_end"]
    return end


@pytest.mark.slow
def test_ctrl_c_in_the_demo_while_standing_sits_the_patient_down_first(tmp_path: Path) -> None:
    script = write_walker_script(
        tmp_path, [{"t_s": 0.3, "handle": "right", "control": "run"}], 60.0
    )
    proc = _demo(tmp_path, script)
    assert proc.stdout is not None
    seen = []
    for line in proc.stdout:
        seen.append(line)
        if "-> STANCE" in line:
            break
    _ctrl_c(proc)
    code, out, err = _finish(proc)
    out = "".join(seen) + out
    assert code == exit_codes.INTERRUPTED, out + err
    assert "Traceback" not in err and "Traceback" not in out
    assert "sitting him down before the session ends" in out
    assert "demo interrupted: Ctrl-C (SIGINT): sat the patient down first; seated" in out
    # the program's sit-down, not a stop: SIT_DOWN then STANDBY
    assert out.index("STANCE -> SIT_DOWN: run button") < out.index("SIT_DOWN -> STANDBY")
    report = json.loads((tmp_path / "out" / "demo-report.json").read_text())
    assert report["final_state"] == "STANDBY" and report["sat_down_first"]
    end = _session_end(tmp_path / "out" / "fes-sessions.sqlite")
    assert end["reason"] == "Ctrl-C (SIGINT)" and "sat the patient down first" in end["ended"]


@pytest.mark.slow
def test_ctrl_c_in_the_demo_while_seated(tmp_path: Path) -> None:
    script = write_walker_script(
        tmp_path, [{"t_s": 50.0, "handle": "right", "control": "run"}], 5.0
    )
    proc = _demo(tmp_path, script)
    db = tmp_path / "out" / "fes-sessions.sqlite"
    end = time.monotonic() + 30
    while time.monotonic() < end:
        try:
            if any(k == "telemetry" for k, _ in records(db)):
                break
        except sqlite3.Error:
            pass
        time.sleep(0.1)
    _ctrl_c(proc)
    code, out, err = _finish(proc)
    assert code == exit_codes.INTERRUPTED, out + err
    assert "Traceback" not in err and "Traceback" not in out
    assert "demo interrupted: Ctrl-C (SIGINT): seated and disarmed" in out
    assert "sitting him down" not in out
    assert _session_end(db)["ended"] == "Ctrl-C (SIGINT): seated and disarmed"


def test_ctrl_c_in_a_command_that_does_not_stimulate(tmp_path: Path) -> None:
    """No traceback anywhere: a long simulation interrupted says so."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "stimulator", "simulate", str(_long_scenario(tmp_path)),
         "--out", str(tmp_path / "r.json")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        cwd=Path(__file__).resolve().parent.parent,
    )  # fmt: skip
    # Interrupted once it is past its imports and simulating, judged by the
    # CPU time it has used rather than a wall-clock sleep, which a loaded
    # machine made too short (exit -2) or too long (finished: skipped).
    # Imports take about 0.5-1 s of CPU; recovery.yaml's three muscles alone
    # took about 1.5 s in all once scipy.optimize was imported lazily, and
    # finished before the Ctrl-C (CI: ProcessLookupError), so the scenario
    # runs them four times over (about 4 s more).
    eventually(lambda: cpu_s(proc.pid) >= 1.6 or proc.poll() is not None, 60.0)
    if proc.poll() is not None:
        pytest.skip(f"the simulation ended ({proc.returncode}) before 1.6 s of CPU")
    _ctrl_c(proc)
    code, _out, err = _finish(proc)
    if code == 0:
        pytest.skip("the simulation finished before the Ctrl-C")
    assert code == exit_codes.INTERRUPTED and "Traceback" not in err
    assert err.strip() == "fes simulate: interrupted (Ctrl-C)"


@pytest.mark.parametrize(
    ("sig", "code", "words"),
    [
        (signal.SIGINT, exit_codes.INTERRUPTED, "interrupted (Ctrl-C)"),
        (signal.SIGTERM, exit_codes.TERMINATED, "terminated (SIGTERM)"),
    ],
)
def test_a_signal_while_the_command_is_still_loading_is_one_line(
    tmp_path: Path, sig: signal.Signals, code: int, words: str
) -> None:
    """Ctrl-C in the first second, while ``fes`` is still importing numpy,
    scipy and its backends: the same one line and exit code as later, not a
    KeyboardInterrupt traceback (found in CI: an early Ctrl-C ended the
    command with one, exit -2). Sent once the entry point's handlers are in
    (SIGTERM caught: Python catches only SIGINT by itself; the entry point
    sets both, SIGINT first), at least 0.15 s of CPU in, well inside the
    imports (about 1 s of CPU). Sent at 0.15 s of CPU alone, it came before
    them now and then: Python's own start with the checkout's editable
    install is 0.11-0.13 s of CPU here, the entry point in at 0.18-0.21 s."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "stimulator", "simulate", "configs/scenarios/recovery.yaml",
         "--out", str(tmp_path / "r.json")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        cwd=Path(__file__).resolve().parent.parent,
    )  # fmt: skip
    eventually(
        lambda: (
            (cpu_s(proc.pid) >= 0.15 and catches(proc.pid, signal.SIGTERM))
            or proc.poll() is not None
        ),
        60.0,
        poll_s=0.005,
    )
    os.killpg(proc.pid, sig)
    status, _out, err = _finish(proc)
    assert (status, err.strip()) == (code, f"fes simulate: {words}")
    assert not (tmp_path / "r.json").exists()


def test_the_entry_points_exit_codes_are_the_commands() -> None:
    from stimulator.commands import entry

    assert (entry.INTERRUPTED, entry.TERMINATED) == (
        exit_codes.INTERRUPTED,
        exit_codes.TERMINATED,
    )


def _entry_with(
    monkeypatch: pytest.MonkeyPatch, run: Any, capsys: pytest.CaptureFixture[str]
) -> tuple[int, str, dict[signal.Signals, Any]]:
    """``entry.main`` on a command that is ``run``, the process's SIGINT and
    SIGTERM handlers as it left them (restored for the rest of the suite)."""
    from stimulator.commands import cli, entry

    monkeypatch.setattr(cli, "main", run)
    monkeypatch.setattr(sys, "argv", ["fes", "simulate"])
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        code = entry.main()
        left = {sig: signal.getsignal(sig) for sig in saved}
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
    return code, capsys.readouterr().err, left


def test_a_ctrl_c_outside_the_command_s_own_handling_is_the_same_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Seen in loaded full runs: a Ctrl-C as ``fes simulate`` finished ended
    it by signal (exit -2): the KeyboardInterrupt came after the command's
    own handler had returned."""

    def interrupted_after_the_command() -> int:
        raise KeyboardInterrupt

    code, err, _left = _entry_with(monkeypatch, interrupted_after_the_command, capsys)
    assert (code, err.strip()) == (exit_codes.INTERRUPTED, "fes simulate: interrupted (Ctrl-C)")


def test_a_sigterm_before_the_command_sets_its_own_handler_is_the_same_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Between the entry point's imports and the command's own handlers a
    SIGTERM found the default restored and ended the process by signal; the
    entry point's handler now stays until the command sets its own. Ctrl-C
    is KeyboardInterrupt again by then (the commands handle it)."""
    seen: dict[signal.Signals, Any] = {}

    def terminated_while_parsing() -> int:
        seen.update({sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)})
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):  # the handler runs at the next bytecode
            time.sleep(0.001)
        return 0

    with pytest.raises(SystemExit) as ended:
        _entry_with(monkeypatch, terminated_while_parsing, capsys)
    assert seen[signal.SIGINT] is signal.default_int_handler
    assert ended.value.code == exit_codes.TERMINATED
    assert capsys.readouterr().err.strip() == "fes simulate: terminated (SIGTERM)"


def _build_a_class_while_a_ctrl_c_arrives() -> int:
    """What a command's lazy import does when a Ctrl-C's KeyboardInterrupt
    is raised while a class with a descriptor is built: Python 3.11 hands
    the caller a RuntimeError caused by it."""

    class Interrupted:
        def __set_name__(self, owner: type, name: str) -> None:
            raise KeyboardInterrupt

    type("Built", (), {"field": Interrupted()})
    return 0


def test_a_ctrl_c_wrapped_by_a_class_being_built_is_the_same_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Seen under load: ``fes simulate`` ended in a traceback (exit 1),
    "Error calling __set_name__" caused by the KeyboardInterrupt."""
    from stimulator.commands import cli, entry

    with pytest.raises(RuntimeError) as wrapped:
        _build_a_class_while_a_ctrl_c_arrives()
    assert entry.interrupt_in(wrapped.value, (KeyboardInterrupt,))
    assert not entry.interrupt_in(RuntimeError("no signal"), (KeyboardInterrupt,))
    # Inside the command's handling (cli._interruptible), and outside it.
    code = cli._interruptible("simulate", _build_a_class_while_a_ctrl_c_arrives)
    assert (code, capsys.readouterr().err.strip()) == (
        exit_codes.INTERRUPTED,
        "fes simulate: interrupted (Ctrl-C)",
    )
    code, err, _left = _entry_with(monkeypatch, _build_a_class_while_a_ctrl_c_arrives, capsys)
    assert (code, err.strip()) == (exit_codes.INTERRUPTED, "fes simulate: interrupted (Ctrl-C)")


def test_a_signal_while_the_entry_point_loads_is_acted_on_when_it_has_loaded(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """During the imports a signal is noted, not raised (raised mid-import
    it could be wrapped, swallowed by a finalizer or turn the exit into
    SIGINT's): the command never runs, and the line and the code are the
    signal's."""
    import importlib.abc

    from stimulator.commands import entry

    class SignalDuringTheImport(importlib.abc.MetaPathFinder):
        def find_spec(self, fullname: str, path: object, target: object = None) -> None:
            if fullname == "stimulator.commands.cli":
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(1000):  # the handler runs at the next bytecode
                    time.sleep(0.001)
            return None

    import stimulator.commands

    monkeypatch.delitem(sys.modules, "stimulator.commands.cli")
    monkeypatch.delattr(stimulator.commands, "cli")
    monkeypatch.setattr(sys, "meta_path", [SignalDuringTheImport(), *sys.meta_path])
    monkeypatch.setattr(sys, "argv", ["fes", "simulate"])
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        code = entry.main()
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        sys.modules.pop("stimulator.commands.cli", None)
    assert (code, capsys.readouterr().err.strip()) == (
        exit_codes.TERMINATED,
        "fes simulate: terminated (SIGTERM)",
    )


def test_once_the_command_is_over_a_signal_changes_nothing(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err, left = _entry_with(monkeypatch, lambda: 0, capsys)
    assert (code, err) == (0, "")
    assert left == {signal.SIGINT: signal.SIG_IGN, signal.SIGTERM: signal.SIG_IGN}


# ------------------------------------------------------------ addresses
# Each command checks its address before anything else, whether it runs as
# its own process or as a call: the first case of each test runs the real
# command (``python -m ...``: its exit status, what the process printed),
# the others call the same ``main`` in this process. Why: the console
# imports its server (starlette, SQLAlchemy, numpy) before it looks at the
# address, 4-5 s of CPU a process here, and 14 processes were about half
# of this module's time (issue 27); the check itself is the same code.
IN_PROCESS_TIMEOUT_S = 60  # as the processes' timeout: a command that went on is a failure


class _StillRunning(Exception):
    pass


@contextmanager
def _within(seconds: int) -> Iterator[None]:
    """Fail a call that does not return in time (it would have waited
    on a link or served a page) instead of hanging the suite."""

    def on_alarm(_signum: int, _frame: FrameType | None) -> None:
        raise _StillRunning(f"still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _command(
    module: str, argv: list[str], real: bool, capfd: pytest.CaptureFixture[str]
) -> tuple[int, str, str]:
    """``python -m module *argv``'s exit status, stdout and stderr: as a
    process if ``real``, else its ``main(argv)`` here (no stdin either way)."""
    if real:
        result = subprocess.run(
            [sys.executable, "-m", module, *argv],
            capture_output=True,
            text=True,
            timeout=IN_PROCESS_TIMEOUT_S,
            stdin=subprocess.DEVNULL,
        )
        return result.returncode, result.stdout, result.stderr
    main = importlib.import_module(module).main
    capfd.readouterr()
    try:
        with _within(IN_PROCESS_TIMEOUT_S):
            code = main(argv)
    except BaseException:  # what a process would have printed as it died
        out, err = capfd.readouterr()
        return -1, out, err + traceback.format_exc()
    out, err = capfd.readouterr()
    return code, out, err


BAD_CONSOLE_ADDRESSES = [
    (["--serial", "/dev/ttyUSB9"], "cannot open 'serial:/dev/ttyUSB9'"),
    (["--can", "nosuchif:0"], 'Unknown interface type "nosuchif"'),
    (["--can", "can0"], "--can can0: give INTERFACE:CHANNEL, e.g. socketcan:can0"),
    (["--link", "usb:x"], "unknown link scheme 'usb'"),
]


@pytest.mark.parametrize(("args", "says"), BAD_CONSOLE_ADDRESSES)
def test_the_console_checks_the_address_first(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], args: list[str], says: str
) -> None:
    db = tmp_path / "s.sqlite"
    real = args == BAD_CONSOLE_ADDRESSES[0][0]
    argv = ["console", "--no-browser", "--db", str(db), *args]
    code, out, err = _command("stimulator.commands.cli", argv, real, capfd)
    assert code == exit_codes.LINK, out + err
    assert out == "", "no URL, nothing else"
    lines = err.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], err
    if db.exists():
        conn = sqlite3.connect(db)
        assert conn.execute("SELECT COUNT(*) FROM sessions").fetchone()[0] == 0
        conn.close()
    assert children_of(tmp_path) == []


BAD_ADDRESSES = ["serial:/dev/ttyUSB9", "can:nosuchif:0", "can:can0", "usb:x", "serial:/dev/null"]


@pytest.mark.parametrize("address", BAD_ADDRESSES)
def test_limits_demo_and_the_loop_check_the_address_first(
    address: str, capfd: pytest.CaptureFixture[str]
) -> None:
    real = address == BAD_ADDRESSES[0]
    argv = ["limits-demo", "--link", address]
    code, _out, err = _command("stimulator.commands.cli", argv, real, capfd)
    assert code == exit_codes.LINK
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    code, out, err = _command("stimulator.runtime.loop_main", ["--link", address], real, capfd)
    assert code == exit_codes.LINK and "Traceback" not in err
    (line,) = out.splitlines()
    assert json.loads(line)["type"] == "error"


def _until(proc: subprocess.Popen[str], text: str) -> list[str]:
    assert proc.stdout is not None
    seen = []
    for line in proc.stdout:
        seen.append(line)
        if text in line:
            return seen
    raise AssertionError("".join(seen))


@pytest.mark.slow
def test_ctrl_c_in_the_limits_demo_while_standing(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "stimulator.commands.cli", "limits-demo", "--stance-s", "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    seen = _until(proc, "standing:")
    _ctrl_c(proc)
    code, out, err = _finish(proc)
    out = "".join(seen) + out
    assert code == exit_codes.INTERRUPTED, out + err
    assert "Traceback" not in err and "Traceback" not in out
    assert "Ctrl-C (SIGINT): the patient is standing: sitting him down before exiting" in out
    assert "sat down over 3 s and disarmed" in out


@pytest.mark.slow
def test_ctrl_c_in_the_bench_while_standing(tmp_path: Path) -> None:
    script = write_walker_script(
        tmp_path, [{"t_s": 0.3, "handle": "right", "control": "run"}], 60.0
    )
    report = tmp_path / "bench.json"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "stimulator.commands.cli",
            "bench",
            str(script),
            "--report",
            str(report),
            "--program",
            str(fast_program(tmp_path)),  # 0.6 s ramps, as _demo's
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    seen = _until(proc, "-> STANCE")
    _ctrl_c(proc)  # the device process is in a session of its own: still there for the sit-down
    code, out, err = _finish(proc)
    out = "".join(seen) + out
    assert code == exit_codes.INTERRUPTED, out + err
    assert "Traceback" not in err and "Traceback" not in out
    assert "sitting him down before the session ends" in out
    result = json.loads(report.read_text())
    assert result["final_state"] == "STANDBY" and result["sat_down_first"]
    assert result["ended"] == "seated and disarmed"
    left = subprocess.run(["pgrep", "-f", f"sim.device_main.*{tmp_path}"], capture_output=True)
    assert left.stdout == b"", "the bench's device ended with it"


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_fes_device_ends_with_the_documented_code(sig: int, code: int) -> None:
    """Issue 29, item 3: Ctrl-C in `fes device` exits 130 (SIGTERM 143), as
    the README's table says for every command; it returned 0."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "stimulator", "device", "--serial", "pty"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().startswith("READY ")
        proc.send_signal(sig)
        assert proc.wait(timeout=10) == code
        assert proc.stderr is not None
        assert "Traceback" not in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
