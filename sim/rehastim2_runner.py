"""The RehaStim 2 emulator on a byte stream (a pty master or a TCP port):
one thread reads, answers and ticks every 5 ms on the monotonic clock."""

from __future__ import annotations

import logging
import termios
import threading
import time

from hal.streams import ByteStream, read_available
from sim.pty_link import reset_line_speed
from sim.rehastim2 import RehaStim2Emulator

TICK_S = 0.005
# How often a pty's line speed is put back (sim.pty_link.reset_line_speed),
# so the next client can open it: well below any client's reconnect time.
LINE_RESET_S = 0.1
log = logging.getLogger(__name__)


class RehaStim2Runner:
    def __init__(
        self,
        stream: ByteStream,
        emulator: RehaStim2Emulator | None = None,
        pty_slave_fd: int | None = None,
    ) -> None:
        """``pty_slave_fd``: the emulator's own hold on a pty's slave, whose
        line speed it resets for the next client."""
        self.stream = stream
        self.pty_slave_fd = pty_slave_fd
        self.emulator = emulator or RehaStim2Emulator()
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rehastim2", daemon=True)

    def start(self) -> RehaStim2Runner:
        self._thread.start()
        return self

    def press_emergency_switch(self) -> None:
        with self.lock:
            self.stream.write(self.emulator.press_emergency_switch(time.monotonic()))

    def _run(self) -> None:
        next_tick = next_line_reset = time.monotonic()
        while not self._stop.is_set():
            chunk = read_available(self.stream)
            now = time.monotonic()
            if self.pty_slave_fd is not None and now >= next_line_reset:
                next_line_reset = now + LINE_RESET_S
                try:
                    reset_line_speed(self.pty_slave_fd)
                except (termios.error, OSError) as exc:
                    log.warning("cannot reset the pty's line speed: %s", exc)
            with self.lock:
                out = self.emulator.receive(chunk, now) if chunk else b""
                if now >= next_tick:
                    out += self.emulator.tick(now)
                    next_tick = now + TICK_S
            if out:
                self.stream.write(out)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.stream.close()
