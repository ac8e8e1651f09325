"""Ctrl-C with the output in a pipe (issue 29, item 1): ``fes console
--no-browser | tee log`` and ``fes demo | tee log``, as a shell runs them:
the command and ``tee`` in one process group, so the terminal's Ctrl-C
(SIGINT to the group) ends ``tee`` too and every later write of the command
meets a closed pipe. The sit-down must not depend on those writes: the
patient is sat down by the program, the record and the device log say so,
the command exits with its documented code (130), and a second signal is
still handled. Two ways of piping: stdout alone (``| tee``, stderr on the
terminal, here a file the test reads: no traceback in it) and both
(``2>&1 | tee``: nothing of the command's can be read afterwards, so the
record, the device log and the exit code say what happened).

The sit-down used to die on the first write: the console's end-session
thread on ``BrokenPipeError`` before it told the loop (the loop then held
the patient at 160 mA until the knees buckled; further Ctrl-C and SIGTERM
were ignored); the demo's loop left on the exception and handed the
patient to the device's fallback."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any
from urllib.parse import parse_qs, urlparse

import pytest

from control.walker_fsm import WalkerState
from hal.protocol import Control, DeviceState, Phase
from stimulator import exit_codes
from stimulator.runtime.loop_main import _leave as leave
from stimulator.runtime.session_end import EndRequest, device_seated
from stimulator.safe_output import safe_print
from tests.console_fixture import Console, _reap_loops, children_of, fast_patient_dir, fast_program
from tests.session_records import (
    assert_sat_down_by_the_run_button,
    assert_the_device_sat_him_down,
    records,
    stand,
    wait_records,
)
from tests.waiting import eventually
from tests.walker_fixtures import write_walker_script

END_S = 60.0  # a loaded 2-core machine; the sit-down itself takes a few seconds
PIPINGS = ["stdout", "stdout+stderr"]


@dataclass
class Piped:
    """A command whose output goes into ``tee LOG`` in its process group."""

    proc: subprocess.Popen[bytes]
    tee: subprocess.Popen[bytes]
    log: Path
    stderr: Path | None  # the terminal's stderr when only stdout is piped

    def text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def wait_for(self, words: str, timeout_s: float = 60.0) -> None:
        if not eventually(lambda: words in self.text(), timeout_s, 0.05):
            raise AssertionError(f"never printed {words!r}: {self.text()}")

    def ctrl_c(self) -> None:
        os.killpg(self.tee.pid, signal.SIGINT)  # the group, as a terminal does

    def err(self) -> str:
        return self.stderr.read_text(errors="replace") if self.stderr is not None else ""


def no_exception_text(err: str) -> bool:
    """No traceback and no "Exception ignored" (an unraisable error in a
    finalizer or a thread) on stderr. A guard's warning, one line naming the
    exception it caught ("(SerialTimeoutException: Write timeout)": a send
    that timed out on a loaded machine, stop 37's CI), is the output as
    designed (stimulator/safe_output.py), not a failure."""
    lines = err.splitlines()
    return "Traceback" not in err and not any(line.startswith("Exception") for line in lines)


@contextmanager
def piped(argv: list[str], tmp: Path, piping: str, cwd: Path | None = None) -> Iterator[Piped]:
    log = tmp / "tee.log"
    r, w = os.pipe()
    # tee first: the group leader, as the shell makes the pipeline's first
    # process; the command joins its group.
    tee = subprocess.Popen(["tee", str(log)], stdin=r, stdout=subprocess.DEVNULL, process_group=0)
    err_path = tmp / "stderr.txt" if piping == "stdout" else None
    err = err_path.open("wb") if err_path is not None else None
    try:
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=w,
            stderr=err if err is not None else w,
            process_group=tee.pid,
            cwd=cwd,
        )
    finally:
        os.close(r)
        os.close(w)
        if err is not None:
            err.close()
    try:
        yield Piped(proc, tee, log, err_path)
    finally:
        for p in (proc, tee):
            if p.poll() is None:
                p.kill()
                p.wait()


def _ended(p: Piped) -> int:
    try:
        code = p.proc.wait(timeout=END_S)
    except subprocess.TimeoutExpired:
        # The bug: still holding the patient up. SIGTERM must still end it.
        p.proc.send_signal(signal.SIGTERM)
        try:
            p.proc.wait(timeout=END_S)
        except subprocess.TimeoutExpired:
            raise AssertionError("the command ignored Ctrl-C and SIGTERM") from None
        raise AssertionError(
            f"Ctrl-C did not end the command (SIGTERM did: {p.proc.returncode})"
        ) from None
    assert p.tee.wait(timeout=5) != 0, "tee died of the Ctrl-C, as in a terminal"
    return code


def _console_argv(tmp: Path) -> list[str]:
    patients = fast_patient_dir(tmp)
    return [
        sys.executable, "-m", "stimulator.commands.cli", "console", "--no-browser",
        "--db", str(tmp / "sessions.sqlite"), "--patient", str(patients / "demo-patient.yaml"),
        "--program", str(fast_program(tmp)),
    ]  # fmt: skip


def _console(p: Piped, tmp: Path) -> Console:
    p.wait_for("CONSOLE ")
    line = next(x for x in p.text().splitlines() if x.startswith("CONSOLE "))
    url = line.split()[1]
    parsed = urlparse(url)
    return Console(
        p.proc,  # type: ignore[arg-type]  # only .pid and .poll() are used
        url,
        parse_qs(parsed.query)["token"][0],
        int(parsed.port or 0),
        tmp / "sessions.sqlite",
        tmp / "patients",
    )


RUN_AT_ONCE: list[dict[str, object]] = [{"t_s": 0.3, "handle": "right", "control": "run"}]


def _stand_recorded(c: Console) -> None:
    """Stand the console's patient up, until its record says STANCE."""
    stand(c)
    wait_records(
        c.db, lambda rows: any(k == "telemetry" and p["state"] == "STANCE" for k, p in rows)
    )


@pytest.mark.slow  # real processes, a stand-up and a sit-down
@pytest.mark.parametrize("piping", PIPINGS)
def test_ctrl_c_in_a_piped_console_while_standing_sits_the_patient_down(
    tmp_path: Path, piping: str
) -> None:
    try:
        with piped(_console_argv(tmp_path), tmp_path, piping, cwd=tmp_path) as p:
            c = _console(p, tmp_path)
            _stand_recorded(c)
            p.ctrl_c()
            code = _ended(p)
            err = p.err()
    finally:
        _reap_loops(tmp_path)
    assert code == exit_codes.INTERRUPTED, (code, err)
    assert no_exception_text(err), err
    assert children_of(tmp_path) == []
    rows = records(c.db)
    assert_sat_down_by_the_run_button(rows)
    (end,) = [p for k, p in rows if k == "session_end"]
    assert end["ended"] == "sat the patient down first; seated and disarmed", end
    assert end["reason"] == "Ctrl-C (SIGINT)"
    assert_the_device_sat_him_down(tmp_path)


@pytest.mark.slow
def test_a_second_signal_to_a_piped_console_is_still_handled(tmp_path: Path) -> None:
    """Ctrl-C (``tee`` dies), then SIGTERM while the sit-down runs: the
    console answers it (its words go nowhere: the pipe is closed), the
    sit-down is not cut short, the exit code is the first signal's."""
    try:
        with piped(_console_argv(tmp_path), tmp_path, "stdout+stderr", cwd=tmp_path) as p:
            c = _console(p, tmp_path)
            _stand_recorded(c)
            p.ctrl_c()
            wait_records(
                c.db,
                lambda rows: any(k == "event" and "STANCE -> SIT_DOWN" in p["detail"]
                                 for k, p in rows),
            )  # fmt: skip
            with suppress(ProcessLookupError):
                p.proc.send_signal(signal.SIGTERM)
            code = _ended(p)
    finally:
        _reap_loops(tmp_path)
    assert code == exit_codes.INTERRUPTED
    (end,) = [p for k, p in records(c.db) if k == "session_end"]
    assert end["ended"] == "sat the patient down first; seated and disarmed", end
    assert children_of(tmp_path) == []


@pytest.mark.slow
@pytest.mark.parametrize("piping", PIPINGS)
def test_ctrl_c_in_a_piped_demo_while_standing_sits_the_patient_down(
    tmp_path: Path, piping: str
) -> None:
    out = tmp_path / "out"
    script = write_walker_script(tmp_path, RUN_AT_ONCE, 60.0)
    # The console's fast program (0.6 s ramps): the same sit-down, 4 s sooner.
    argv = [sys.executable, "-m", "stimulator.commands.cli", "demo", "--script", str(script),
            "--program", str(fast_program(tmp_path)), "--out", str(out)]  # fmt: skip
    with piped(argv, tmp_path, piping) as p:
        p.wait_for("-> STANCE")
        p.ctrl_c()
        code = _ended(p)
        err = p.err()
    assert code == exit_codes.INTERRUPTED, (code, err)
    assert no_exception_text(err), err
    (end,) = [q for k, q in records(out / "fes-sessions.sqlite") if k == "session_end"]
    assert end["reason"] == "Ctrl-C (SIGINT)"
    assert end["ended"] == "Ctrl-C (SIGINT): sat the patient down first; seated and disarmed", end
    report = json.loads((out / "demo-report.json").read_text())
    assert report["final_state"] == "STANDBY" and report["sat_down_first"]
    moves = [e["detail"] for e in report["events"] if e["kind"] == "transition"]
    assert moves[-2:] == [
        "STANCE -> SIT_DOWN: run button",
        "SIT_DOWN -> STANDBY: sit-down ramp complete",
    ]
    assert not report["device"]["fallbacks"], "the program sat him down, not the fallback"


# ------------------------------------------------------------ the parts
def test_safe_print_on_a_pipe_whose_reader_has_gone() -> None:
    """No exception; the descriptor then points at /dev/null, so the next
    write (and the interpreter's flush at exit) succeeds into nothing."""
    r, w = os.pipe()
    os.close(r)
    stream = os.fdopen(w, "w")
    try:
        safe_print("the reader has gone", file=stream)
        assert os.readlink(f"/proc/self/fd/{w}") == os.devnull
        safe_print("still nothing raised", file=stream)
        stream.write("buffered" * 1000)
        stream.flush()
    finally:
        stream.close()
    closed = os.fdopen(os.open(os.devnull, os.O_WRONLY), "w")
    closed.close()
    safe_print("a closed file", file=closed)


def _standing_loop() -> Any:
    presses: list[Any] = []
    fsm = SimpleNamespace(run_handle=1, on_event=presses.append, presses=presses)
    program = SimpleNamespace(
        sit_down=SimpleNamespace(ramp_s=3.0),
        limits=SimpleNamespace(max_swing_s=1.5),
        step=SimpleNamespace(quad_return_ramp_s=0.5),
    )
    view = SimpleNamespace(alive=True, phase=Phase.STANCE, state=DeviceState.ARMED)
    return SimpleNamespace(
        state=WalkerState.STANCE, fsm=fsm, now_s=lambda: 1.0, program=program, view=view
    )


def test_a_say_that_raises_never_stops_the_sit_down() -> None:
    """The words go to a closed pipe (a ``say`` that raises, as ``print``
    did): the run button's sit-down is still asked for, the words kept."""

    def say(_text: str) -> None:
        raise BrokenPipeError(32, "Broken pipe")

    end = EndRequest(say=say)
    loop = _standing_loop()
    end.request("Ctrl-C (SIGINT)", signal.SIGINT)
    assert end.step(loop) is False  # not seated yet: the loop goes on
    assert [ev.control for ev in loop.fsm.presses] == [Control.RUN]
    assert end.notes and "sitting him down" in end.notes[0]
    assert end.failures == 0
    loop.state = WalkerState.STANDBY
    loop.view.phase = Phase.SIT_DOWN  # the host seated, the device not yet
    assert end.step(loop) is False
    loop.view.phase = Phase.STANDBY
    assert end.step(loop) is True and end.outcome == "sat down"


def test_the_loop_leaves_only_once_the_device_too_is_seated() -> None:
    """A STANDBY the device refused (a 0 mA still on its way) sends the host
    back into the device's sit-down, which only a loop that goes on ticking
    finishes: the host seated is not enough while the device is armed in
    SIT_DOWN. A device that is lost, or not armed, cannot be waited for."""
    end = EndRequest(say=lambda _text: None)
    loop = _standing_loop()
    end.request("SIGTERM", signal.SIGTERM)
    loop.state = WalkerState.STANDBY
    loop.view.phase = Phase.SIT_DOWN
    assert end.step(loop) is False and end.outcome is None
    assert "still sitting the patient down" in end.notes[0]
    loop.view.state = DeviceState.DISARMED
    assert end.step(loop) is True and end.outcome == "sat down"
    for view in (
        SimpleNamespace(alive=False, phase=Phase.SIT_DOWN, state=DeviceState.ARMED),
        SimpleNamespace(alive=True, phase=None, state=DeviceState.ARMED),
    ):
        end = EndRequest(say=lambda _text: None)
        loop = _standing_loop()
        loop.state, loop.view = WalkerState.STANDBY, view
        end.request("SIGTERM", signal.SIGTERM)
        assert end.step(loop) is True


def test_a_console_gone_ends_the_session_as_a_signal_does_and_logs_its_words(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """The console's pipe closed, with no signal (a loop started by ``fes
    bench``, or a parent death the kernel does not signal): the program's
    sit-down of a standing patient, the loop on until the device too says
    seated, and what would have been said to the console in the log
    (nobody reads the pipe). Found by a review of stop 45's first version,
    which only waited for a seat nobody asked for."""

    def say(_text: str) -> None:
        raise AssertionError("nobody reads the pipe: nothing is said to it")

    end = EndRequest(say=say)
    loop = _standing_loop()
    with caplog.at_level(logging.WARNING, logger="stimulator.runtime.session_end"):
        end.console_gone()
        assert end.step(loop) is False
    assert [ev.control for ev in loop.fsm.presses] == [Control.RUN], "sat down, not left standing"
    assert "the console is gone" in caplog.text and "sitting him down" in caplog.text
    loop.state = WalkerState.STANDBY
    loop.view.phase = Phase.SIT_DOWN
    assert end.step(loop) is False, "the device still sitting him down"
    loop.view.phase = Phase.STANDBY
    assert end.step(loop) is True and end.outcome == "sat down"
    assert end.exit_code == 0


def test_the_end_s_bound_is_not_restarted_by_a_host_state_that_comes_and_goes(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A STANDBY the device refuses, again and again (the keeper resumes the
    host into the device's SIT_DOWN for a ramp each time): the bound runs
    from the request, whatever the host's state does meanwhile."""
    now = [100.0]
    monkeypatch.setattr("stimulator.runtime.session_end.time.monotonic", lambda: now[0])
    end = EndRequest(say=lambda _text: None)
    loop = _standing_loop()
    loop.view.phase = Phase.SIT_DOWN
    end.console_gone()
    bound = end._bound_s(loop)
    left_at = None
    while now[0] < 100.0 + 20 * bound:
        loop.state = WalkerState.STANDBY if (now[0] - 100.0) % 3.1 < 0.1 else WalkerState.SIT_DOWN
        if end.step(loop):
            left_at = now[0] - 100.0
            break
        now[0] += 0.02
    assert left_at is not None and bound < left_at <= bound + 0.05, (left_at, bound)
    assert end.outcome == "sit-down not finished in time"


def test_a_device_holding_him_on_its_fallback_is_not_seated() -> None:
    """After a hand-over the host is in STANDBY while the device's fallback
    may be standing him (FALLBACK_HOLD in STANCE): neither the end's wait nor
    the session's account says seated (the device refuses a disarm there)."""
    loop = _standing_loop()
    loop.state = WalkerState.STANDBY
    for state in (DeviceState.FALLBACK_HOLD, DeviceState.FALLBACK_RAMP):
        loop.view = SimpleNamespace(alive=True, phase=Phase.STANCE, state=state)
        assert not device_seated(loop), state
        loop.program.limits.min_sit_down_s = -0.95  # _leave's wait: 0.05 s

        def disarm() -> None:
            raise AssertionError("a device on its fallback is not disarmed as seated")

        stim: Any = SimpleNamespace(device_view=lambda view=loop.view: view, disarm=disarm)
        ended = leave(stim, loop)
        assert not ended.startswith("seated") and "check the patient" in ended, ended
    loop.view = SimpleNamespace(alive=True, phase=Phase.STANDBY, state=DeviceState.DISARMED)
    assert device_seated(loop)


def test_a_device_that_never_seats_ends_the_wait_at_the_sit_down_s_bound() -> None:
    end = EndRequest(say=lambda _text: None)
    loop = _standing_loop()
    loop.state = WalkerState.STANDBY
    loop.view.phase = Phase.SIT_DOWN
    end.request("SIGTERM", signal.SIGTERM)
    assert end.step(loop) is False
    end.started_s = time.monotonic() - end._bound_s(loop) - 0.1
    assert end.step(loop) is True and end.outcome == "sit-down not finished in time"


def test_a_sit_down_step_that_fails_is_tried_again_then_handed_over() -> None:
    """A step that raises is logged and counted, never raised into the
    loop; the next tick tries again; past the sit-down's time the loop
    leaves (a standing patient goes to the device's fallback)."""
    end = EndRequest()
    loop = _standing_loop()
    calls = []

    def broken(_ev: Any) -> None:
        calls.append(1)
        raise RuntimeError("a bug on the sit-down path")

    loop.fsm.on_event = broken
    end.request("SIGTERM", signal.SIGTERM)
    assert end.step(loop) is False and end.step(loop) is False
    assert len(calls) == 2 and end.failures == 2
    assert end.started_s is not None
    end.started_s -= 60.0  # the sit-down's time is up
    assert end.step(loop) is True
    assert end.outcome == "sit-down not finished in time"


def test_a_sit_down_step_failing_on_every_tick_logs_a_bounded_number_of_tracebacks(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """A step that fails on each tick (50 a second) is counted every time
    but logged at most once per interval (hal.guard_log), with its traceback."""
    end = EndRequest()
    loop = _standing_loop()

    def broken(_ev: Any) -> None:
        raise RuntimeError("a bug on the sit-down path")

    loop.fsm.on_event = broken
    end.request("SIGTERM", signal.SIGTERM)
    with caplog.at_level(logging.ERROR, logger="stimulator.runtime.session_end"):
        for _ in range(200):
            assert end.step(loop) is False
    assert end.failures == 200
    [record] = caplog.records
    assert "a sit-down step failed (SIGTERM)" in record.getMessage()
    assert record.exc_info is not None
