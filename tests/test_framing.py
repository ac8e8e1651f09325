"""Serial framing under bad input: garbage, truncation, bit flips, oversize.
Nothing but an intact frame ever comes out, and every rejection is counted."""

from __future__ import annotations

import serial
from hypothesis import given
from hypothesis import strategies as st

from hal.counters import Count, LinkCounters
from hal.framing import MAX_ENCODED, MAX_PAYLOAD, FrameDecoder, encode_frame
from hal.transport import SerialFrameTransport

frame_ids = st.integers(0, 0x7FF)
payloads = st.binary(max_size=MAX_PAYLOAD)


def decode_all(stream: bytes) -> tuple[list[tuple[int, bytes]], LinkCounters]:
    counters = LinkCounters()
    return list(FrameDecoder(counters).feed(stream)), counters


@given(frame_ids, payloads)
def test_round_trip(frame_id: int, data: bytes) -> None:
    frames, counters = decode_all(encode_frame(frame_id, data))
    assert frames == [(frame_id, data)]
    assert counters.rejected_frames() == 0


@given(st.binary(max_size=200), frame_ids, payloads, st.binary(max_size=200))
def test_resynchronises_after_garbage(
    before: bytes, frame_id: int, data: bytes, after: bytes
) -> None:
    frames, _ = decode_all(before + encode_frame(frame_id, data) + after)
    assert (frame_id, data) in frames


@given(st.binary(max_size=400))
def test_random_bytes_never_crash_and_are_counted(noise: bytes) -> None:
    frames, counters = decode_all(noise)
    # A random chunk passing COBS, the length field and CRC-32C is a 2^-32 event.
    assert frames == []
    terminated = [c for c in noise.split(b"\x00")[:-1] if c]  # the tail waits for its delimiter
    if terminated:
        assert counters.rejected_frames() >= 1


@given(frame_ids, payloads, st.data())
def test_bit_flips_never_yield_another_frame(
    frame_id: int, data: bytes, draw: st.DataObject
) -> None:
    wire = bytearray(encode_frame(frame_id, data))
    positions = draw.draw(st.sets(st.integers(0, len(wire) * 8 - 1), min_size=1, max_size=3))
    for pos in positions:
        wire[pos // 8] ^= 1 << (pos % 8)
    frames, _ = decode_all(bytes(wire) + b"\x00")
    assert all(f == (frame_id, data) for f in frames)
    assert not frames or bytes(wire) == encode_frame(frame_id, data)


@given(frame_ids, payloads, st.data())
def test_truncated_frames_are_dropped_and_counted(
    frame_id: int, data: bytes, draw: st.DataObject
) -> None:
    wire = encode_frame(frame_id, data)
    cut = draw.draw(st.integers(2, len(wire) - 2))
    frames, counters = decode_all(wire[:cut] + b"\x00" + encode_frame(1, b"ok"))
    assert frames == [(1, b"ok")]
    assert counters.rejected_frames() == 1


def test_oversize_run_is_cut_and_memory_stays_bounded() -> None:
    counters = LinkCounters()
    decoder = FrameDecoder(counters)
    assert list(decoder.feed(b"\x01" * 100_000)) == []
    assert len(decoder._buf) <= MAX_ENCODED
    assert counters["oversize_frames"] == 1
    assert list(decoder.feed(b"\x00" + encode_frame(5, b"x"))) == [(5, b"x")]


def test_wrong_length_field_is_rejected() -> None:
    from hal.cobs import cobs_decode, cobs_encode
    from hal.crc import crc32c

    body = bytearray(cobs_decode(encode_frame(7, b"abcd")[1:-1]))
    body[2] = 3  # claims 3 data bytes, carries 4; CRC recomputed so only length is wrong
    body[-4:] = crc32c(bytes(body[:-4])).to_bytes(4, "little")
    frames, counters = decode_all(b"\x00" + cobs_encode(bytes(body)) + b"\x00")
    assert frames == [] and counters["length_errors"] == 1


def test_serial_transport_over_pyserial_loop_url() -> None:
    port = serial.serial_for_url("loop://", timeout=0.01)
    transport = SerialFrameTransport(port)
    transport.send(0x100, bytes(range(8)))
    transport.send(0x101, b"\x00\x00\x00")
    assert transport.recv(0.5) == (0x100, bytes(range(8)))
    assert transport.recv(0.5) == (0x101, b"\x00\x00\x00")
    assert transport.recv(0.02) is None
    transport.close()


def test_rejected_frames_leave_out_traffic_and_link_events() -> None:
    counters = LinkCounters()
    for name in ("frames_rx", "frames_tx", "retries", "device_lost", "tx_errors", "rx_errors"):
        counters.bump(Count(name))
    assert counters.rejected_frames() == 0
    assert counters.link_events() == 3
    counters.bump(Count.CRC_ERRORS)
    counters.bump(Count.DUPLICATES, 2)
    assert counters.rejected_frames() == 3
    assert counters.link_events() == 3


class ShortWrites:
    """A stream that takes at most ``room`` bytes in all (a full OS buffer)."""

    def __init__(self, room: int) -> None:
        self.room = room
        self.taken = b""
        self.writes = 0

    def write(self, data: bytes) -> int:
        self.writes += 1
        n = max(0, min(len(data), self.room - len(self.taken)))
        self.taken += data[:n]
        return n

    def read(self, size: int = 1) -> bytes:
        return b""

    @property
    def in_waiting(self) -> int:
        return 0

    def close(self) -> None:
        pass


@given(
    st.lists(st.tuples(st.integers(0, 0x7FF), st.binary(min_size=8, max_size=8)), max_size=6),
    st.integers(0, 120),
)
def test_frames_sent_together_are_the_bytes_of_one_send_after_another(
    frames: list[tuple[int, bytes]], room: int
) -> None:
    """A frame and its tag in one write (the host reads both in one wake-up):
    the same bytes as separate sends, in one write, and a short write counts
    the frames it did not finish as dropped, the finished ones as sent."""
    wires = [encode_frame(i, d) for i, d in frames]
    stream = ShortWrites(room)
    t = SerialFrameTransport(stream)
    t.send_frames(frames)
    assert stream.writes == 1
    assert stream.taken == b"".join(wires)[:room]
    finished = 0
    end = 0
    for w in wires:
        end += len(w)
        finished += end <= room
    assert t.counters[Count.FRAMES_TX.value] == finished
    assert t.counters[Count.TX_DROPPED.value] == len(frames) - finished
    decoder = FrameDecoder(LinkCounters())
    assert list(decoder.feed(stream.taken)) == frames[:finished]
