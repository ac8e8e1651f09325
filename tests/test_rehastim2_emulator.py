"""The RehaStim 2 emulator: driven by pysciencemode's own Rehastim2 client
over a pty (a client we did not write, the one RehaStim 2 users run), and
packet by packet to show it is strict the way the protocol says."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from pysciencemode import Channel, Device, Modes, Rehastim2

from hal.sciencemode2.commands import (
    ChannelListInit,
    ChannelUpdate,
    Command,
    Result,
    StimulationMode,
    channel_mask,
    signed,
    start_data,
)
from hal.sciencemode2.packet import Packet, PacketDecoder, encode
from hal.streams import FdStream
from sim.pty_link import open_pty
from sim.rehastim2 import RehaStim2Emulator
from sim.rehastim2_runner import RehaStim2Runner


class TapStream(FdStream):
    """The device's side of the pty, keeping every byte the host sent."""

    def __init__(self, fd: int) -> None:
        super().__init__(fd)
        self.received = bytearray()
        self.sent = bytearray()

    def read(self, size: int = 1) -> bytes:
        data = super().read(size)
        self.received += data
        return data

    def write(self, data: bytes) -> int:
        self.sent += data
        return super().write(data)


@pytest.fixture
def device() -> Iterator[tuple[RehaStim2Runner, str, TapStream]]:
    pty = open_pty()
    stream = TapStream(pty.master_fd)
    runner = RehaStim2Runner(stream).start()
    yield runner, pty.slave_path, stream
    runner.close()


Emulated = tuple[RehaStim2Runner, str, TapStream]


def ch(no: int, amplitude: int, pulse_width: int) -> Channel:
    return Channel(
        mode=Modes.SINGLE,
        no_channel=no,
        amplitude=amplitude,
        pulse_width=pulse_width,
        device_type=Device.Rehastim2,
    )


def test_pysciencemode_init_start_update_stop(device: Emulated) -> None:
    runner, path, tap = device
    emulator = runner.emulator
    stim = Rehastim2(path, show_log="Status")  # its Init/InitAck handshake
    try:
        channels = [ch(1, 20, 300), ch(3, 10, 200)]
        stim.init_channel(stimulation_interval=50, list_channels=channels)
        assert emulator.mode is StimulationMode.INITIALISED
        stim.start_stimulation(upd_list_channels=channels)
        assert emulator.outputs[1].current_ma == 20 and emulator.outputs[3].pulse_width_us == 200
        time.sleep(0.3)
        channels[0].set_amplitude(30)
        stim.start_stimulation(upd_list_channels=channels)  # an update
        assert emulator.outputs[1].current_ma == 30
        # 1.8 s of stimulation, updated every 0.6 s. Not left idle longer:
        # pysciencemode's keep-alive looks every 0.8 s for 0.8 s of silence,
        # so it can leave up to 1.6 s between packets, past the device's 1.2 s
        # watchdog (docs/rehastim2.md); updates feed the watchdog too.
        for amplitude in (32, 34, 30):
            time.sleep(0.6)
            channels[0].set_amplitude(amplitude)
            stim.start_stimulation(upd_list_channels=channels)
        assert emulator.mode is StimulationMode.RUNNING
        stim.end_stimulation()
        assert emulator.mode is StimulationMode.START and not emulator.outputs
        # Counted once the stop is acknowledged: a pulse due while the Stop
        # packet was still on its way (a loaded machine's round trip can
        # outlast the 50 ms period) is a pulse before the stop, not after.
        before = dict(emulator.delivered)
        time.sleep(0.2)
        assert dict(emulator.delivered) == before, "no pulse after the stop"
        assert before[1] >= 36 and before[3] >= 36  # 20 Hz for > 2.1 s
        answers = PacketDecoder().feed(bytes(tap.sent))
        acks = [p.command for p in answers if p.command != Command.INIT]
        assert acks == [
            Command.STOP_CHANNEL_LIST_MODE_ACK,  # pysciencemode stops first
            Command.INIT_CHANNEL_LIST_MODE_ACK,
            *[Command.START_CHANNEL_LIST_MODE_ACK] * 5,
            Command.STOP_CHANNEL_LIST_MODE_ACK,
        ]
        assert {p.data for p in answers if p.command != Command.INIT} == {b"\x00"}, "all accepted"
        assert emulator.counters["crc_errors"] == emulator.counters["length_errors"] == 0
    finally:
        stim.disconnect()
        stim.close_port()
    # What pysciencemode put on the wire decodes to the packets our codec
    # builds for the same settings (packet numbers aside).
    sent = PacketDecoder().feed(bytes(tap.received))
    init = next(p for p in sent if p.command == Command.INIT_CHANNEL_LIST_MODE)
    assert init.data == ChannelListInit(0, channel_mask([1, 3]), 0, 1, 98).data()
    updates = [p for p in sent if p.command == Command.START_CHANNEL_LIST_MODE]
    assert updates[1].data == start_data([ChannelUpdate(0, 300, 30), ChannelUpdate(0, 200, 10)])
    for p in (init, updates[1]):
        assert encode(p.number, p.command, p.data) in bytes(tap.received)


