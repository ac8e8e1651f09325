"""The ``fes`` command's entry point (``[project.scripts]``, and
``python -m stimulator``). Loading the command's modules (numpy, scipy,
pydantic, the link backends) takes about a second; a Ctrl-C or SIGTERM in
that second would otherwise end in a KeyboardInterrupt traceback (or a bare
signal death), which no user may see. Here it is noted and, when the
imports end, ends the command with its one line and its exit code, as it
does once the command runs (stimulator/commands/cli.py). Nothing has
started then: there is nothing to stop or sit down.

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


def interrupt_in(exc: BaseException, kinds: tuple[type[BaseException], ...]) -> bool:
    """``exc`` is one of ``kinds``, or Python 3.11's RuntimeError wrapping
    of one: an exception raised inside a ``__set_name__`` (a signal's
    KeyboardInterrupt arriving while a class with a ``cached_property`` is
    built, mid-import) comes out as "RuntimeError: Error calling
    __set_name__" caused by it (seen under load: a Ctrl-C ended ``fes
    simulate`` in a traceback, exit 1)."""
    while exc is not None:
        if isinstance(exc, kinds):
            return True
        if not isinstance(exc, RuntimeError) or exc.__cause__ is None:
            return False
        exc = exc.__cause__
    return False


def main() -> int:
    name = _command_name(sys.argv[1:])
    log_to_terminal()
    arrived: list[signal.Signals] = []

    def loading(signum: int, _frame: FrameType | None) -> None:
        # Noted, not raised: raised in the middle of an import, an exception
        # can come out wrapped (interrupt_in), be swallowed (raised inside a
        # finalizer: the command then ran on as if nobody had pressed), or
        # mark the process as killed by SIGINT whatever it exits with
        # (hal/process_exit.py). The imports end within a second; the
        # signal is acted on then, before anything has started.
        if not arrived:
            arrived.append(signal.Signals(signum))

    def starting(signum: int, _frame: FrameType | None) -> None:
        words, code = WORDS[signal.Signals(signum)]
        safe_print(f"{name}: {words}", file=sys.stderr)
        raise SystemExit(code)

    def interrupted(sig: signal.Signals) -> int:
        words, code = WORDS[sig]
        safe_print(f"{name}: {words}", file=sys.stderr)
        finished(previous)
        return code

    # A signal ignored at start (a background job) stays ignored.
    previous = {sig: signal.getsignal(sig) for sig in WORDS}
    for sig, handler in previous.items():
        if handler is not signal.SIG_IGN:
            signal.signal(sig, loading)
    from stimulator.commands import cli

    if arrived:
        return interrupted(arrived[0])
    # Ctrl-C back to KeyboardInterrupt, which the commands handle (a
    # stimulating one seats the patient on it). SIGTERM ends the process
    # with its line until the command sets its own: restored to the default
    # in between, it ended the process by signal.
    for sig, handler in ((signal.SIGINT, previous[signal.SIGINT]), (signal.SIGTERM, starting)):
        if signal.getsignal(sig) is loading:
            signal.signal(sig, handler)
    if arrived:  # between the look above and the handlers' change
        return interrupted(arrived[0])
    try:
        code = cli.main()
    except (KeyboardInterrupt, RuntimeError) as exc:
        # Outside the command's own handling: parsing its arguments, or just
        # after it returned (a Ctrl-C as a simulation finished). The same
        # one line.
        if not interrupt_in(exc, (KeyboardInterrupt,)):
            raise
        return interrupted(signal.SIGINT)
    finished(previous)
    return code


def finished(previous: Mapping[signal.Signals, object]) -> None:
    """The command is over and its exit code decided: a signal now (the
    interpreter's shutdown) changes nothing, rather than ending it by
    signal or in a traceback."""
    for sig, handler in previous.items():
        if handler is not signal.SIG_IGN:
            signal.signal(sig, signal.SIG_IGN)
