"""A raw peer (tests/raw_peer.py) on a simulated-time world's bus
(tests/sim_world.py): the same frames, checks and waits, with no thread
and no wall clock. The world's clock reads its frames and sends its
heartbeats at each step, and its waits and pauses make that clock's time
pass, so a test written for ``RawPeer`` runs unchanged on it.

``sim_device`` is a device to reach by address, as the real backends'
context managers are: tests written against an address (``peer(address)``)
take a simulated world by the address it is registered under."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from hal.auth import VIRTUAL_DEVICE_KEY
from hal.memory_transport import MemoryTransport
from tests.raw_peer import RawPeer
from tests.sim_world import SimWorld

SIM_PREFIX = "sim-time:"
_worlds: dict[str, SimWorld] = {}
_ids = itertools.count(1)


class SimPeer(RawPeer):
    def __init__(self, world: SimWorld, pairing_key: bytes = VIRTUAL_DEVICE_KEY) -> None:
        self.world = world
        self._end: MemoryTransport = world.bus.attach_host()
        self._heartbeat_period_ns: int | None = None
        self._next_heartbeat_ns = 0
        super().__init__(
            "sim-time",
            listen=False,
            pairing_key=pairing_key,
            transport=self._end,
            entropy=world.entropy("peer"),
        )
        world.clock.attach_peer(self._step)

    def _step(self, now_ns: int) -> None:
        if self._end.closed:
            return
        while (frame := self._end.recv(0.0)) is not None:
            self.take(frame)
        period = self._heartbeat_period_ns
        if period is not None and now_ns >= self._next_heartbeat_ns:
            # As RawPeer's heartbeat thread: one a period, from a period after the start.
            self._next_heartbeat_ns += period
            if self.session is not None:
                self.send(self.frame("HostHeartbeat", {"host_time_ms": 0}))

    def now_s(self) -> float:
        return self.world.clock.seconds()

    def pause(self, t_s: float) -> None:
        self.world.clock.run_for(t_s)

    def wait_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        return self.world.clock.wait_for(done, timeout_s)

    def start_heartbeats(self, period_s: float = 0.05) -> None:
        self._heartbeat_period_ns = round(period_s * 1e9)
        self._next_heartbeat_ns = self.world.clock() + self._heartbeat_period_ns

    def stop_heartbeats(self) -> None:
        self._heartbeat_period_ns = None

    def close(self) -> None:
        self.stop_heartbeats()
        self._end.close()


@contextmanager
def sim_device(world: SimWorld | None = None) -> Iterator[str]:
    """A simulated-time device (a new world unless given), by address."""
    address = f"{SIM_PREFIX}{next(_ids)}"
    _worlds[address] = world if world is not None else SimWorld()
    try:
        yield address
    finally:
        del _worlds[address]


def world_at(address: str) -> SimWorld:
    return _worlds[address]


def open_peer(address: str, pairing_key: bytes = VIRTUAL_DEVICE_KEY) -> RawPeer:
    """A raw peer on the device at ``address``: a real one's transport, or
    the simulated world ``sim_device`` registered under it."""
    if address.startswith(SIM_PREFIX):
        return SimPeer(_worlds[address], pairing_key)
    return RawPeer(address, pairing_key=pairing_key)