def test_pysciencemode_interval_beyond_the_field_is_refused(device: Emulated) -> None:
    """pysciencemode accepts 1025 ms and codes it 2048 (12 bits); the 11-bit
    Main_Time field ends at 1024.5 ms, so the device answers parameter error."""
    runner, path, _tap = device
    stim = Rehastim2(path)
    try:
        stim.init_channel(stimulation_interval=1025, list_channels=[ch(2, 10, 100)])
        assert runner.emulator.mode is StimulationMode.START
        assert runner.emulator.counters["refused_parameter_error"] == 1
    finally:
        stim.disconnect()
        stim.close_port()


# ------------------------------------------------------ packet by packet
class Host:
    """A bare host on the sans-IO emulator: our codec, the emulator's clock."""

    def __init__(self) -> None:
        self.dev = RehaStim2Emulator()
        self.t = 0.0
        self.decoder = PacketDecoder()
        self.number = 0

    def tick(self, dt: float = 0.01) -> list[Packet]:
        self.t += dt
        return self.decoder.feed(self.dev.tick(self.t))

    def send(self, command: int, data: bytes = b"", number: int | None = None) -> list[Packet]:
        n = self.number if number is None else number
        self.number += 1
        return self.decoder.feed(self.dev.receive(encode(n, command, data), self.t))

    def connect(self) -> None:
        (init,) = self.tick()
        assert init.command == Command.INIT and init.data == b"\x01"
        assert self.send(Command.INIT_ACK, b"\x00", number=init.number) == []
        assert self.dev.connected

    def result(self, command: int, data: bytes = b"") -> int:
        (ack,) = self.send(command, data)
        return signed(ack.data[0])


@pytest.fixture
def host() -> Host:
    h = Host()
    h.connect()
    return h


def test_nothing_is_acted_on_before_the_init_ack() -> None:
    h = Host()
    (init,) = h.tick()
    assert h.send(Command.GET_STIMULATION_MODE) == []
    assert h.send(Command.INIT_ACK, b"\x00", number=(init.number + 1) % 256) == []  # not its number
    assert h.send(Command.INIT_ACK, b"\xfb", number=init.number) == []  # result -5
    assert not h.dev.connected
    assert h.dev.counters["before_init_ack"] == 1 and h.dev.counters["bad_init_ack"] == 2
    (again,) = h.tick(0.5)
    assert again == init, "the same Init, repeated until answered"


def test_a_corrupt_packet_is_dropped(host: Host) -> None:
    wire = bytearray(encode(1, Command.GET_STIMULATION_MODE, b""))
    wire[5] ^= 0x01
    assert host.decoder.feed(host.dev.receive(bytes(wire), host.t)) == []
    assert host.dev.counters["crc_errors"] == 1


def test_unknown_command_is_answered(host: Host) -> None:
    (answer,) = host.send(0x5F)  # what pysciencemode's GetStimulationMode becomes
    assert answer.command == Command.UNKNOWN_COMMAND and answer.data == b"\x5f"


