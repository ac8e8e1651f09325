"""The host loop's IPC: malformed commands are reported and ignored."""

from __future__ import annotations

import io
import json
import logging

import numpy as np
import pytest

from control.ipc import StdioIpc
from control.ipc_commands import (
    Arm,
    Command,
    Estop,
    IpcError,
    OwnerGone,
    Press,
    SetCeiling,
    Status,
    encode_command,
    parse_command,
)
from hal.ipc_messages import Emg
from hal.protocol import Control, Handle
from tests.ipc_samples import telemetry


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
        ('{"v": 2, "cmd": "estop"}', "command version 2 .this loop speaks 1."),
        ('{"v": true, "cmd": "estop"}', "command version True"),
        ('{"cmd": "press", "handle": "left", "control": "run", "hold_s": true}', "hold_s True"),
        ('{"cmd": "press", "handle": "left", "control": "run", "t_host_ns": -5}', "t_host_ns -5"),
        ('{"cmd": "press", "handle": "left", "control": "run", "t_host_ns": 1.5}', "t_host_ns 1.5"),
        ('{"cmd": "press", "handle": "left", "control": "run", "t_host_ns": true}', "t_host_ns"),
    ],
)
def test_bad_commands(line: str, expected: str) -> None:
    with pytest.raises(IpcError, match=expected):
        parse_command(line)


def test_good_commands() -> None:
    assert parse_command('{"cmd": "estop"}').name == "estop"
    assert parse_command('{"v": 1, "cmd": "arm"}') == Arm()
    press = parse_command('{"cmd": "press", "handle": "right", "control": "swing"}')
    assert press == Press(Handle.RIGHT, Control.SWING, hold_s=0.1)
    # When it was pressed (the sender's monotonic clock): the loop ages it.
    stamped = parse_command('{"cmd": "press", "handle": "left", "control": "run", "t_host_ns": 7}')
    assert isinstance(stamped, Press) and stamped.t_host_ns == 7
    assert parse_command('{"cmd": "set_ceiling", "channel": 2, "ceiling_ma": 90}') == SetCeiling(
        2, 90.0
    )


@pytest.mark.parametrize(
    "cmd",
    [
        Arm(),
        Status(),
        SetCeiling(3, 120.0),
        Press(Handle.LEFT, Control.FORWARD, 2.0),
        Press(Handle.RIGHT, Control.RUN, 0.1, t_host_ns=123),
    ],
)
def test_what_the_console_sends_is_what_the_loop_reads(cmd: Command) -> None:
    line = encode_command(cmd)
    assert json.loads(line)["v"] == 1 and line.endswith("\n")
    assert parse_command(line) == cmd


def test_owner_gone_is_never_sent() -> None:
    with pytest.raises(IpcError, match="never sent"):
        encode_command(OwnerGone())


def test_serve_reports_errors_and_carries_on() -> None:
    inp = io.StringIO('garbage\n\n{"cmd": "status"}\n')
    out = io.StringIO()
    got: list[Command] = []
    ipc = StdioIpc(inp, out)
    ipc.serve(got.append).join(timeout=2)
    ipc.flush()
    assert got == [Status(), OwnerGone()], "EOF on stdin: the owner went away"
    errors = [json.loads(x) for x in out.getvalue().splitlines()]
    assert errors[0]["type"] == "error" and "not JSON" in errors[0]["detail"]


def test_a_command_line_that_is_not_utf8_is_refused_and_the_pipe_goes_on() -> None:
    """A line that is not UTF-8 gets an Error naming it, and the next line's
    e-stop still arrives: on the loop's stdin as loop_main sets it (text,
    ``surrogateescape``) and on a stream of bytes."""
    sent = b'{"cmd": "status"}\n\xff\xfe{"cmd": \n{"cmd": "estop"}\n'
    for inp in (
        io.TextIOWrapper(io.BytesIO(sent), "utf-8", errors="surrogateescape"),
        io.BytesIO(sent),
    ):
        out = io.StringIO()
        got: list[Command] = []
        ipc = StdioIpc(inp, out)
        ipc.serve(got.append).join(timeout=2)
        ipc.flush()
        assert got == [Status(), Estop(), OwnerGone()], inp
        errors = [json.loads(x) for x in out.getvalue().splitlines()]
        assert errors[0]["type"] == "error" and "not UTF-8" in errors[0]["detail"]


def test_a_pipe_that_fails_is_the_console_gone_not_a_dead_reader(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """A text stream whose decoder fails (or a read error) ends the pipe: the
    loop hears the console gone (it sits a standing patient down, session_end)
    and the log says why, instead of a reader thread dying unnoticed."""
    inp = io.TextIOWrapper(io.BytesIO(b'{"cmd": "status"}\n\xff\n{"cmd": "estop"}\n'), "utf-8")
    got: list[Command] = []
    ipc = StdioIpc(inp, io.StringIO())
    with caplog.at_level(logging.WARNING, logger="control.ipc"):
        ipc.serve(got.append).join(timeout=2)
    assert got and got[-1] == OwnerGone()
    assert "command pipe failed" in caplog.text


def test_a_reader_that_stops_reading_never_blocks_the_sender() -> None:
    import os
    import time

    r, w = os.pipe()  # nobody reads r: the pipe fills after 64 KiB
    ipc = StdioIpc(io.StringIO(""), os.fdopen(w, "w"), max_backlog=100)
    t0 = time.monotonic()
    for k in range(5000):
        ipc.send(telemetry(k, state="x" * 100))
    # Never blocked: 5000 sends take a few ms; the bound is wide for a loaded
    # machine (a blocked writer would hang here for good).
    assert time.monotonic() - t0 < 5.0
    assert ipc.dropped > 0
    os.close(r)


def test_a_handler_that_raises_does_not_end_the_command_channel() -> None:
    inp = io.StringIO('{"cmd": "status"}\n{"cmd": "estop"}\n')
    out = io.StringIO()
    got: list[str] = []

    def handle(cmd: Command) -> None:
        if cmd.name == "status":
            raise RuntimeError("bug in status")
        got.append(cmd.name)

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
    ipc.send(Emg(1, 0.5, 2500.0, np.array([1.234567, np.nan, -0.5, 2])))
    ipc.flush()
    (line,) = out.getvalue().splitlines()
    assert json.loads(line)["samples_mv"] == [1.2346, None, -0.5, 2.0]
    assert "NaN" not in line
