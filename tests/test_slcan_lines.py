"""SLCAN lines any writer can reach (docs/protocol.md, SLCAN): a delimiter
before every host line, so noise does not spoil the next frame; and no
second writer's ``C`` closes the channel while a session is open."""

from __future__ import annotations

import os
import time

from hal.link import open_transport
from hal.protocol import NackCode
from hal.streams import FdStream
from hal.transport import Frame
from sim.pty_link import PtyPair, open_pty
from sim.slcan_adapter import SlcanAdapterTransport
from tests.backends import device_process
from tests.raw_peer import RawPeer

FRAME = (0x100, bytes.fromhex("8B05813E96C80000"))
NOISE = b"\x13\x88zq"  # a glitch: no delimiter of its own


def read_all(fd: int, seconds: float) -> bytes:
    os.set_blocking(fd, False)
    got = bytearray()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            got.extend(os.read(fd, 4096))
        except BlockingIOError:
            time.sleep(0.005)
    return bytes(got)


def adapter_reads(adapter: SlcanAdapterTransport, pty: PtyPair, wire: bytes) -> list[Frame]:
    os.write(pty.slave_fd, wire)
    frames: list[Frame] = []
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        frame = adapter.recv(0.02)
        if frame is not None:
            frames.append(frame)
    return frames


def test_our_host_sends_every_slcan_line_after_a_delimiter() -> None:
    pty = open_pty()
    try:
        transport = open_transport(f"can:slcan:{pty.slave_path}")
        try:
            transport.send(*FRAME)
            wire = read_all(pty.master_fd, 0.3)
        finally:
            transport.close()
        assert b"\rt10088B05813E96C80000\r" in wire
        lines = wire.split(b"\r")
        # \r line \r \r line \r ...: every line is followed by an empty one
        # (the next line's leading delimiter), the open and bitrate too.
        assert lines[0] == b"" and all(lines[i] == b"" for i in range(2, len(lines) - 1, 2))
    finally:
        pty.close()


def test_a_frame_after_noise_reaches_the_device_when_its_line_leads_with_a_delimiter() -> None:
    pty = open_pty()
    adapter = SlcanAdapterTransport(FdStream(pty.master_fd))
    try:
        line = b"t10088B05813E96C80000\r"
        assert adapter_reads(adapter, pty, b"\rO\r") == []
        assert adapter_reads(adapter, pty, NOISE + b"\r" + line) == [FRAME]
        # Why the delimiter: the same noise before a line without one spoils it.
        assert adapter_reads(adapter, pty, NOISE + line) == []
        assert adapter.counters["slcan_bad_lines"] == 2
        # The leading delimiters are idle fill: the adapter answers only the
        # lines (\r for O, z\r per frame, BEL for each spoiled one).
        assert read_all(pty.slave_fd, 0.2) == b"\r\x07z\r\x07"
    finally:
        pty.close()


def test_close_is_ignored_only_while_a_session_is_open() -> None:
    pty = open_pty()
    session = [True]
    adapter = SlcanAdapterTransport(FdStream(pty.master_fd), session_open=lambda: session[0])
    try:
        line = b"\rt10088B05813E96C80000\r"
        assert adapter_reads(adapter, pty, b"\rO\r\rC\r") == []
        assert adapter.is_open and adapter.counters["slcan_close_held"] == 1
        assert adapter_reads(adapter, pty, line) == [FRAME]
        session[0] = False
        assert adapter_reads(adapter, pty, b"\rC\r" + line) == []
        assert not adapter.is_open
    finally:
        pty.close()


def test_a_second_writers_close_does_not_cut_the_owners_session() -> None:
    """The device behind its SLCAN adapter in another process: the owner
    holds a session; a second program opens the same port and writes C. The
    owner's commands are still answered and its session lives on."""
    with device_process("--can", "slcan") as address:
        owner = RawPeer(address)
        try:
            owner.status(5.0)
            assert owner.open_session() is NackCode.ACK
            owner.start_heartbeats()
            path = address.removeprefix("can:slcan:")
            second = os.open(path, os.O_RDWR | os.O_NOCTTY)
            try:
                os.write(second, b"C\r")
            finally:
                os.close(second)
            time.sleep(0.3)
            assert owner.cmd("SetSequence", channel=1, offset_us=100) is NackCode.ACK
            status = owner.status(3.0)
            assert status.bound and int(status.signals["host_link_ok"]) == 1
        finally:
            owner.close()
