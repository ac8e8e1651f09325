"""The host loop's IPC: malformed commands are reported and ignored."""

from __future__ import annotations

import io
import json
from typing import Any

import numpy as np
import pytest

from control.ipc import IpcError, StdioIpc, parse_command
from hal.protocol import Control, Handle


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("{not json", "not JSON"),
        ("[1, 2]", "expected an object"),
        ('{"cmd": 3}', "expected an object"),
        ('{"cmd": "launch"}', "unknown cmd 'launch'"),
        ('{"cmd": "press", "handle": "middle", "control": "run"}', "handle 'middle'"),
        ('{"cmd": "press", "handle": "left", "control": "jump"}', "control 'jump'"),
        ('{"cmd": "press", "handle": "left", "control": "run", "hold_s": -1}', "hold_s -1"),
        ('{"cmd": "press", "handle": "left", "control": "run", "hold_s": "long"}', "hold_s 'long'"),
        ('{"cmd": "set_ceiling", "channel": 9, "ceiling_ma": 100}', "channel 9"),
        ('{"cmd": "set_ceiling", "channel": 1, "ceiling_ma": 500}', "ceiling_ma 500"),
        ('{"cmd": "set_ceiling", "channel": 1, "ceiling_ma": "lots"}', "ceiling_ma 'lots'"),
        ('{"cmd": "set_ceiling", "channel": true, "ceiling_ma": 100}', "channel True"),
        ('{"cmd": "press", "handle": "left", "control": "run", "t_host_ns": -5}', "t_host_ns -5"),
        ('{"cmd": "press", "handle": "left", "control": "run", "t_host_ns": 1.5}', "t_host_ns 1.5"),
        ('{"cmd": "press", "handle": "left", "control": "run", "t_host_ns": true}', "t_host_ns"),
    ],
)
def test_bad_commands(line: str, expected: str) -> None:
    with pytest.raises(IpcError, match=expected):
        parse_command(line)


def test_good_commands() -> None:
    assert parse_command('{"cmd": "estop"}') == {"cmd": "estop"}
    press = parse_command('{"cmd": "press", "handle": "right", "control": "swing"}')
    assert press == {
        "cmd": "press",
        "handle": Handle.RIGHT,
        "control": Control.SWING,
        "hold_s": 0.1,
    }
    # When it was pressed (the sender's monotonic clock): the loop ages it.
    stamped = parse_command('{"cmd": "press", "handle": "left", "control": "run", "t_host_ns": 7}')
    assert stamped["t_host_ns"] == 7


def test_serve_reports_errors_and_carries_on() -> None:
    inp = io.StringIO('garbage\n\n{"cmd": "status"}\n')
    out = io.StringIO()
    got: list[dict[str, Any]] = []
    ipc = StdioIpc(inp, out)
    ipc.serve(got.append).join(timeout=2)
    ipc.flush()
    assert got == [{"cmd": "status"}, {"cmd": "owner_gone"}], "EOF on stdin: the owner went away"
    errors = [json.loads(x) for x in out.getvalue().splitlines()]
    assert errors[0]["type"] == "error" and "not JSON" in errors[0]["detail"]


def test_a_reader_that_stops_reading_never_blocks_the_sender() -> None:
    import os
    import time

    r, w = os.pipe()  # nobody reads r: the pipe fills after 64 KiB
    ipc = StdioIpc(io.StringIO(""), os.fdopen(w, "w"), max_backlog=100)
    t0 = time.monotonic()
    for k in range(5000):
        ipc.send("telemetry", k=k, pad="x" * 100)
    # Never blocked: 5000 sends take a few ms; the bound is wide for a loaded
    # machine (a blocked writer would hang here for good).
    assert time.monotonic() - t0 < 5.0
    assert ipc.dropped > 0
    os.close(r)


def test_a_handler_that_raises_does_not_end_the_command_channel() -> None:
    inp = io.StringIO('{"cmd": "status"}\n{"cmd": "estop"}\n')
    out = io.StringIO()
    got: list[str] = []

    def handle(cmd: dict[str, Any]) -> None:
        if cmd["cmd"] == "status":
            raise RuntimeError("bug in status")
        got.append(cmd["cmd"])

    ipc = StdioIpc(inp, out)
    ipc.serve(handle).join(timeout=2)
    ipc.flush()
    assert got == ["estop", "owner_gone"], "the e-stop after the failing command still arrives"
    assert "bug in status" in out.getvalue()


def test_emg_samples_are_listed_on_the_writers_thread_with_gaps_as_null() -> None:
    """The loop hands the EMG block's array over as it is; the writer rounds
    it to 0.1 µV and writes a lost sample (NaN, invalid JSON) as null."""
    out = io.StringIO()
    ipc = StdioIpc(io.StringIO(""), out)
    ipc.send("emg", channel=1, t0_s=0.5, samples_mv=np.array([1.234567, np.nan, -0.5, 2]))
    ipc.flush()
    (line,) = out.getvalue().splitlines()
    assert json.loads(line)["samples_mv"] == [1.2346, None, -0.5, 2.0]
    assert "NaN" not in line
