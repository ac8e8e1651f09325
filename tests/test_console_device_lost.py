"""Issue 29, item 3: the console tells the truth when the device is gone.

The virtual stimulator's process is paused (SIGSTOP) while the patient
stands: the loop's telemetry says the device no longer answers, the page's
state says since when (wall clock), and Ctrl-C ends the console with what is
known ("device lost at HH:MM:SS …: check the patient"), never "seated" or
"disarmed", which only the device could have confirmed."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from stimulator import exit_codes
from stimulator.console.device_freshness import Freshness, clock, wall_of
from tests.console_fixture import Console, children_of, console
from tests.session_records import records, stand, wait_records

CLOCK = r"\d\d:\d\d:\d\d"


def _state(c: Console) -> dict[str, Any]:
    req = urllib.request.Request(
        c.base + "/api/state", headers={"Authorization": f"Bearer {c.token}"}
    )
    with urllib.request.urlopen(req, timeout=5) as r:
        data: dict[str, Any] = json.loads(r.read())
    return data


def _device_pid(tmp: Path) -> int:
    out = subprocess.run(
        ["pgrep", "-f", f"stimulator.commands.cli device.*{tmp}"], capture_output=True, text=True
    )
    (pid,) = [int(p) for p in out.stdout.split()]
    return pid


def test_freshness_keeps_the_first_loss_and_the_last_answer() -> None:
    f = Freshness().after(True, 100.0, "ARMED").after(True, 101.0, "ARMED")
    assert f.lost_words() is None and f.heard_wall_s == 101.0
    lost = f.after(False, 102.0).after(False, 105.0)
    assert lost.lost_wall_s == 102.0 and lost.heard_wall_s == 101.0
    assert lost.lost_words() == f"device lost at {clock(102.0)} (last heard {clock(101.0)}, ARMED)"
    assert lost.after(True, 106.0, "ARMED").lost_words() is None


def test_a_monotonic_stamp_becomes_wall_clock() -> None:
    # Exact, on one instant given on both clocks.
    mono_ns = 7_000_000_000
    assert wall_of(mono_ns - 2_000_000_000, 1000.0, mono_ns) == 998.0
    assert wall_of(mono_ns + 1_000_000, 1000.0, mono_ns) == 1000.0, "a stamp from the future: now"
    assert wall_of(None, 1000.0, mono_ns) == 1000.0
    # On the real clocks only the direction is certain: the stamp is at least
    # 2 s old when wall_of reads the monotonic clock, later than ``now``; how
    # much later depends on the machine's load (it was once a 0.1 s bound).
    now = time.time()
    ago = time.monotonic_ns() - 2_000_000_000
    assert now - 2.0 - 5.0 < wall_of(ago, now) <= now - 2.0
    assert wall_of(None, now) == now


@pytest.mark.slow
def test_ctrl_c_after_the_device_is_lost_says_what_is_known(tmp_path: Path) -> None:
    with console(tmp_path) as c:
        stand(c)
        wait_records(
            c.db,
            lambda rows: any(k == "telemetry" and p["state"] == "STANCE" for k, p in rows),
        )
        before = _state(c)["device_heard"]
        assert before["lost_wall_s"] is None and before["heard_wall_s"] > time.time() - 5
        pid = _device_pid(tmp_path)
        os.kill(pid, signal.SIGSTOP)
        try:
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                heard = _state(c)["device_heard"]
                if heard["lost_wall_s"] is not None:
                    break
                time.sleep(0.2)
            assert heard["lost_wall_s"] is not None, heard
            assert heard["heard_wall_s"] <= heard["lost_wall_s"]
            assert heard["last_state"] == "ARMED"
            os.killpg(c.proc.pid, signal.SIGINT)  # Ctrl-C, as a terminal sends it
            out, err = c.proc.communicate(timeout=60)
        finally:
            with contextlib.suppress(ProcessLookupError):  # the console ended it
                os.kill(pid, signal.SIGCONT)
    assert c.proc.returncode == exit_codes.INTERRUPTED, out + err
    assert "Traceback" not in out + err
    last = [line for line in out.splitlines() if line.startswith("fes console: Ctrl-C")][-1]
    assert re.search(f"device lost at {CLOCK} \\(last heard {CLOCK}, ARMED\\)", last), last
    assert "check the patient" in last
    assert "seated" not in last and "disarmed" not in last, last
    assert "sat the patient down" not in last, last
    assert "its own fallback holds" in out
    (end,) = [p for k, p in records(c.db) if k == "session_end"]
    assert "check the patient" in end["ended"] and "seated" not in end["ended"]
    assert children_of(tmp_path) == []
