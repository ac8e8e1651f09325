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

The device owns the plant, and it sends the plant's forces (the bench's
force transducers) as ``hal.ipc_messages.PlantForce`` lines on its stdout;
the keeper relays them on its own, after its two start lines, and
:class:`PlantForces` reads them there. Its log is the device's record
only."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import IO, Any

from hal import ipc_messages as wire
from hal import stop_input
from hal.deadline import wait_until
from hal.guard_log import GuardLog
from hal.process_exit import exit_with
from stimulator.clients import pairing_store
from stimulator.errors import StimulatorError
from stimulator.runtime import lifetime

log = logging.getLogger(__name__)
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
        self.forces = PlantForces(self.proc.stdout)
        check = stop_input.status(self.stop_input, STOP_INPUT_CHECK_S)
        if check.report is None:
            self.stop()
            raise DeviceStartError(f"the virtual stimulator's stop input: {check.why}")

    def press_stop(self, timeout_s: float) -> stop_input.StopAnswer:
        """Press the device's stop input (not through the host loop) and
        wait at most ``timeout_s`` for the device's own confirmation."""
        return stop_input.press(self.stop_input, timeout_s)

    def follow_forces(self, on_force: Callable[[dict[str, Any]], None] | None) -> None:
        """The plant's forces from now on (the bench's transducers), from the
        device by IPC: ``{"t_device_us", "force_n": {"1": N, ...}}``."""
        self.forces.follow(on_force)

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
        self.forces.follow(None)
        self.forces.join(1.0)  # the keeper's stdout ends with it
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


def keeper_log_path(device_log: Path) -> Path:
    """The keeper's own record beside the device's log (``device-X.keeper.log``):
    when the console went, which loops it waited for and when the device
    stopped, so a device that outlived its console says why."""
    return device_log.with_name(device_log.stem + ".keeper.log")


def _log_to(path: Path) -> None:
    with contextlib.suppress(OSError):  # no record is no reason to leave a patient's device
        path.parent.mkdir(parents=True, exist_ok=True)
        handler = logging.FileHandler(path, encoding="utf-8")
        handler.setFormatter(logging.Formatter("%(asctime)s.%(msecs)03d %(message)s", "%H:%M:%S"))
        logging.getLogger().addHandler(handler)
        logging.getLogger().setLevel(logging.INFO)


def keeper_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m stimulator.console.device_process")
    parser.add_argument("--profile", required=True)
    parser.add_argument("--log", required=True)
    args = parser.parse_args(argv)
    _log_to(keeper_log_path(Path(args.log)))
    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        log.info("signal %d: the console is gone or asks the device to stop", signum)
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
                sys.executable, "-m", "stimulator.commands.cli", "device", "--serial", "pty",
                "--plant", "--profile", args.profile, "--log", args.log,
                "--stop-input", str(stop_path), "--plant-forces-out",
            ]
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )  # fmt: skip
    assert device.stdout is not None
    print(device.stdout.readline().strip(), flush=True)
    print(f"STOP-INPUT {stop_path}", flush=True)
    threading.Thread(target=_relay, args=(device.stdout,), name="keeper-relay", daemon=True).start()
    watched: set[int] = set()

    def read_stdin() -> None:
        for line in sys.stdin:
            word, _, pid = line.strip().partition(" ")
            if word == "watch" and pid.isdigit():
                watched.add(int(pid))
                log.info("watching loop %s", pid)
        log.info("stdin closed: the console is gone")
        stop.set()

    threading.Thread(target=read_stdin, name="keeper-stdin", daemon=True).start()
    while not stop.is_set() and device.poll() is None:
        stop.wait(0.2)
    running = [pid for pid in list(watched) if _alive(pid)]
    log.info("stopping: device %s, loops still running %s", device.poll(), running)
    if not wait_until(lambda: not any(_alive(pid) for pid in list(watched)), LOOP_GRACE_S, 0.05):
        log.warning("loops %s still running after %.0f s: stopping the device anyway",
                    [pid for pid in list(watched) if _alive(pid)], LOOP_GRACE_S)  # fmt: skip
    if device.poll() is None:
        log.info("loops gone: terminating the device (pid %d)", device.pid)
        device.terminate()
        try:
            device.wait(timeout=DEVICE_STOP_S)
        except subprocess.TimeoutExpired:
            log.warning("the device did not stop in %.0f s: killed", DEVICE_STOP_S)
            device.kill()
            device.wait()
    log.info("device ended (%s): keeper leaves", device.returncode)
    return 0


def _relay(device_out: IO[str]) -> None:
    """The device's plant forces on to the console, as they came (the
    console checks them): a console that stops reading blocks this thread
    only, and the device's own writer drops readings, never its tick."""
    with contextlib.suppress(OSError, ValueError):
        for line in device_out:
            sys.stdout.write(line)
            sys.stdout.flush()


class PlantForces:
    """The keeper's stdout after its two start lines: the device's
    ``PlantForce`` messages, read as they come (the pipe never fills), each
    handed as ``{"t_device_us", "force_n": {channel: N}}`` to the callback
    :meth:`DeviceProcess.follow_forces` set; none is set, none is handed on.
    A line that is not one is logged and dropped."""

    def __init__(self, lines: IO[str]) -> None:
        self.malformed = 0
        self._on_force: Callable[[dict[str, Any]], None] | None = None
        self._guard = GuardLog(log, "a plant force callback")
        self._thread = threading.Thread(
            target=self._run, args=(lines,), name="plant-forces", daemon=True
        )
        self._thread.start()

    def follow(self, on_force: Callable[[dict[str, Any]], None] | None) -> None:
        self._on_force = on_force

    def feed(self, line: str) -> None:
        try:
            reading = wire.decode(line)
        except wire.IpcMessageError as exc:
            self.malformed += 1
            log.warning("dropped a line from the virtual stimulator: %s", exc)
            return
        if not isinstance(reading, wire.PlantForce):
            self.malformed += 1
            log.warning("dropped a %s message from the virtual stimulator", reading.message_type)
            return
        on_force = self._on_force
        if on_force is None:
            return
        # The record's ``bench`` form, as the device log's tail gave it.
        forces = {str(ch): f for ch, f in reading.force_n.items()}
        try:
            on_force({"t_device_us": reading.t_device_us, "force_n": forces})
        except Exception:
            self._guard.failed()

    def _run(self, lines: IO[str]) -> None:
        with contextlib.suppress(OSError, ValueError):  # closed by DeviceProcess.stop
            for line in lines:
                self.feed(line)

    def join(self, timeout_s: float) -> None:
        self._thread.join(timeout_s)


if __name__ == "__main__":
    exit_with(keeper_main())
