"""python-can's SLCAN interface with a delimiter *before* every line too.

A serial line to an SLCAN adapter may carry noise (a glitch, another
writer's half line). The adapter collects bytes up to a ``\\r``: noise before
a line that only ends with one becomes part of that line, and the frame in
it is refused (BEL) and lost. A ``\\r`` before each line ends the noise in a
line of its own, which the adapter refuses alone; our adapter takes the
empty line as idle fill (docs/protocol.md, SLCAN), as the serial framing
sends a delimiter before and after every frame. Everything else is
python-can's: it only writes through ``_write``."""

from __future__ import annotations

from can.exceptions import error_check
from can.interfaces.slcan import slcanBus

LEADING_DELIMITER = b"\r"


class DelimitedSlcanBus(slcanBus):
    def _write(self, string: str) -> None:
        with error_check("Could not write to serial device"):
            self.serialPortOrig.write(LEADING_DELIMITER + string.encode() + self.LINE_TERMINATOR)
            self.serialPortOrig.flush()
