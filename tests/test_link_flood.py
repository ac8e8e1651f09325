"""Input can never starve the stimulation (issue 25, item 3).

The device loop (``DeviceRunner.step``) driven in simulated time, 1 ms a
step, over a fake serial stream that always has bytes: an endless garbage
stream, an endless stream of valid frames of the protocol's size (replayed
and another session's), and one of the shortest frames the framing allows.
Whatever comes, every step emits the pulses that are due, the swing ends on
time, status keeps coming, the link work of a step stays within its budget,
and what is dropped is counted. One end-to-end test floods the device
process's pty for real."""

from __future__ import annotations

import itertools
import logging
import os
import random
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.catalog import load_catalog
from hal.counters import LinkCounters
from hal.deadline import Deadline
from hal.e2e import Freshness
from hal.framing import MAX_WIRE_BYTES, FrameDecoder, FrameReceiver, encode_frame
from hal.protocol import DeviceState, ErrorFlag, NackCode, Phase
from hal.streams import FdStream
from hal.transport import SerialFrameTransport
from sim import device_runner
from sim.device_runner import (
    RX_BYTES_PER_TICK,
    RX_FRAMES_PER_TICK,
    RX_PULLS_PER_TICK,
    DeviceRunner,
)
from sim.pty_link import nonblocking_reader, open_pty
from stimulator.clients.client import PulseEvent, StimulatorClient
from tests.backends import device_process
from tests.firmware_driver import Driver
from tests.safety_configs import standard_config
from tests.seeded_entropy import SeededEntropy
from tests.sim_clock import SimClock

catalog = load_catalog()
STANCE = (1, 2, 5, 6)
PERIOD_US = 50_000  # 20 Hz, the driver's default
TICK_US = 1000
ESTOP_ID = catalog.frame_id("EmergencyStop")


class FloodStream:
    """The device's side of a serial line under a flood: every read finds
    bytes (the flood's units, endlessly; none if ``flood`` is None), and a
    frame the host wrote (``host_write``) is read at the next unit boundary,
    the way whole writes interleave on a pty. Records what the device wrote,
    with the clock's time."""

    def __init__(self, clock: SimClock, flood: Callable[[int], bytes] | None = None) -> None:
        self.clock = clock
        self.flood = flood
        self._unit = bytearray()
        self._units = 0
        self._host: deque[bytes] = deque()
        self.bytes_read = 0
        self.written: list[tuple[int, bytes]] = []

    def host_write(self, wire: bytes) -> None:
        self._host.append(wire)

    @property
    def in_waiting(self) -> int:
        return 1 << 16 if (self._unit or self._host or self.flood) else 0

    def read(self, size: int = 1) -> bytes:
        out = bytearray()
        while len(out) < size:
            if not self._unit:
                if self._host:
                    self._unit += self._host.popleft()
                elif self.flood is not None:
                    self._unit += self.flood(self._units)
                    self._units += 1
                else:
                    break
            take = self._unit[: size - len(out)]
            del self._unit[: len(take)]
            out += take
        self.bytes_read += len(out)
        return bytes(out)

    def write(self, data: bytes) -> int:
        self.written.append((self.clock(), bytes(data)))
        return len(data)

    def close(self) -> None:
        pass


def garbage(seed: int = 3) -> Callable[[int], bytes]:
    rng = random.Random(seed)
    return lambda _i: rng.randbytes(64)


