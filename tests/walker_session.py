"""A walker session end to end: the virtual stimulator in one process, the host
loop in another (python -m stimulator.runtime.loop_main), driven over its IPC; the
device's own log (JSON lines, flushed per entry) is the witness. Shared by the
end-to-end test modules."""

from __future__ import annotations

import contextlib
import json
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from hal.configs import CONFIGS_DIR
from stimulator.clients.pairing_store import provision_virtual_devices


def check_full_walk(
    steps: int, state: str, device_log: list[dict[str, Any]], supervisor: list[Any]
) -> None:
    """What a whole walk (four steps, back to STANDBY) must show, over two
    processes (tests/test_walker_e2e.py) and on one clock
    (tests/test_walker_sim.py): the same checks in both."""
    assert steps == 4 and state == "STANDBY", (steps, state)
    assert not [r for r in device_log if r["event"] == "nack"], "the device refused nothing"
    peroneal = [
        r
        for r in device_log
        if r["event"] == "SetChannel" and r["channel"] in (3, 4) and r["current_ma"] > 0
    ]
    assert {r["channel"] for r in peroneal} == {3, 4}
    assert not supervisor, f"a normal walk needs no correction: {supervisor[:3]}"


def fast_configs(tmp: Path, baudrate: int | None = None) -> tuple[Path, Path]:
    hw = yaml.safe_load((CONFIGS_DIR / "hardware" / "mizrahi-6ch.yaml").read_text())
    hw["safe_behaviour"] = {"grace_ms": 600, "ramp_down_ms": 1000}
    if baudrate is not None:
        hw["link"]["serial_baudrate"] = baudrate
    prog = yaml.safe_load((CONFIGS_DIR / "programs" / "standard-walk.yaml").read_text())
    prog["stand_up"]["ramp_s"] = 0.5
    prog["sit_down"]["ramp_s"] = 0.5
    prog["limits"]["min_sit_down_s"] = 0.5
    prog["step"]["swing_s"] = 0.4
    (tmp / "hw.yaml").write_text(yaml.safe_dump(hw))
    (tmp / "prog.yaml").write_text(yaml.safe_dump(prog))
    return tmp / "hw.yaml", tmp / "prog.yaml"


class Session:
    def __init__(
        self,
        tmp: Path,
        device_args: tuple[str, ...] = (),
        host_args: tuple[str, ...] = (),
        baudrate: int | None = None,
    ) -> None:
        # The programme's fixed levels unless a test asks for the standing
        # controller (tests/test_stance_e2e.py): these sessions test the
        # programme, the link and the take-over against known levels.
        if "--controller" not in host_args:
            host_args = ("--controller", "off", *host_args)
        # The device is this session's own: its host takes the factory key
        # (the suite sets FES_PAIRING_KEY already; a bench script does not).
        provision_virtual_devices()
        self.log = tmp / "device.jsonl"
        hw, prog = fast_configs(tmp, baudrate)
        self.device = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sim.device_main",
                "--serial",
                "pty",
                "--log",
                str(self.log),
                "--profile",
                str(hw),
                *device_args,
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.device.stdout is not None
        address = self.device.stdout.readline().split()[1]
        self.host = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "stimulator.runtime.loop_main",
                "--link",
                address,
                "--hardware",
                str(hw),
                "--program",
                str(prog),
                *host_args,
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=(tmp / "host.err").open("w"),
            text=True,
        )
        self.host_err = tmp / "host.err"
        self.lines: queue.Queue[dict[str, Any]] = queue.Queue()
        self.seen: list[dict[str, Any]] = []
        self.cursor = 0
        threading.Thread(target=self._read, daemon=True).start()
        try:
            self.wait(lambda m: m["type"] == "ready", 15)
        except BaseException:
            self.close()  # never leave the two processes behind
            raise

    def _read(self) -> None:
        assert self.host.stdout is not None
        for line in self.host.stdout:
            self.lines.put(json.loads(line))

    def send(self, **cmd: Any) -> None:
        assert self.host.stdin is not None
        self.host.stdin.write(json.dumps(cmd) + "\n")
        self.host.stdin.flush()

    def wait(
        self, pred: Callable[[dict[str, Any]], bool], timeout: float = 10, since: int = 0
    ) -> dict[str, Any]:
        """The first message from index ``since`` on that matches; sets self.cursor
        just past it, so waits can be chained in order."""
        end = time.monotonic() + timeout
        i = since
        while True:
            while i < len(self.seen):
                if pred(self.seen[i]):
                    self.cursor = i + 1
                    return self.seen[i]
                i += 1
            if time.monotonic() >= end:
                events = [m for m in self.seen if m["type"] in ("event", "error")][-8:]
                err = self.host_err.read_text()[-1500:]
                raise AssertionError(
                    f"timed out; last messages: {self.seen[-3:]}; events {events}; "
                    f"host stderr {err}"
                )
            with contextlib.suppress(queue.Empty):
                self.seen.append(self.lines.get(timeout=0.1))

    def drain(self, settle_s: float = 0.0) -> None:
        """Take every line that has arrived (after ``settle_s``) into ``seen``."""
        time.sleep(settle_s)
        while True:
            try:
                self.seen.append(self.lines.get_nowait())
            except queue.Empty:
                return

    def transition(self, to: str, timeout: float = 10) -> None:
        """Wait for the next transition into ``to`` after the last one waited for."""
        self.wait(
            lambda m: m.get("kind") == "transition" and f"-> {to}:" in m["detail"],
            timeout,
            since=self.cursor,
        )

    def status(self) -> dict[str, Any]:
        n = len(self.seen)
        self.send(cmd="status")
        return self.wait(lambda m: m["type"] == "status", since=n)

    def device_log(self) -> list[dict[str, Any]]:
        out = []
        for line in self.log.read_text().splitlines():
            with contextlib.suppress(json.JSONDecodeError):
                out.append(json.loads(line))
        return out

    def close(self) -> None:
        for proc in (self.host, self.device):
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    proc.kill()
