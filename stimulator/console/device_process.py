"""The console's default device: the virtual stimulator with a muscle on
every channel, in a process of its own (``fes device --serial pty --plant``)
so the host loop's process holds nothing but the loop — on two cores beside a
browser drawing charts, a device and its muscle models in the loop's process
cost it tens of milliseconds of lateness (bench/console_load.py).

It runs under a small keeper process (``python -m
stimulator.console.device_process``) that ends it after the console's host
loops: when the console goes (closed, Ctrl-C, or killed: the keeper's stdin
closes and its parent-death signal arrives), a loop still sitting a
standing patient down keeps its device until it has finished, and then
neither the loop nor the device outlives the console. The keeper learns
which loops to wait for from ``watch PID`` lines on its stdin.

The console's STOP has a path of its own to this device, the way a wired
stop input has on real hardware (hal/stop_input.py, docs/safety.md): the
device serves its stop input on a Unix socket in a private directory the
keeper makes (mode 0700, removed when the keeper ends), the keeper prints
its path (``STOP-INPUT PATH``) after the device's ``READY`` line, and
:meth:`DeviceProcess.press_stop` presses it and returns the device's own
answer. The console checks at start that the input answers: a stop path
never tried is no stop path.

Its log (JSON lines, flushed per line) doubles as the bench's force
transducers: ``BenchTail`` follows it and hands on each ``plant_force_n``."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

from hal import stop_input
from hal.deadline import wait_until
from stimulator import lifetime, pairing_store
from stimulator.errors import StimulatorError

LOOP_GRACE_S = 30.0  # longest a host loop may take to sit a patient down and leave
DEVICE_STOP_S = 5.0
STOP_INPUT_CHECK_S = 2.0  # the start-up check of the stop input (a loaded laptop)


class DeviceStartError(StimulatorError, RuntimeError):
    pass


class DeviceProcess:
    def __init__(self, hardware: Path, log: Path) -> None:
        self.log = log
        self.proc = lifetime.spawn(
            [
                sys.executable, "-m", "stimulator.console.device_process",
                "--profile", str(hardware), "--log", str(log),
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            start_new_session=True,  # a Ctrl-C for the console is not for the patient's device
        )  # fmt: skip
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline().strip()
        if not line.startswith("READY "):
            self.proc.kill()
            self.proc.wait()
            raise DeviceStartError(f"the virtual stimulator did not start: {line!r}")
        self.address = line.removeprefix("READY ")
        pairing_store.trust_own_virtual_device(self.address)
        self.stop_input = self.proc.stdout.readline().strip().removeprefix("STOP-INPUT ")
        check = stop_input.status(self.stop_input, STOP_INPUT_CHECK_S)
        if check.report is None:
            self.stop()
            raise DeviceStartError(f"the virtual stimulator's stop input: {check.why}")

    def press_stop(self, timeout_s: float) -> stop_input.StopAnswer:
        """Press the device's stop input (not through the host loop) and
        wait at most ``timeout_s`` for the device's own confirmation."""
        return stop_input.press(self.stop_input, timeout_s)

    def watch(self, pid: int) -> None:
        """The keeper keeps the device until this loop has left."""
        if self.proc.stdin is None or self.proc.poll() is not None:
            return
        with contextlib.suppress(OSError):
            self.proc.stdin.write(f"watch {pid}\n")
            self.proc.stdin.flush()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=DEVICE_STOP_S + 2)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for its reaper counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True  # no /proc here: kill(pid, 0) is all there is
    return stat.rsplit(")", 1)[-1].split()[0] != "Z"


def keeper_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m stimulator.console.device_process")
    parser.add_argument("--profile", required=True)
    parser.add_argument("--log", required=True)
    args = parser.parse_args(argv)
    stop = threading.Event()

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    stop_dir = Path(tempfile.mkdtemp(prefix="fes-stop-"))  # 0700: the console user's alone
    try:
        return _keep(args, stop, stop_dir / "stop.sock")
    finally:
        shutil.rmtree(stop_dir, ignore_errors=True)


def _keep(args: argparse.Namespace, stop: threading.Event, stop_path: Path) -> int:
    device = subprocess.Popen(
        lifetime.child_argv(
            [
                sys.executable, "-m", "stimulator.cli", "device", "--serial", "pty", "--plant",
                "--profile", args.profile, "--log", args.log, "--stop-input", str(stop_path),
            ]
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )  # fmt: skip
    assert device.stdout is not None
    print(device.stdout.readline().strip(), flush=True)
    print(f"STOP-INPUT {stop_path}", flush=True)
    watched: set[int] = set()

    def read_stdin() -> None:
        for line in sys.stdin:
            word, _, pid = line.strip().partition(" ")
            if word == "watch" and pid.isdigit():
                watched.add(int(pid))
        stop.set()  # the console is gone

    threading.Thread(target=read_stdin, name="keeper-stdin", daemon=True).start()
    while not stop.is_set() and device.poll() is None:
        stop.wait(0.2)
    wait_until(lambda: not any(_alive(pid) for pid in list(watched)), LOOP_GRACE_S, 0.05)
    if device.poll() is None:
        device.terminate()
        try:
            device.wait(timeout=DEVICE_STOP_S)
        except subprocess.TimeoutExpired:
            device.kill()
            device.wait()
    return 0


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
        if self._stop.is_set():
            return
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


if __name__ == "__main__":
    sys.exit(keeper_main())
