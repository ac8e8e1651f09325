"""The host end of the session: retries, timeouts, duplicate acks, bad frames
from the device side, device loss, and addressing.

The link's behaviour runs in simulated time (the link and the device on one
clock and an in-memory link: tests/sim_world.py), so a loaded machine cannot
change a result. Real-line smoke tests stay: a silent pty and a lossy
virtual CAN bus (alone, in the exclusive phase: threads on real timeouts),
garbage written onto a device process's pty, and a device process killed."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can
import pytest

from hal.auth import VIRTUAL_DEVICE_KEY
from hal.can_transport import CanFrameTransport
from hal.catalog import load_catalog
from hal.counters import LinkCounters
from hal.e2e import seal
from hal.errors import AddressError, CommandTimeout
from hal.framing import FrameDecoder, encode_frame
from hal.host_link import HostLink, LinkTiming
from hal.link import open_transport
from hal.memory_transport import MemoryBus, MemoryTransport, memory_pair
from hal.protocol import DeviceState, ErrorFlag
from hal.transport import Frame, FrameTransport
from sim.device_runner import DeviceRunner
from sim.pty_link import open_pty
from stimulator.clients.client import StimulatorClient
from stimulator.runtime.sim_time import SimTime
from tests.forwarding_transport import ForwardingTransport
from tests.safety_configs import standard_config
from tests.seeded_entropy import SeededEntropy
from tests.sim_world import START_NS, SimWorld
from tests.waiting import eventually

catalog = load_catalog()
FAST = LinkTiming(heartbeat_period_s=0.05, device_timeout_s=0.25, ack_timeout_s=0.05, max_retries=2)
# Real lines with the device or the link's threads in this process on real
# timeouts: alone (python -m tests, phase 2), the smoke beside the
# simulated-time case.
REAL = pytest.mark.exclusive


def read_master(fd: int, seconds: float) -> list[Frame]:
    decoder = FrameDecoder(LinkCounters())
    frames: list[Frame] = []
    end = time.monotonic() + seconds
    os.set_blocking(fd, False)
    while time.monotonic() < end:
        try:
            frames.extend(decoder.feed(os.read(fd, 4096)))
        except BlockingIOError:
            time.sleep(0.005)
    return frames


def drain(end: MemoryTransport) -> list[Frame]:
    frames = []
    while (frame := end.recv(0.0)) is not None:
        frames.append(frame)
    return frames


def stepped_link(clock: SimTime, transport: MemoryTransport) -> HostLink:
    """A link on ``clock`` without its threads: the clock hands it its
    frames and ticks its heartbeat."""
    link = HostLink(
        transport,
        FAST,
        clock=clock,
        pairing_key=VIRTUAL_DEVICE_KEY,
        entropy=SeededEntropy(0, "host"),
    )
    link.start(connect=False, heartbeat_thread=False, receiver_thread=False)
    clock.attach_link(link, transport)
    return link


@pytest.mark.sim_time
def test_silent_device_gives_command_timeout_after_bounded_retries_in_sim_time() -> None:
    clock = SimTime(START_NS)
    host, device = memory_pair()
    link = stepped_link(clock, host)
    try:
        t0 = clock.seconds()
        with pytest.raises(CommandTimeout, match="3 attempt"):
            link.command("SetCeiling", {"channel": 1, "ceiling_ma": 50})
        elapsed = clock.seconds() - t0
        assert 0.14 <= elapsed <= 2.0, "3 attempts × 50 ms, bounded"
        assert link.counters["retries"] == 2 and link.counters["ack_timeouts"] == 1
        sent = [f for f in drain(device) if f[0] == catalog.frame_id("SetCeiling")]
        assert len(sent) == 3 and len(set(sent)) == 1, "retries resend the same frame, same seq"
    finally:
        link.close()


@REAL
def test_silent_device_gives_command_timeout_after_bounded_retries() -> None:
    pty = open_pty()
    link = HostLink(
        open_transport(f"serial:{pty.slave_path}"), FAST, pairing_key=VIRTUAL_DEVICE_KEY
    ).start(connect=False)
    try:
        t0 = time.monotonic()
        with pytest.raises(CommandTimeout, match="3 attempt"):
            link.command("SetCeiling", {"channel": 1, "ceiling_ma": 50})
        elapsed = time.monotonic() - t0
        # At least the three waits; the upper bound only says "bounded" (wide
        # for a loaded 2-core machine).
        assert 0.14 <= elapsed <= 2.0, "3 attempts × 50 ms, bounded"
        assert link.counters["retries"] == 2 and link.counters["ack_timeouts"] == 1
        sent = [
            f for f in read_master(pty.master_fd, 0.1) if f[0] == catalog.frame_id("SetCeiling")
        ]
        assert len(sent) == 3 and len(set(sent)) == 1, "retries resend the same frame, same seq"
    finally:
        link.close()
        pty.close()


class DropFirstAck(ForwardingTransport):
    """Wraps the device's transport and loses its first CommandAck of a kind."""

    def __init__(self, inner: FrameTransport) -> None:
        super().__init__(inner, "drop-first-ack")
        self.armed = False

    def send(self, frame_id: int, data: bytes) -> None:
        if self.armed and frame_id == catalog.frame_id("CommandAck"):
            self.armed = False
            return
        self.inner.send(frame_id, data)


