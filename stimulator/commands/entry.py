"""The ``fes`` command's entry point (``[project.scripts]``, and
``python -m stimulator``). Loading the command's modules (numpy, scipy,
pydantic, the link backends) takes about a second; a Ctrl-C or SIGTERM in
that second would otherwise end in a KeyboardInterrupt traceback (or a bare
signal death), which no user may see. Here it ends with the command's one
line and its exit code, as it does once the command runs (stimulator/commands/cli.py).
Nothing has started then: there is nothing to stop or sit down.

Only this module's imports are cheap (signal, sys, stimulator.safe_output:
os and logging): the exit codes are
repeated here, not imported (stimulator/exit_codes.py pulls in pydantic);
tests/test_shutdown.py checks they agree."""

from __future__ import annotations

import signal
import sys
from types import FrameType
from typing import TYPE_CHECKING

from stimulator.safe_output import log_to_terminal, safe_print

if TYPE_CHECKING:
    from collections.abc import Mapping

INTERRUPTED = 130  # = stimulator.exit_codes.INTERRUPTED
TERMINATED = 143  # = stimulator.exit_codes.TERMINATED
WORDS = {signal.SIGINT: ("interrupted (Ctrl-C)", INTERRUPTED),
         signal.SIGTERM: ("terminated (SIGTERM)", TERMINATED)}  # fmt: skip


def _command_name(argv: list[str]) -> str:
    return f"fes {argv[0]}" if argv and not argv[0].startswith("-") else "fes"


def main() -> int:
    name = _command_name(sys.argv[1:])
    log_to_terminal()

    def starting(signum: int, _frame: FrameType | None) -> None:
        words, code = WORDS[signal.Signals(signum)]
        safe_print(f"{name}: {words}", file=sys.stderr)
        raise SystemExit(code)

    # A signal ignored at start (a background job) stays ignored.
    previous = {sig: signal.getsignal(sig) for sig in WORDS}
    for sig, handler in previous.items():
        if handler is not signal.SIG_IGN:
            signal.signal(sig, starting)
    try:
        try:
            from stimulator.commands import cli
        finally:
            # Ctrl-C back to KeyboardInterrupt, which the commands handle
            # (a stimulating one seats the patient on it). SIGTERM stays
            # here until the command sets its own: restored to the default
            # in between, it ended the process by signal.
            if signal.getsignal(signal.SIGINT) is starting:
                signal.signal(signal.SIGINT, previous[signal.SIGINT])
        code = cli.main()
    except KeyboardInterrupt:
        # Outside the command's own handling: just after the restore above
        # (seen under load: a Ctrl-C at the end of the imports ended the
        # command with exit -2), parsing its arguments, or just after it
        # returned (a Ctrl-C as a simulation finished). The same one line.
        words, code = WORDS[signal.SIGINT]
        safe_print(f"{name}: {words}", file=sys.stderr)
    finished(previous)
    return code


def finished(previous: Mapping[signal.Signals, object]) -> None:
    """The command is over and its exit code decided: a signal now (the
    interpreter's shutdown) changes nothing, rather than ending it by
    signal or in a traceback."""
    for sig, handler in previous.items():
        if handler is not signal.SIG_IGN:
            signal.signal(sig, signal.SIG_IGN)
