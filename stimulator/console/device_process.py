"""The console's default device: the virtual stimulator with a muscle on
every channel, in a process of its own (``fes device --serial pty --plant``)
so the host loop's process holds nothing but the loop — on two cores beside a
browser drawing charts, a device and its muscle models in the loop's process
cost it tens of milliseconds of lateness (bench/console_load.py).

Its log (JSON lines, flushed per line) doubles as the bench's force
transducers: ``BenchTail`` follows it and hands on each ``plant_force_n``."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


class DeviceProcess:
    def __init__(self, hardware: Path, log: Path) -> None:
        self.log = log
        self.proc = subprocess.Popen(
            [
                sys.executable, "-m", "stimulator.cli", "device", "--serial", "pty", "--plant",
                "--profile", str(hardware), "--log", str(log),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            start_new_session=True,  # a Ctrl-C for the console is not for the patient's device
        )  # fmt: skip
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline().strip()
        if not line.startswith("READY "):
            self.proc.kill()
            raise RuntimeError(f"virtual stimulator did not start: {line!r}")
        self.address = line.removeprefix("READY ")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()


class BenchTail:
    """Follows the device log; calls ``on_force`` with {channel: N}."""

    def __init__(self, log: Path, on_force: Callable[[dict[str, Any]], None]) -> None:
        self.log, self.on_force = log, on_force
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-tail", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self.log.exists() and not self._stop.is_set():
            time.sleep(0.05)
        with self.log.open() as fh:
            partial = ""
            while not self._stop.is_set():
                chunk = fh.readline()
                if not chunk:
                    time.sleep(0.05)
                    continue
                partial += chunk
                if not partial.endswith("\n"):
                    continue  # a line still being written
                line, partial = partial, ""
                if '"plant_force_n"' not in line:
                    continue
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:
                    continue
                forces = {k[2:]: v for k, v in entry.items() if k.startswith("ch")}
                self.on_force({"t_device_us": entry.get("t_us"), "force_n": forces})

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1)