@pytest.mark.sim_time
def test_lost_ack_is_retried_and_device_does_not_apply_twice_in_sim_time() -> None:
    clock = SimTime(START_NS)
    bus = MemoryBus()
    lossy = DropFirstAck(bus.device)
    device = DeviceRunner(lossy, clock_ns=clock, entropy=SeededEntropy(0, "device"))
    clock.attach_device(device)
    link = stepped_link(clock, bus.attach_host())
    try:
        link.connect()
        applied = device.counters.get("commands_applied", 0)
        lossy.armed = True
        link.command("SetSequence", {"channel": 2, "offset_us": 77})
        assert link.counters["retries"] == 1
        assert device.counters["duplicates"] == 1
        assert device.counters["commands_applied"] == applied + 1
        assert device.firmware.channels[2].offset_us == 77
    finally:
        link.close()


@REAL
def test_lost_ack_is_retried_and_device_does_not_apply_twice() -> None:
    channel = f"t-{uuid.uuid4().hex[:6]}"
    lossy = DropFirstAck(CanFrameTransport(can.Bus(interface="virtual", channel=channel)))
    device = DeviceRunner(lossy).start()
    link = HostLink(
        open_transport(f"can:virtual:{channel}"), FAST, pairing_key=VIRTUAL_DEVICE_KEY
    ).start()
    try:
        applied = device.counters.get("commands_applied", 0)
        lossy.armed = True
        link.command("SetSequence", {"channel": 2, "offset_us": 77})
        assert link.counters["retries"] == 1
        assert device.counters["duplicates"] == 1
        assert device.counters["commands_applied"] == applied + 1
        assert device.firmware.channels[2].offset_us == 77
    finally:
        link.close()
        device.close()


def test_host_drops_bad_frames_from_the_device_side() -> None:
    pty = open_pty()
    link = HostLink(
        open_transport(f"serial:{pty.slave_path}"), FAST, pairing_key=VIRTUAL_DEVICE_KEY
    ).start(connect=False)
    seen: list[str] = []
    link.subscribe(lambda msg, t: seen.append(msg.name))
    try:
        status = {
            "state": 1,
            "phase": 0,
            "error_flags": 0,
            "battery_pct": 90,
            "estop_source": 0,
            "host_link_ok": 1,
        }
        good = catalog.encode("DeviceStatus", status, 10)
        rng = random.Random(7)
        os.write(pty.master_fd, bytes(rng.randrange(256) for _ in range(300)))
        bad_e2e = bytearray(good[1])
        bad_e2e[4] ^= 0x01
        os.write(pty.master_fd, encode_frame(good[0], bytes(bad_e2e)))
        os.write(pty.master_fd, encode_frame(good[0], good[1])[:-4] + b"\x00")
        os.write(pty.master_fd, encode_frame(*good))
        os.write(pty.master_fd, encode_frame(*good))  # replayed: same counter
        os.write(pty.master_fd, encode_frame(*catalog.encode("DeviceStatus", status, 5)))
        os.write(pty.master_fd, encode_frame(*catalog.encode("SetChannel", {"channel": 1}, 11)))
        # The link reads the line in order: the last frame counted, all were.
        assert eventually(lambda: link.counters["wrong_direction"] >= 1, 3.0)
        c = link.counters
        assert seen == ["DeviceStatus"], "exactly one message acted on"
        assert c["e2e_crc_errors"] == 1 and c["duplicates"] == 1 and c["stale"] == 1
        assert c["wrong_direction"] == 1
        assert (
            c["oversize_frames"] + c["frame_crc_errors"] + c["cobs_errors"] + c["length_errors"]
        ) >= 2
    finally:
        link.close()
        pty.close()


def send_replays(raw: FrameTransport, nxt: int, session: int) -> None:
    """A SetCeiling of 400 mA as a replayer or a corrupt line gives it: stale,
    another epoch, another session, one bit flipped."""
    fid, packed = catalog.pack("SetCeiling", {"channel": 1, "ceiling_ma": 400})
    raw.send(fid, seal(fid, packed, nxt - 5, session))  # stale
    raw.send(fid, seal(fid, packed, nxt + 300, session))  # another epoch
    raw.send(fid, seal(fid, packed, nxt, 0x5E55104))  # another session
    flipped = bytearray(seal(fid, packed, nxt, session))
    flipped[3] ^= 0x04
    raw.send(fid, bytes(flipped))


def assert_refused_and_link_works(stim: StimulatorClient) -> None:
    """After ``send_replays`` and garbage (and 0.3 s for the device to say so):
    nothing applied, the rejection flagged, the owner's next command applied."""
    assert stim.ceiling_ma(1) == 100, "nothing corrupted or stale was applied"
    assert stim.link.last_status is not None
    assert int(stim.link.last_status.signals["error_flags"]) & ErrorFlag.REJECTED_FRAMES
    stim.set_ceiling(1, 120)  # and the link still works
    assert stim.wait_for(lambda s: s.ceiling_ma(1) == 120, 1.0)


