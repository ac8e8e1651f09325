"""The product's host loop, link and a device model on one simulated clock,
advanced by one thread: no threads of their own, no sleeps, no wall clock.

``SimTime`` is the clock (monotonic ns, a ``hal.link_clock.DrivenClock``)
and the world it moves. Its ``step`` is one slice of time, in this order:
the device's step (``DeviceRunner.step``: pulses, timers, status, plants,
then the frames the host sent), every host link's frames handed to
``HostLink.receive`` and its heartbeat ``tick`` when due, every other
peer's step (``attach_peer``: a test's raw peer), the loop's
``tick`` when due (or at once when walker input or posted work woke it, as
``HostLoop.run`` does), one of the loop's pipeline calls (``run_next``),
then the clock moves on.

A call that waits for the device (a command's ack, ``wait_for`` on the
telemetry, ``settle``) waits on the clock, so the clock steps the world
until the answer comes or the timeout passes on simulated time. Waits nest:
a pipeline call waiting for its ack lets the loop tick (the real loop ticks
while the sender thread waits); a wait inside a loop tick (an emergency
stop) steps only the device and the links, never the loop or the pipeline
again. The same inputs give the same run on any machine at any load.

The step is ``step_s`` (cut short to the device's next pulse). With
``idle_step_s`` (``fes evaluate``'s stands: minutes of simulated time) the
clock instead jumps to the next thing due when nothing is in flight: the
device's next timed work (``EventDevice.next_due_in_s``: a pulse, its
status), a link's next heartbeat, the loop's next tick, at most
``idle_step_s`` (within the device's bounded tick, so no clock fault and the
outputs slew as they would). Anything in flight (a frame for the device,
a woken loop, a pipeline call waiting, a raw peer) takes the ``step_s`` step
as before, so a frame reaches the device as soon after it was sent.

The layers: this module knows the device only as ``SteppedDevice``; the
device model (``sim.device_runner.DeviceRunner`` on a
``hal.memory_transport`` end, on this clock) is built by the caller, a test
or ``fes evaluate``, which may import ``sim``."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from control.loop import HostLoop
from hal.host_link import HostLink
from hal.transport import Frame

# The device runner's nominal loop is 1 ms; half of it keeps a pulse within
# 0.5 ms of its time when it is not the next thing due (the step is cut short
# to the device's next pulse when it is).
STEP_S = 0.0005
# The shortest step: a pulse due "now" must not stop the clock.
MIN_STEP_NS = 1_000
# The longest idle jump: the device's bounded tick (sim.device.kernel
# MAX_STEP_US), beyond which a tick interval is a clock fault.
MAX_IDLE_STEP_S = 0.005


class SteppedDevice(Protocol):
    """A device model stepped on the driver's clock (``DeviceRunner``)."""

    def step(self, wait_s: float = 0.0) -> bool: ...

    def next_pulse_in_s(self) -> float: ...


@runtime_checkable
class EventDevice(SteppedDevice, Protocol):
    """A device that says when it next has work (``idle_step_s`` mode)."""

    def next_due_in_s(self) -> float: ...

    def input_waiting(self) -> bool: ...


class HostEnd(Protocol):
    """The host's end of a link, read for it by this driver: a
    ``hal.memory_transport.MemoryTransport``, or any end that never blocks
    on ``recv(0)`` and says when it is closed (``sim.fault_line.LineEnd``)."""

    @property
    def closed(self) -> bool: ...

    def recv(self, timeout_s: float) -> Frame | None: ...


@dataclass(frozen=True)
class _Host:
    transport: HostEnd
    link: HostLink


def _due_or_step(due_ns: int, step_ns: int) -> int:
    """How far the clock may jump for one thing due in ``due_ns``: that far,
    or the short step for one still due (``SimTime._jump_ns``)."""
    return due_ns if due_ns > 0 else step_ns