def test_fields_are_validated(host: Host) -> None:
    good = ChannelListInit(0, 0b101, 0, 1, 98)
    bad = [
        ChannelListInit(8, 0b101, 0, 1, 98),  # n_factor
        ChannelListInit(0, 0, 0, 1, 98),  # no channel
        ChannelListInit(1, 0b101, 0b010, 1, 98),  # lf channel not in the list
        ChannelListInit(0, 0b101, 0, 1, 13),  # 7.5 ms: below 8 ms
        ChannelListInit(0, 0b101, 0, 1, 0),  # external trigger: not emulated
        ChannelListInit(0, 0b101, 0, 1, 98, channel_execution=1),
    ]
    init = Command.INIT_CHANNEL_LIST_MODE
    for b in bad:
        assert host.result(init, b.data()) == Result.PARAMETER_ERROR, b
    assert host.result(init, good.data()[:6]) == Result.TRANSFER_ERROR
    assert host.result(Command.START_CHANNEL_LIST_MODE, bytes(8)) == Result.WRONG_MODE
    assert host.result(init, good.data()) == Result.OK
    assert host.result(init, good.data()) == Result.WRONG_MODE, "already initialised"
    start = Command.START_CHANNEL_LIST_MODE
    ok = [ChannelUpdate(0, 300, 20), ChannelUpdate(0, 200, 10)]
    for updates in (
        [ChannelUpdate(0, 300, 20)],  # one channel of two
        [ChannelUpdate(3, 300, 20), ok[1]],  # mode
        [ChannelUpdate(0, 501, 20), ok[1]],  # pulse width
        [ChannelUpdate(0, 300, 128), ok[1]],  # current
    ):
        assert host.result(start, start_data(updates)) == Result.PARAMETER_ERROR
    assert host.dev.mode is StimulationMode.INITIALISED and not host.dev.outputs
    assert host.result(start, start_data(ok)) == Result.OK
    assert host.dev.outputs[3].current_ma == 10
    assert host.result(start, start_data([ChannelUpdate(0, 10, 21), ok[1]])) == Result.OK
    assert host.dev.outputs[1].current_ma == 20, "2 mA steps: 21 mA is delivered as 20"
    assert host.dev.outputs[1].pulse_width_us == 20, "below 20 µs is delivered as 20 µs"
    (mode,) = host.send(Command.GET_STIMULATION_MODE)
    assert mode.data == bytes((0, StimulationMode.RUNNING))


def test_doublets_need_room_in_the_period(host: Host) -> None:
    # 8 ms period, 5 ms between the pulses of a doublet: does not fit.
    assert host.result(Command.INIT_CHANNEL_LIST_MODE, ChannelListInit(0, 1, 0, 7, 14).data()) == 0
    doublet = start_data([ChannelUpdate(1, 200, 10)])
    assert host.result(Command.START_CHANNEL_LIST_MODE, doublet) == Result.PARAMETER_ERROR


def running(host: Host) -> None:
    init = ChannelListInit(0, 1, 0, 1, 98)
    assert host.result(Command.INIT_CHANNEL_LIST_MODE, init.data()) == Result.OK
    on = start_data([ChannelUpdate(0, 200, 40)])
    assert host.result(Command.START_CHANNEL_LIST_MODE, on) == Result.OK


def test_watchdog_expiry_stops_every_output_and_restarts_init(host: Host) -> None:
    running(host)
    for _ in range(100):  # 1.0 s, fed every 0.5 s
        host.tick()
        if round(host.t * 100) % 50 == 0:
            host.send(Command.WATCHDOG)
    assert host.dev.mode is StimulationMode.RUNNING and host.dev.delivered[1] >= 19
    out: list[Packet] = []
    for _ in range(125):  # 1.25 s without a packet
        out += host.tick()
    assert host.dev.mode is StimulationMode.START and not host.dev.outputs
    assert not host.dev.connected
    assert [p.command for p in out] == [Command.INIT], "and it asks for a host again"
    assert any(e["event"] == "watchdog_expired" for e in host.dev.log)
    count = host.dev.delivered[1]
    for _ in range(50):
        host.tick()
    assert host.dev.delivered[1] == count


def test_emergency_switch_stops_and_reports(host: Host) -> None:
    running(host)
    (error,) = host.decoder.feed(host.dev.press_emergency_switch(host.t))
    assert error.command == Command.STIMULATION_ERROR and signed(error.data[0]) == -1
    assert host.dev.mode is StimulationMode.START and not host.dev.outputs


def test_the_emulator_serves_a_new_client_after_the_last_one_closed() -> None:
    """Issue 29, item 9: a pty keeps the last client's speed but not its
    parity, and the next open at 460 800 8E1 failed with termios error 22."""
    from stimulator.clients.rehastim2_client import open_port

    pty = open_pty()
    runner = RehaStim2Runner(FdStream(pty.master_fd), pty_slave_fd=pty.slave_fd).start()
    try:
        for _ in range(3):
            port = open_port(pty.slave_path)
            port.close()
            time.sleep(0.25)  # longer than the emulator's line reset period
        port = open_port(pty.slave_path)
        try:
            deadline = time.monotonic() + 3.0
            heard = b""
            while not heard and time.monotonic() < deadline:
                heard = port.read(64)  # the emulator's repeated Init
            assert PacketDecoder().feed(heard), "the new client is served"
        finally:
            port.close()
    finally:
        runner.close()