@pytest.mark.sim_time
def test_device_ignores_garbage_and_replays_beside_the_host_in_sim_time() -> None:
    """As the device process's case below, on the in-memory bus: the
    garbage is frames of random ids and bytes (the byte-level noise a line
    adds is the pty smoke's)."""
    world = SimWorld()
    stim = world.open_client()
    try:
        stim.write_safety_config(standard_config())
        stim.set_ceiling(1, 100)
        session = stim.link.session_id
        assert session is not None
        nxt = stim.link.next_command_freshness
        # A second end on the same bus, beside the host's own traffic.
        raw = world.bus.attach_host("raw")
        rng = random.Random(11)
        for _ in range(20):
            noise = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 9)))
            raw.send(rng.randrange(0x800), noise)
        send_replays(raw, nxt, session)
        raw.close()
        world.run_for(0.3)
        assert_refused_and_link_works(stim)
    finally:
        stim.close()


def test_device_process_ignores_garbage_and_replays_on_the_wire() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.device_main", "--serial", "pty"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        address = proc.stdout.readline().split()[1]
        with StimulatorClient.open(address) as stim:
            stim.write_safety_config(standard_config())
            stim.set_ceiling(1, 100)
            session = stim.link.session_id
            assert session is not None
            nxt = stim.link.next_command_freshness
            # Write straight onto the same line, beside the host's own traffic.
            raw = open_transport(address)
            rng = random.Random(11)
            for _ in range(20):
                noise = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
                raw.stream.write(noise)  # type: ignore[attr-defined]
            send_replays(raw, nxt, session)
            raw.close()
            time.sleep(0.3)
            assert_refused_and_link_works(stim)
    finally:
        proc.terminate()
        proc.wait(timeout=5)


@pytest.mark.sim_time
def test_device_loss_is_detected_within_the_timeout_in_sim_time() -> None:
    """The device stops dead (no step, its end of the line closed), as a
    killed device process's: the host says so within its timeout."""
    world = SimWorld()
    stim = world.open_client()
    try:
        lost: list[float] = []
        clock = world.clock
        stim.link.on_link_change(lambda alive: lost.append(clock.seconds()) if not alive else None)
        t_kill = clock.seconds()
        clock.device = None
        world.bus.device.close()
        assert clock.run_until(lambda: bool(lost), 2.0), "device loss reported"
        assert lost[0] - t_kill <= 0.25 + 0.05 + 0.1
        assert not stim.device_alive
        assert any("DEVICE LOST" in w for w in stim.warnings)
    finally:
        stim.close()


def test_device_loss_is_detected_within_the_timeout() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.device_main", "--can", "slcan"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        address = proc.stdout.readline().split()[1]
        with StimulatorClient.open(address) as stim:
            lost: list[float] = []
            stim.link.on_link_change(
                lambda alive: lost.append(time.monotonic()) if not alive else None
            )
            t_kill = time.monotonic()
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
            assert eventually(lambda: bool(lost), 2.0, poll_s=0.01), "device loss reported"
            assert lost[0] - t_kill <= 0.25 + 0.05 + 0.1
            assert not stim.device_alive
            assert any("DEVICE LOST" in w for w in stim.warnings)
    finally:
        # A client that could not open (a loaded machine) must not leave the
        # device process running: it would load every test after it.
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)


def test_addresses() -> None:
    with pytest.raises(AddressError, match="not '<scheme>:<target>'"):
        open_transport("COM3")
    with pytest.raises(AddressError, match="unknown link scheme 'usb'"):
        open_transport("usb:thing")
    with pytest.raises(AddressError, match="can:<interface>:<channel>"):
        open_transport("can:virtual")


@pytest.mark.parametrize("address", ["sim:serial", "sim:can"])
def test_embedded_sim_backends(address: str) -> None:
    with StimulatorClient.open(address) as stim:
        stim.write_safety_config(standard_config())
        stim.set_ceiling(3, 50)
        stim.arm()
        stim.set_channel(3, current_ma=20, pulse_width_us=100, frequency_hz=10)
        assert stim.wait_for(lambda s: s.reported_ma(3) == 20, 1.0)
        assert stim.device_state is DeviceState.ARMED


def test_spy_url_records_real_traffic(tmp_path: Path) -> None:
    pty = open_pty()
    from hal.streams import FdStream
    from hal.transport import SerialFrameTransport

    device = DeviceRunner(SerialFrameTransport(FdStream(pty.master_fd))).start()
    dump = tmp_path / "spy.txt"
    try:
        with StimulatorClient.open(f"serial:spy://{pty.slave_path}?file={dump}") as stim:
            stim.set_sequence(3, 10)
        text = dump.read_text()
        assert "TX" in text and "RX" in text
    finally:
        device.close()
        os.close(pty.slave_fd)
