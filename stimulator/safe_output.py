"""Writing to the terminal without depending on it (issue 29, item 1).

``fes console | tee log``: Ctrl-C ends ``tee`` too (one process group), and
every later write of the command to its stdout (or, with ``2>&1``, its
stderr) meets a closed pipe. Python ignores SIGPIPE, so the write raises
``BrokenPipeError``; one such error on the way to a sit-down once killed the
thread that was to sit the patient down. ``SIGPIPE``'s default action
(``signal.signal(SIGPIPE, SIG_DFL)``) is no remedy: it kills the process,
and the process must live to sit the patient down.

:func:`safe_print` is the one way the shutdown and sit-down path writes to
the terminal: it never raises. A stream whose reader has gone is pointed at
``/dev/null`` (its file descriptor, so the interpreter's own flush at exit,
a thread's last words and the logging module's fallback find nothing to
fail on either), and what is written to it afterwards goes nowhere.
:func:`settle_output` flushes both streams the same way before a command
returns its exit code (a failed flush at exit would turn it into 120).

:func:`log_to_terminal` is how the ``fes`` command's warnings reach its
terminal: one line each, the exception a guard caught named on it but no
traceback (a guard's ``log.exception`` printed one to a demo's patient-side
terminal, stop 35); ``FES_LOG_TRACEBACKS=1`` keeps them for a bench
engineer."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from typing import IO, Any

log = logging.getLogger(__name__)


def safe_print(*parts: Any, file: IO[str] | None = None, flush: bool = True) -> None:
    """``print(*parts, file=file, flush=flush)`` that never raises: words
    for a reader that has gone (or a closed stream) go nowhere."""
    stream = sys.stdout if file is None else file
    try:
        print(*parts, file=stream, flush=flush)
    except (OSError, ValueError):  # BrokenPipeError; a closed file; an unencodable text
        _quiet(stream)
    except RuntimeError:  # a signal handler's print inside another print on this stream
        pass


def settle_output() -> None:
    """Flush stdout and stderr, quieting any whose reader has gone."""
    for stream in (sys.stdout, sys.stderr):
        if stream is None:
            continue
        try:
            stream.flush()
        except (OSError, ValueError):
            _quiet(stream)
        except RuntimeError:
            pass


def _quiet(stream: IO[str]) -> None:
    """Point the stream's descriptor at /dev/null and drop what it still
    holds, so nothing written to it later raises."""
    try:
        fd = stream.fileno()
    except (OSError, ValueError, AttributeError):
        return
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        return
    try:
        os.dup2(devnull, fd)
    except OSError:
        return
    finally:
        os.close(devnull)
    # What the failed write left in the buffer now goes to /dev/null.
    with contextlib.suppress(OSError, ValueError, RuntimeError):
        stream.flush()
    log.debug("fd %d: its reader has gone; writes to it now go to /dev/null", fd)


TRACEBACKS_ENV = "FES_LOG_TRACEBACKS"


class OneLine(logging.Formatter):
    """The message, and the exception (if any) as ``(Type: words)`` on the
    same line."""

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        exc = record.exc_info[1] if record.exc_info else None
        if exc is not None:
            text += f" ({type(exc).__name__}: {exc})"
        return text


class TerminalHandler(logging.Handler):
    """Records to stderr through :func:`safe_print`: a reader that has gone
    never turns a warning into an error of its own."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = self.format(record)
        except Exception:  # a record whose arguments do not fit its message
            text = str(record.msg)
        safe_print(text, file=sys.stderr)


def log_to_terminal() -> logging.Handler:
    """Warnings and worse on stderr, one line each (module docstring),
    instead of the logging module's fallback (message and traceback).
    Once per process: a second call returns the first's handler."""
    root = logging.getLogger()
    for present in root.handlers:
        if isinstance(present, TerminalHandler):
            return present
    handler = TerminalHandler(logging.WARNING)
    if os.environ.get(TRACEBACKS_ENV, "") in ("", "0"):
        handler.setFormatter(OneLine())
    else:
        handler.setFormatter(logging.Formatter("%(message)s"))
    root.addHandler(handler)
    return handler
