"""A process run as ``python -m MODULE`` ends with the exit code it chose,
even after it handled a Ctrl-C.

CPython (3.8 to at least 3.12) records a KeyboardInterrupt that ends any
code run from a *string* (``exec(text)``, as ``dataclasses`` and
``namedtuple`` build their methods at import time) as "unhandled", even when
a caller catches it; ``Py_RunMain`` then ends a ``-m`` module's process by
killing it with SIGINT after its interpreter has finished, whatever exit
code the module raised. So a Ctrl-C that happened to arrive while an import
built a dataclass, and that the command handled (its one line printed, exit
130 decided), still ended the process with -2: seen in loaded test runs of
``fes simulate`` (tests/test_shutdown.py, 4 in 40 beside two busy loops).
A script file or the ``fes`` console script is not affected, which is why
it was never seen by hand.

The flag is reset at the start of every string evaluation, so one that
completes is what makes the process end with its own exit code. Every
``__main__`` of the packages that handles Ctrl-C exits through
:func:`exit_with`."""

from __future__ import annotations

import sys
from typing import NoReturn


def forget_handled_interrupt() -> None:
    """Clear CPython's "unhandled KeyboardInterrupt" flag (module doc); call
    it once the exit code is decided."""
    exec("None", {})  # a string evaluation that completes: the flag is reset


def exit_with(code: int) -> NoReturn:
    """``sys.exit(code)``, the code kept even after a handled Ctrl-C."""
    forget_handled_interrupt()
    sys.exit(code)