class Rig:
    """A runner on a FloodStream, a protocol host (tests.firmware_driver)
    whose session set-up goes straight to the firmware and whose heartbeats
    go through the stream, interleaved with the flood."""

    def __init__(self) -> None:
        self.clock = SimClock(5_000_000_000)
        self.stream = FloodStream(self.clock)
        self.transport = SerialFrameTransport(self.stream)
        self.runner = DeviceRunner(
            self.transport, clock_ns=self.clock, entropy=SeededEntropy(0, "device")
        )
        self.t0_ns = self.clock.now_ns
        self.host = Driver()
        self.host.fw = self.runner.firmware
        self._hb_due_us = 0
        self.link_work: list[tuple[int, int]] = []  # per step: bytes read, frames handed
        self._handed = 0
        handle = self.runner._handle

        def counting(frame_id: int, data: bytes) -> None:
            self._handed += 1
            handle(frame_id, data)

        self.runner._handle = counting  # type: ignore[method-assign]

    def now_us(self) -> int:
        return self.runner.now_us()

    def step_ms(self, n: int = 1, heartbeats: bool = True) -> None:
        for _ in range(n):
            self.clock.now_ns += TICK_US * 1000
            now = self.now_us()
            self.host.now_us = now
            if heartbeats and self.host.session is not None and now >= self._hb_due_us:
                hb = self.host.frame("HostHeartbeat", {"host_time_ms": now // 1000})
                self.stream.host_write(encode_frame(*hb))
                tag = self.host.tags.get(hb)  # protocol 3: its Authenticator follows
                if tag is not None:
                    self.stream.host_write(encode_frame(*tag))
                self._hb_due_us = now + 50_000
            read, self._handed = self.stream.bytes_read, 0
            self.runner.step(0.0)
            self.link_work.append((self.stream.bytes_read - read, self._handed))

    def stand(self) -> None:
        h = self.host
        h.now_us = self.now_us()
        h.open_session()
        self.step_ms(1)
        assert h.store(standard_config()) is NackCode.ACK, h.last_field
        assert h.cmd("Arm", armed=1) is NackCode.ACK, h.last_field
        assert h.phase(Phase.STAND_UP) is NackCode.ACK, h.last_field
        for ch, level in ((1, 160.0), (2, 160.0), (5, 100.0), (6, 100.0)):
            assert h.set(ch, level) is NackCode.ACK, (ch, h.last_field)
        self.step_ms(300)
        assert h.phase(Phase.STANCE) is NackCode.ACK, h.last_field
        self.step_ms(200)

    def sent(self, since_ns: int = 0) -> list[tuple[int, str, dict[str, float | int]]]:
        """(device time µs, message name, signals) of what the device wrote."""
        decoder = FrameDecoder(LinkCounters())
        out = []
        for t_ns, wire in self.stream.written:
            if t_ns < since_ns:
                continue
            for fid, data in decoder.feed(wire):
                if catalog.is_known(fid):
                    msg = catalog.unpack(fid, data, 0)
                    out.append(((t_ns - self.t0_ns) // 1000, msg.name, dict(msg.signals)))
        return out

    def pulses(self, channel: int, since_ns: int) -> list[tuple[int, int]]:
        """(sent at, scheduled device time) of a channel's pulses."""
        return [
            (t, int(s["device_time_us"]))
            for t, name, s in self.sent(since_ns)
            if name == "PulseSync" and s["channel"] == channel
        ]


def assert_stimulation_kept(rig: Rig, since_ns: int, flood_ms: int) -> None:
    """Every stance channel pulsed at its period, each pulse sent by the
    step that found it due (at most one step late), no gap beyond one
    period + one step; DeviceStatus at its 50 ms period."""
    for ch in STANCE:
        pulses = rig.pulses(ch, since_ns)
        assert len(pulses) >= flood_ms * 1000 // PERIOD_US - 1, (ch, len(pulses))
        for sent, scheduled in pulses:
            assert 0 <= sent - scheduled <= TICK_US, (ch, sent, scheduled)
        gaps = [b[0] - a[0] for a, b in itertools.pairwise(pulses)]
        assert max(gaps) <= PERIOD_US + TICK_US, (ch, max(gaps))
        assert min(gaps) >= PERIOD_US - TICK_US, (ch, min(gaps))
    status = [t for t, name, _ in rig.sent(since_ns) if name == "DeviceStatus"]
    gaps = [b - a for a, b in itertools.pairwise(status)]
    assert len(status) >= flood_ms // 50 - 1 and max(gaps) <= 50_000 + TICK_US, gaps


def assert_budget_kept(rig: Rig) -> None:
    for read, handed in rig.link_work:
        assert read <= RX_BYTES_PER_TICK
        assert handed <= RX_PULLS_PER_TICK


# ------------------------------------------------------------------ floods
def test_a_garbage_flood_moves_no_pulse_and_the_host_stays_connected() -> None:
    rig = Rig()
    rig.stand()
    rig.stream.flood = garbage()
    start = rig.clock.now_ns
    rig.step_ms(3000)
    assert_stimulation_kept(rig, start, 3000)
    assert_budget_kept(rig)
    # The line was read at the budget, every step, and nothing decoded.
    assert all(read == RX_BYTES_PER_TICK for read, _ in rig.link_work[-3000:])
    counts = rig.runner.counters
    assert counts["garbage_bytes"] > 2_000 * RX_BYTES_PER_TICK
    assert counts["rx_backlog_ticks"] >= 3000
    # The host's heartbeats, written between the garbage, all got through.
    fw = rig.runner.firmware
    assert fw.state is DeviceState.ARMED and fw.session is not None
    assert not counts.get("host_link_lost")


def protocol_size_flood(rig: Rig) -> Callable[[int], bytes]:
    """Frames of the protocol's size that apply nowhere: the host's own
    first heartbeat replayed, and commands sealed for another session."""
    foreign = Freshness(0x0BADF00D)
    replayed = encode_frame(*rig.host.frame("HostHeartbeat", {"host_time_ms": 0}))
    units = [replayed]
    for k in range(50):
        units.append(
            encode_frame(
                *rig.host.frame(
                    "SetChannel",
                    {"channel": 2, "current_ma": 0, "pulse_width_us": 300, "frequency_hz": 20},
                    k,
                    session=foreign,
                )
            )
        )
        units.append(encode_frame(*rig.host.frame("Arm", {"armed": 0}, k, session=foreign)))
    assert all(len(u) == MAX_WIRE_BYTES for u in units)
    return lambda i: units[i % len(units)]


def test_a_flood_of_protocol_size_frames_is_all_read_and_none_applies() -> None:
    """At the byte budget a step decodes at most 15 frames of 18 bytes: all
    within the frame budget, so none is dropped (the rest of the flood waits
    in the OS buffer), every one is judged and refused, and the host's
    genuine heartbeats among them keep the session."""
    rig = Rig()
    rig.stand()
    rig.stream.flood = protocol_size_flood(rig)
    start = rig.clock.now_ns
    rig.step_ms(3000)
    assert_stimulation_kept(rig, start, 3000)
    assert_budget_kept(rig)
    counts = rig.runner.counters
    assert counts.get("rx_over_budget", 0) == 0
    handed = sum(h for _, h in rig.link_work[-3000:])
    assert handed >= 3000 * (RX_BYTES_PER_TICK // MAX_WIRE_BYTES)
    assert counts["foreign_frames"] > 1000
    fw = rig.runner.firmware
    assert fw.state is DeviceState.ARMED and fw.session is not None
    assert fw.channels[2].output_ma == 160.0, "no foreign frame applied"


def shortest_frames(_i: int) -> bytes:
    # Valid framing (COBS, length, CRC-32C), no payload, one delimiter each:
    # 9 bytes, the most frames any byte count can hold.
    return encode_frame(0x101, b"")[1:]


def test_frames_beyond_the_budget_are_dropped_counted_and_logged_once_a_second(
    caplog: pytest.LogCaptureFixture,
) -> None:
    rig = Rig()
    rig.stand()
    rig.stream.flood = shortest_frames
    start = rig.clock.now_ns
    with caplog.at_level(logging.INFO, logger=device_runner.__name__):
        rig.step_ms(3000)
    assert_stimulation_kept(rig, start, 3000)
    assert_budget_kept(rig)
    assert all(h <= RX_FRAMES_PER_TICK for _, h in rig.link_work)
    dropped = rig.runner.counters["rx_over_budget"]
    # 256 bytes a step: 28 or 29 frames of 9 bytes, 16 handed.
    assert dropped >= 3000 * (RX_BYTES_PER_TICK // 9 - RX_FRAMES_PER_TICK)
    assert rig.runner.counters["length_errors"] >= 3000 * (RX_FRAMES_PER_TICK - 1)
    # Counted by the firmware, so the host sees them (REJECTED_FRAMES).
    assert rig.runner.firmware.counts["rx_over_budget"] == dropped
    assert rig.runner.firmware.error_flags() & ErrorFlag.REJECTED_FRAMES
    lines = [r for r in caplog.records if "over budget" in r.getMessage()]
    assert 3 <= len(lines) <= 4, [r.getMessage() for r in lines]
    assert all(r.levelno == logging.WARNING for r in lines)
    logged = [e for e in rig.runner.firmware.log if e.event == "link_over_budget"]
    assert 3 <= len(logged) <= 4
    assert sum(int(e.detail["dropped"]) for e in logged) <= dropped


def test_the_swing_ends_on_time_and_status_keeps_coming_under_a_flood() -> None:
    rig = Rig()
    rig.stand()
    rig.stream.flood = shortest_frames
    rig.step_ms(100)
    h = rig.host
    h.now_us = rig.now_us()
    assert h.phase(Phase.SWING_LEFT) is NackCode.ACK
    swing_at = rig.now_us()
    assert h.set(1, 0) is NackCode.ACK and h.set(3, 90, 200) is NackCode.ACK
    since = rig.clock.now_ns + 1  # what the steps from now on sent
    rig.step_ms(1600)  # the host holds the swing; the device ends it at 1.5 s
    ended = [
        t for t, name, s in rig.sent(since) if name == "DeviceStatus" and s["phase"] == Phase.STANCE
    ]
    assert ended, "the swing was never ended"
    assert 1_500_000 <= ended[0] - swing_at <= 1_500_000 + TICK_US
    assert rig.runner.firmware.swing_ended_by_device
    assert rig.runner.counters["rx_over_budget"] > 0
    status = [t for t, name, _ in rig.sent(since) if name == "DeviceStatus"]
    assert max(b - a for a, b in itertools.pairwise(status)) <= 50_000 + TICK_US


def test_an_emergency_stop_beyond_the_frame_budget_is_never_dropped() -> None:
    rig = Rig()
    rig.stand()
    stop = encode_frame(*rig.host.frame("EmergencyStop", {"source": 1}))
    burst = b"".join(shortest_frames(0) for _ in range(RX_FRAMES_PER_TICK + 5))
    rig.stream.host_write(burst + stop)
    assert len(burst + stop) <= RX_BYTES_PER_TICK
    rig.step_ms(1, heartbeats=False)
    assert rig.runner.counters["rx_over_budget"] == 5
    assert rig.runner.firmware.state is DeviceState.ESTOP


def test_the_serial_transport_receives_through_the_bounded_receiver() -> None:
    """hal.transport's receiver is FrameReceiver (the host's side too), and
    the runner grants its per-tick allowance to that one."""
    rig = Rig()
    assert isinstance(rig.transport.receiver, FrameReceiver)
    assert rig.runner._receivers == [rig.transport.receiver]


def test_on_a_pty_the_loop_reads_with_non_blocking_reads_between_sleeps() -> None:
    """The device's pty is read with plain non-blocking reads between
    sleeps, not select() or FIONREAD, which wait for the kernel's tty flush
    worker (and so for whatever holds its CPU)."""
    pty = open_pty()
    stream = FdStream(pty.master_fd)
    try:
        runner = DeviceRunner(SerialFrameTransport(stream))
        [rx] = runner._receivers
        assert rx.read_nowait is not None and rx.poll_s == device_runner.RX_POLL_S
        assert rx.read_nowait(64) == b""
        os.write(pty.slave_fd, b"abc")
        got = b""
        deadline = Deadline(2.0)  # the kernel's worker delivers it: not a timing claim
        while got != b"abc" and not deadline.expired:
            got += rx.read_nowait(64)
            time.sleep(0.001)
        assert got == b"abc"
        assert nonblocking_reader(FloodStream(SimClock(5_000_000_000))) is None
    finally:
        stream.close()
        os.close(pty.slave_fd)


def test_a_quiet_disarmed_device_looks_for_input_once_a_tick_an_armed_one_four_times() -> None:
    """An idle device's looks for input were most of its CPU (19 % of a
    core): disarmed and with nothing heard for QUIET_US it looks once a tick
    (RX_QUIET_POLL_S); a frame, or being armed, brings back the 0.25 ms
    look (RX_POLL_S). The device's clock is simulated; only the pty's
    delivery of the frame is waited for."""
    pty = open_pty()
    stream = FdStream(pty.master_fd)
    clock = SimClock(5_000_000_000)
    try:
        runner = DeviceRunner(
            SerialFrameTransport(stream), clock_ns=clock, entropy=SeededEntropy(0, "device")
        )
        [rx] = device_runner.stream_receivers(runner.transport)

        def step_ms(n: int) -> None:
            for _ in range(n):
                clock.now_ns += 1_000_000
                runner.step(0.0)

        quiet_ms = device_runner.QUIET_US // 1000 + 1
        step_ms(1)
        assert rx.poll_s == device_runner.RX_POLL_S  # just powered on
        step_ms(quiet_ms)
        assert rx.poll_s == device_runner.RX_QUIET_POLL_S
        os.write(pty.slave_fd, encode_frame(catalog.frame_id("HostHeartbeat"), bytes(8)))
        deadline = Deadline(2.0)  # the kernel's worker delivers it: not a timing claim
        while rx.bytes_read == 0 and not deadline.expired:
            time.sleep(0.001)
            step_ms(1)
        step_ms(1)
        assert rx.poll_s == device_runner.RX_POLL_S, "a frame was heard"
        step_ms(quiet_ms)
        assert rx.poll_s == device_runner.RX_QUIET_POLL_S
        host = Driver()
        host.fw = runner.firmware
        host.now_us = runner.now_us()
        host.open_session()
        assert host.store(standard_config()) is NackCode.ACK, host.last_field
        assert host.cmd("Arm", armed=1) is NackCode.ACK, host.last_field
        step_ms(quiet_ms)
        assert runner.firmware.state is not DeviceState.DISARMED
        assert rx.poll_s == device_runner.RX_POLL_S, "armed: every frame is the patient's"
    finally:
        stream.close()
        os.close(pty.slave_fd)


# --------------------------------------------------------------- receivers
class SimSeconds:
    def __init__(self) -> None:
        self.s = 0.0

    def __call__(self) -> float:
        return self.s


def test_a_receiver_returns_at_its_deadline_while_garbage_keeps_coming() -> None:
    """A host's receiver (no byte budget): bytes never stop, no frame ever
    completes; recv returns None at its deadline, each read bounded."""
    clock = SimSeconds()
    stream = FloodStream(SimClock(5_000_000_000), garbage())
    reads: list[int] = []
    real_read = stream.read

    def timed_read(size: int = 1) -> bytes:
        clock.s += 0.0001  # 0.1 ms a read
        data = real_read(size)
        reads.append(len(data))
        return data

    stream.read = timed_read  # type: ignore[method-assign]
    rx = FrameReceiver(stream, FrameDecoder(LinkCounters()).feed, clock=clock)
    assert rx.recv(0.02) is None
    assert 0.02 <= clock.s <= 0.0202
    assert max(reads) <= rx.max_read
    # A frame among the garbage still comes out.
    stream.host_write(encode_frame(0x101, bytes(8)))
    found = None
    deadline = Deadline(1.0, clock)
    while found is None and not deadline.expired:
        found = rx.recv(0.01)
    assert found == (0x101, bytes(8))


def test_a_spent_allowance_answers_at_once_and_leaves_the_bytes_unread() -> None:
    stream = FloodStream(SimClock(5_000_000_000), garbage())
    rx = FrameReceiver(stream, FrameDecoder(LinkCounters()).feed)
    rx.grant(100)
    assert rx.recv(10.0) is None  # no wait: 10 s would hang the test
    assert rx.spent and stream.bytes_read == 100


# ------------------------------------------------------------- properties
arrivals = st.lists(
    st.lists(
        st.one_of(
            st.binary(max_size=700),
            st.builds(encode_frame, st.integers(0, 0x7FF), st.binary(max_size=8)),
            st.just(shortest_frames(0) * 40),
        ),
        max_size=6,
    ),
    min_size=1,
    max_size=12,
)


class ChunkStream:
    """Bytes arriving in pieces (what the OS hands over at once), any sizes."""

    def __init__(self) -> None:
        self.pieces: deque[bytearray] = deque()
        self.bytes_read = 0

    @property
    def in_waiting(self) -> int:
        return sum(len(p) for p in self.pieces)

    def read(self, size: int = 1) -> bytes:
        if not self.pieces:
            return b""
        piece = self.pieces[0]
        out = bytes(piece[:size])
        del piece[:size]
        if not piece:
            self.pieces.popleft()
        self.bytes_read += len(out)
        return out

    def write(self, data: bytes) -> int:
        return len(data)

    def close(self) -> None:
        pass


@settings(derandomize=True, max_examples=60, deadline=None)
@given(arrivals)
def test_per_step_link_work_is_bounded_whatever_arrives(ticks: list[list[bytes]]) -> None:
    clock = SimClock(5_000_000_000)
    stream = ChunkStream()
    transport = SerialFrameTransport(stream)
    runner = DeviceRunner(transport, clock_ns=clock, entropy=SeededEntropy(0, "device"))
    calls = {"recv": 0, "handed": 0, "estops": 0}
    recv, handle = transport.recv, runner._handle

    def counted_recv(timeout_s: float) -> tuple[int, bytes] | None:
        calls["recv"] += 1
        return recv(timeout_s)

    def counted_handle(frame_id: int, data: bytes) -> None:
        calls["handed"] += 1
        calls["estops"] += frame_id == ESTOP_ID
        handle(frame_id, data)

    transport.recv = counted_recv  # type: ignore[method-assign]
    runner._handle = counted_handle  # type: ignore[method-assign]
    arrived = 0
    for pieces in [*ticks, *[[]] * 40]:  # then quiet until all is read
        for piece in pieces:
            stream.pieces.append(bytearray(piece))
            arrived += len(piece)
        before = stream.bytes_read
        calls.update(recv=0, handed=0, estops=0)
        clock.now_ns += TICK_US * 1000
        runner.step(0.0)
        assert stream.bytes_read - before <= RX_BYTES_PER_TICK
        assert calls["recv"] <= RX_PULLS_PER_TICK
        assert calls["handed"] - calls["estops"] <= RX_FRAMES_PER_TICK
    # Nothing lost unread: what arrived was read, in bounded steps.
    assert stream.bytes_read == arrived
    assert runner.fault is None


# ------------------------------------------------------------ end to end
# A process of its own writes to the device's pty as fast as it can.
FLOODER = """
import os, sys
fd = os.open(sys.argv[1], os.O_WRONLY | os.O_NOCTTY)
junk = bytes(b or 1 for b in os.urandom(4096))  # no delimiter: never a frame
while True:
    os.write(fd, junk)
"""


@contextmanager
def flooding(path: str) -> Iterator[None]:
    proc = subprocess.Popen([sys.executable, "-c", FLOODER, path])
    try:
        yield
    finally:
        proc.kill()
        proc.wait(timeout=5)


@pytest.mark.slow
@pytest.mark.exclusive
def test_the_device_process_keeps_pulsing_while_another_process_floods_its_pty() -> None:
    """Before the budget, the device's receive loop never returned while
    bytes kept coming: no pulse, no status for as long as the flood lasted.
    Loose bounds only (a loaded 2-core machine): pulses keep coming."""
    with device_process("--serial", "pty") as address, StimulatorClient.open(address) as stim:
        pulses: list[PulseEvent] = []
        stim.on_pulse(pulses.append)
        stim.write_safety_config(standard_config())
        stim.arm()
        stim.set_phase(Phase.STAND_UP)
        for ch, level in ((1, 160.0), (2, 160.0)):
            stim.set_channel(ch, current_ma=level, pulse_width_us=300, frequency_hz=20)
        time.sleep(0.4)
        stim.set_phase(Phase.STANCE)
        time.sleep(0.2)
        with flooding(address.removeprefix("serial:")):
            t0 = time.monotonic_ns()
            time.sleep(2.0)
            t1 = time.monotonic_ns()
        time.sleep(0.3)
    during = [p.host_rx_ns for p in pulses if p.channel == 1 and t0 <= p.host_rx_ns <= t1]
    # 40 due at 20 Hz; a stalled loop sends none.
    assert len(during) >= 10, len(during)
    gaps = [(b - a) / 1e9 for a, b in zip([t0, *during], [*during, t1], strict=False)]
    assert max(gaps) < 1.0, max(gaps)