class SimTime:
    """One simulated clock and the single thread that makes its time pass
    (module docstring). Call it for the time in ns."""

    def __init__(
        self, start_ns: int = 0, step_s: float = STEP_S, idle_step_s: float | None = None
    ) -> None:
        self.now_ns = start_ns
        self.step_ns = round(step_s * 1e9)
        if idle_step_s is not None and not step_s <= idle_step_s <= MAX_IDLE_STEP_S:
            raise ValueError(f"idle_step_s {idle_step_s}: between step_s and {MAX_IDLE_STEP_S} s")
        # None: fixed steps (module docstring).
        self.idle_step_ns = None if idle_step_s is None else round(idle_step_s * 1e9)
        self.device: SteppedDevice | None = None
        self._events: EventDevice | None = None
        self.loop: HostLoop | None = None
        self._hosts: list[_Host] = []
        self._peers: list[Callable[[int], None]] = []
        self._next_tick_ns = 0
        self._in_tick = False
        self._in_call = False
        self._stalled_until_ns = 0
        self._waiters = 0  # waits on a condition in progress (not ``run_for``)
        self.steps = 0

    # ------------------------------------------------------------- clock
    def __call__(self) -> int:
        return self.now_ns

    def seconds(self) -> float:
        return self.now_ns / 1e9

    def wait_for(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Step until ``done()`` or ``timeout_s`` of simulated time passed."""
        deadline_ns = self.now_ns + round(timeout_s * 1e9)
        self._waiters += 1
        try:
            while not done():
                if self.now_ns >= deadline_ns:
                    return False
                self.step()
        finally:
            self._waiters -= 1
        return True

    # ------------------------------------------------------------- world
    def attach_device(self, device: SteppedDevice) -> None:
        if self.idle_step_ns is not None:
            if not isinstance(device, EventDevice):
                raise TypeError("idle_step_s needs a device that says when it is due")
            self._events = device
        self.device = device

    def attach_link(self, link: HostLink, transport: HostEnd) -> None:
        """A host link on this clock, started without its threads
        (``start(connect=False, heartbeat_thread=False, receiver_thread=False)``):
        this driver hands it its frames and ticks its heartbeat. It leaves
        once its transport is closed (a host that went away)."""
        self._hosts.append(_Host(transport, link))

    def attach_peer(self, step: Callable[[int], None]) -> None:
        """Something else on the device's line stepped with the host links,
        on this clock's ns (a test's raw peer: it reads its frames and sends
        its heartbeats when due). It stays for the clock's life: a peer that
        left makes its step do nothing."""
        self._peers.append(step)

    def attach_loop(self, loop: HostLoop) -> None:
        """The loop ticks on this clock from now (its ``sender_thread`` off:
        this driver makes its pipeline's calls)."""
        self.loop = loop
        self._next_tick_ns = self.now_ns + loop.period_ns
        loop.start_stepping()

    def stall_loop(self, t_s: float) -> None:
        """The loop's thread is stuck for ``t_s`` from now (a long posted
        call, a stopped process): no tick, so no proof it is alive; the
        pipeline's sender goes on, as its own thread would."""
        self._stalled_until_ns = self.now_ns + round(t_s * 1e9)

    def detach_loop(self) -> None:
        if self.loop is not None:
            self.loop.stop_stepping()
            self.loop = None

    def step(self) -> None:
        """One slice of simulated time (module docstring)."""
        device = self.device
        # Frames that move this step (for the device, then for a host),
        # while something waits on a condition (an ack, the telemetry): it
        # looks after a ``step_s`` step, as with fixed steps, not after an
        # idle jump. Nothing else reacts to a frame before its own next
        # time due (the loop's tick, the device's input_waiting).
        events = self._events
        moved = events is not None and self._waiters > 0 and events.input_waiting()
        if device is not None:
            device.step(0.0)
        for host in list(self._hosts):
            if host.transport.closed:
                self._hosts.remove(host)
                continue
            received = self._receive(host)
            moved = moved or (received and self._waiters > 0)
            if host.link.heartbeat_due(self.now_ns):
                host.link.tick(self.now_ns)
        for peer in self._peers:
            peer(self.now_ns)
        loop = self.loop
        if loop is not None and not self._in_tick:
            self._tick(loop)
            if not self._in_call:
                self._in_call = True
                try:
                    loop.pipeline.run_next()
                finally:
                    self._in_call = False
        if self.idle_step_ns is None:
            dt_ns = self.step_ns
            if device is not None:
                due_s = device.next_pulse_in_s()
                if not math.isinf(due_s):
                    dt_ns = max(MIN_STEP_NS, min(dt_ns, round(due_s * 1e9)))
        elif moved:
            dt_ns = self.step_ns
        else:
            dt_ns = self._jump_ns(self.idle_step_ns)
        self.now_ns += dt_ns
        self.steps += 1

    def _jump_ns(self, idle_ns: int) -> int:
        """The step in ``idle_step_s`` mode (module docstring)."""
        step_ns = self.step_ns
        device = self._events
        if device is not None and device.input_waiting():
            return step_ns
        if self._peers:
            return step_ns
        loop = self.loop
        now_ns = self.now_ns
        # Whatever was due has just had its step; one still due cannot act
        # (a device without power, a stalled loop): it must not stop the
        # clock, so it gets the short step.
        jump_ns = idle_ns if idle_ns > 0 else step_ns
        if loop is not None and not self._in_tick:
            if loop.inbox.wake.is_set() or not loop.pipeline.idle:
                return step_ns
            if now_ns >= self._stalled_until_ns:
                jump_ns = min(jump_ns, _due_or_step(self._next_tick_ns - now_ns, step_ns))
        for host in self._hosts:
            due = host.link.next_heartbeat_ns(now_ns) - now_ns
            jump_ns = min(jump_ns, _due_or_step(due, step_ns))
        if device is not None:
            due_s = device.next_due_in_s()
            if not math.isinf(due_s):
                jump_ns = min(jump_ns, _due_or_step(round(due_s * 1e9), step_ns))
        return jump_ns

    def _receive(self, host: _Host) -> bool:
        """The host's frames handed to its link; whether there were any."""
        got = False
        while True:
            try:
                frame = host.transport.recv(0.0)
            except OSError:
                return got  # closed under us: it leaves at the next step
            if frame is None:
                return got
            got = True
            host.link.receive(*frame, now_ns=self.now_ns)

    def _tick(self, loop: HostLoop) -> None:
        if self.now_ns < self._stalled_until_ns:
            return
        woken = loop.inbox.wake.is_set()
        due = self.now_ns >= self._next_tick_ns
        if not (woken or due):
            return
        loop.inbox.wake.clear()
        self._in_tick = True
        try:
            loop.tick()
        finally:
            self._in_tick = False
        if due:
            loop.stats.ticks += 1
            self._next_tick_ns += loop.period_ns
            if self._next_tick_ns <= self.now_ns:  # never burst, as ``run``
                self._next_tick_ns = self.now_ns + loop.period_ns

    # ------------------------------------------------------------ driving
    def run_for(self, t_s: float) -> None:
        """Let ``t_s`` of simulated time pass."""
        deadline_ns = self.now_ns + round(t_s * 1e9)
        while self.now_ns < deadline_ns:
            self.step()

    def run_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Step until ``predicate()`` holds (True) or ``timeout_s`` of
        simulated time has passed (False)."""
        return self.wait_for(predicate, timeout_s)
