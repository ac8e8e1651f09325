"""The exit codes of every ``fes`` command, one meaning each, so a script can
tell a wrong address from a bad file from an interrupted session."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pydantic stays out of commands that only need a code (fes --help)
    from hal.config_loader import ConfigError

OK = 0
FAILED = 1  # ran, but a check failed, a fit was refused or a session was not as expected
CONFIG = 2  # a bad configuration file or command line: nothing was started
LINK = 3  # the device address is wrong, absent or nothing answers there
DEVICE_REFUSED = 4  # the device refused its set-up (e.g. standing without a fallback)
OUTPUT = 5  # a file or folder it had to write (or read) could not be used
NOT_PAIRED = 6  # this host holds no pairing key for the device, or not the device's
INTERRUPTED = 130  # Ctrl-C (SIGINT): ended safely, the patient seated first
TERMINATED = 143  # SIGTERM: the same

TABLE = (
    (OK, "done"),
    (FAILED, "ran, but a check failed or a result was refused"),
    (CONFIG, "bad configuration file or command line; nothing started"),
    (LINK, "device address wrong, absent, or no device answering"),
    (DEVICE_REFUSED, "the device refused its set-up"),
    (OUTPUT, "a file or folder to write (or read) could not be used"),
    (NOT_PAIRED, "this host is not paired with the device (fes pair --link ADDR)"),
    (INTERRUPTED, "Ctrl-C: ended safely (a standing patient sat down first)"),
    (TERMINATED, "SIGTERM: the same"),
)


def config_failure(exc: ConfigError) -> int:
    """What every command does with a bad configuration file: the error's
    own text (it names the file, the field, the value and the range) as one
    line on stderr, and exit code CONFIG."""
    print(exc, file=sys.stderr)
    return CONFIG
