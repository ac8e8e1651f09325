"""The console's host loop process logs its warnings (its link's and its
guards') to a file beside the device logs, named in the session record; they
went to /dev/null before (stop 35). Real processes: a console with its own
virtual stimulator, the device stopped with SIGSTOP for a moment."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path

from hal.configs import CONFIGS_DIR
from stimulator.console.state import ConsoleConfig, ConsoleState
from stimulator.data_dir import device_logs_dir
from tests.console_fixture import fast_patient_dir, fast_program
from tests.waiting import eventually

HARDWARE = CONFIGS_DIR / "hardware" / "mizrahi-6ch.yaml"


def _device_pid(state: ConsoleState) -> int:
    assert state.device is not None
    out = subprocess.run(
        ["pgrep", "-P", str(state.device.proc.pid)], capture_output=True, text=True
    )
    (pid,) = (int(c) for c in out.stdout.split())
    return pid


def test_the_loop_s_warnings_reach_its_log_and_the_record_names_it(tmp_path: Path) -> None:
    patients = fast_patient_dir(tmp_path)
    db = tmp_path / "s.sqlite"
    state = ConsoleState(
        ConsoleConfig(
            link="",
            hardware=HARDWARE,
            patient=patients / "demo-patient.yaml",
            program=fast_program(tmp_path),
            db=db,
            patients_dir=patients,
            emg=None,
            own_device=True,
        )
    )
    state.start()
    device = _device_pid(state)
    try:
        log = state.loop_log
        assert log is not None and log.parent == device_logs_dir(db)
        os.kill(device, signal.SIGSTOP)
        time.sleep(0.6)  # past the host's 250 ms device timeout
        os.kill(device, signal.SIGCONT)
        assert eventually(lambda: "DEVICE LOST" in log.read_text(), 10.0), log.read_text()
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(device, signal.SIGCONT)
        state.end_session("test over")
    with sqlite3.connect(db) as con:
        rows = [r[0] for r in con.execute("SELECT meta FROM sessions")]
    assert any(json.loads(m).get("loop_log") == str(log) for m in rows), rows
