"""Ways to reach a virtual stimulator, for the back-to-back conformance suite.
Each backend yields a ``Device`` the host can open (more than once:
reconnection is part of the suite) and tears the device down afterwards.

All but one are real: a pty, a process, TCP, CAN; they run on the wall clock
and the protocol's real timeouts. ``memory-simtime`` is the same device on
an in-memory bus, host and device on one simulated clock driven by the test's
own thread (``tests/sim_world.py``): the suite's assertions, judged without
the wall clock."""

from __future__ import annotations

import os
import subprocess
import sys
import uuid
from collections.abc import Callable, Iterable, Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass

import can
import pytest

from hal.can_transport import CanFrameTransport
from hal.streams import FdStream
from hal.transport import SerialFrameTransport
from sim.device_runner import DeviceRunner
from sim.pty_link import open_pty
from stimulator.clients.client import StimulatorClient
from stimulator.clients.pairing_store import provision_virtual_devices
from tests.sim_world import SimWorld

READY_TIMEOUT_S = 20.0


@contextmanager
def inprocess_pty() -> Iterator[str]:
    pty = open_pty()
    runner = DeviceRunner(SerialFrameTransport(FdStream(pty.master_fd))).start()
    try:
        yield f"serial:{pty.slave_path}"
    finally:
        runner.close()
        os.close(pty.slave_fd)


@contextmanager
def inprocess_can_virtual(prefix: str = "conf") -> Iterator[str]:
    """A virtual device on a python-can virtual bus of its own (a channel
    named ``prefix``-random), in this process."""
    channel = f"{prefix}-{uuid.uuid4().hex[:8]}"
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    runner = DeviceRunner(CanFrameTransport(bus)).start()
    try:
        yield f"can:virtual:{channel}"
    finally:
        runner.close()


@contextmanager
def device_process(*args: str) -> Iterator[str]:
    """``fes device ARGS`` in another process; yields the address it prints.
    Its hosts take the factory key (``provision_virtual_devices``: the suite
    has set it already, a bench script using this has not)."""
    provision_virtual_devices()
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.device_main", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline().strip()
        if not line.startswith("READY "):
            proc.kill()
            _, err = proc.communicate(timeout=5)
            raise RuntimeError(f"device did not start: {line!r} {err}")
        yield line.removeprefix("READY ")
    finally:
        proc.terminate()
        try:
            proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


@dataclass(frozen=True)
class Device:
    """A device the suite reaches: ``open`` a host on it (any number of
    times); ``shared_bus``: a second host can reach it while the first is
    on (CAN), not a serial port's one other end."""

    open: Callable[[float], StimulatorClient]
    shared_bus: bool
    sim_time: bool = False


def at_address(address: str) -> Device:
    return Device(
        lambda alive_timeout_s: StimulatorClient.open(address, alive_timeout_s=alive_timeout_s),
        shared_bus=address.startswith("can:virtual"),
    )


def by_address(backend: Callable[[], AbstractContextManager[str]]) -> Backend:
    @contextmanager
    def device() -> Iterator[Device]:
        with backend() as address:
            yield at_address(address)

    return device


@contextmanager
def memory_simtime() -> Iterator[Device]:
    world = SimWorld()
    yield Device(world.open_client, shared_bus=True, sim_time=True)


Backend = Callable[[], AbstractContextManager[Device]]
SIM_TIME = "memory-simtime"

BACKENDS: dict[str, Backend] = {
    "serial-pty-inprocess": by_address(inprocess_pty),
    "serial-pty-process": by_address(lambda: device_process("--serial", "pty")),
    "serial-tcp-process": by_address(lambda: device_process("--tcp", "127.0.0.1:0")),
    "can-virtual": by_address(inprocess_can_virtual),
    "can-slcan-process": by_address(lambda: device_process("--can", "slcan")),
    SIM_TIME: memory_simtime,
}


@contextmanager
def socketcan(channel: str) -> Iterator[str]:
    bus = can.Bus(interface="socketcan", channel=channel, receive_own_messages=False)
    runner = DeviceRunner(CanFrameTransport(bus)).start()
    try:
        yield f"can:socketcan:{channel}"
    finally:
        runner.close()


# No CAN in this machine's kernel: SocketCAN runs only where asked for, e.g.
# FES_TEST_SOCKETCAN=vcan0 after `ip link add dev vcan0 type vcan && ip link set up vcan0`;
# elsewhere its cases are collected and reported as skipped, with this reason.
SOCKETCAN_CHANNEL = os.environ.get("FES_TEST_SOCKETCAN", "")
SOCKETCAN_SKIP = "SocketCAN: set FES_TEST_SOCKETCAN=vcan0 (a vcan or real CAN interface)"
BACKENDS["can-socketcan"] = by_address(lambda: socketcan(SOCKETCAN_CHANNEL))


def backend_params(names: Iterable[str] | None = None) -> list[object]:
    """Every backend (or those `names`) as a fixture parameter; SocketCAN
    marked, and skipped unless an interface is named; the simulated-time one
    marked ``sim_time`` (deterministic: never rerun)."""
    marks: dict[str, list[pytest.MarkDecorator]] = {
        "can-socketcan": [
            pytest.mark.socketcan,
            pytest.mark.skipif(not SOCKETCAN_CHANNEL, reason=SOCKETCAN_SKIP),
        ],
        SIM_TIME: [pytest.mark.sim_time],
    }
    chosen = sorted(BACKENDS) if names is None else sorted(names)
    unknown = set(chosen) - set(BACKENDS)
    if unknown:
        raise ValueError(f"no such backend: {sorted(unknown)}")
    return [pytest.param(name, marks=marks.get(name, [])) for name in chosen]
