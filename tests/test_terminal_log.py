"""What a guard logs reaches the ``fes`` command's terminal as one line,
never as a traceback (stimulator/safe_output.py: a demo's terminal showed a
guard's DeviceFrameNotAuthentic traceback, stop 35)."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import textwrap
from collections.abc import Iterator

import pytest

from hal.errors import DeviceFrameNotAuthentic
from hal.guard_log import GuardLog
from stimulator.safe_output import TRACEBACKS_ENV, OneLine, log_to_terminal

GUARDED = textwrap.dedent(
    """
    import logging
    from hal.errors import DeviceFrameNotAuthentic
    from hal.guard_log import GuardLog
    from stimulator.safe_output import log_to_terminal
    log_to_terminal()
    guard = GuardLog(logging.getLogger("hal.link_receiver"), "device frame authentication")
    try:
        raise DeviceFrameNotAuthentic("device frame 0x600: no tag")
    except DeviceFrameNotAuthentic:
        guard.failed()
    logging.getLogger("x").info("not for the terminal")
    """
)


def _stderr(env_extra: dict[str, str]) -> str:
    env = {k: v for k, v in os.environ.items() if k != TRACEBACKS_ENV} | env_extra
    done = subprocess.run(
        [sys.executable, "-c", GUARDED], capture_output=True, text=True, env=env, timeout=60
    )
    assert done.returncode == 0, done.stderr
    return done.stderr


def test_a_guard_s_failure_is_one_line_on_the_terminal() -> None:
    err = _stderr({})
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert "device frame authentication failed" in lines[0]
    assert "DeviceFrameNotAuthentic: device frame 0x600: no tag" in lines[0]
    assert "not for the terminal" not in err


def test_a_bench_engineer_may_ask_for_the_traceback() -> None:
    err = _stderr({TRACEBACKS_ENV: "1"})
    assert "Traceback" in err and "no tag" in err


@pytest.fixture
def handler() -> Iterator[logging.Handler]:
    h = log_to_terminal()
    try:
        yield h
    finally:
        logging.getLogger().removeHandler(h)


def test_a_second_call_adds_no_second_handler(handler: logging.Handler) -> None:
    assert log_to_terminal() is handler
    assert sum(h is handler for h in logging.getLogger().handlers) == 1


def test_the_one_line_names_the_exception(handler: logging.Handler) -> None:
    assert isinstance(handler.formatter, OneLine)
    try:
        raise DeviceFrameNotAuthentic("device frame 0x123: tag does not verify")
    except DeviceFrameNotAuthentic:
        record = logging.LogRecord(
            "t", logging.WARNING, __file__, 1, "%s failed", ("it",), sys.exc_info()
        )
    text = handler.format(record)
    assert text == "it failed (DeviceFrameNotAuthentic: device frame 0x123: tag does not verify)"


def test_a_closed_terminal_never_raises(
    handler: logging.Handler, monkeypatch: pytest.MonkeyPatch
) -> None:
    class Gone:
        def write(self, _text: str) -> int:
            raise BrokenPipeError

        def flush(self) -> None:
            raise BrokenPipeError

    monkeypatch.setattr(sys, "stderr", Gone())
    GuardLog(logging.getLogger("t"), "x").logger.warning("still fine")


def test_the_host_loop_process_logs_one_line_each_and_the_console_keeps_its_tracebacks(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``fes bench --link`` hands the loop process's stderr to the bench
    engineer's terminal (a loaded HIL run showed a guard's traceback there,
    stop 37): its ``__main__`` installs the one-line handler, as the
    command's does. The console keeps that stderr in the session's loop log,
    and asks for the tracebacks there."""
    from pathlib import Path

    from stimulator.console import loop_process
    from stimulator.runtime import lifetime

    root = Path(__file__).resolve().parent.parent
    for module in ("stimulator/runtime/loop_main.py", "stimulator/commands/cli.py"):
        text = (root / module).read_text()
        assert "log_to_terminal()" in text[text.rindex('if __name__ == "__main__"') :], module
    seen: dict[str, object] = {}

    class Spawned(Exception):
        pass

    def spawn(argv: list[str], **kwargs: object) -> object:
        seen.update(kwargs)
        raise Spawned

    monkeypatch.setattr(lifetime, "spawn", spawn)
    with pytest.raises(Spawned):
        loop_process.LoopProcess(
            "sim:serial", root, root, root, None, lambda _m: None, stderr=sys.stderr
        )
    env = seen["env"]
    assert isinstance(env, dict) and env[TRACEBACKS_ENV] == "1"
