"""The host's catch-up reading of telemetry after a one-way outage (more than
127 frames of a stream lost) must not become a way for a corrupted frame to
be used: each catch-up candidate is another 1-in-256 chance for a wrong CRC
to verify. A value found so is held until the stream's next frame confirms
it (hal/e2e.py, docs/protocol.md).

CI found the class: a fault campaign flipped 30 frames and one of them was
not counted as a drop (29 of 30) — a single-bit flip of a bound status frame
that verified at another epoch was taken as new telemetry."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from hal.auth import VIRTUAL_DEVICE_KEY
from hal.catalog import load_catalog
from hal.counters import TRAFFIC, LinkCounters
from hal.e2e import Freshness, intact, seal
from hal.host_link import HostLink
from hal.protocol import DEVICE_TO_HOST, SESSIONLESS
from hal.sequence import Verdict

SESSION = 0x5EED1234
catalog = load_catalog()
BOUND_TELEMETRY = sorted(n for n in DEVICE_TO_HOST - SESSIONLESS)
ALL_IDS = [catalog.frame_id(n) for n in BOUND_TELEMETRY]


class _NoWire:
    """The host link's reading is under test, not a transport."""

    description = "none"

    def __init__(self) -> None:
        self.counters = LinkCounters()


# How long the streams have not been heard when a test starts: an hour lets
# the catch-up look its full 4 epochs ahead (hal/stream_pace.py bounds it by
# the time a stream was silent), so the hold is tested on its own, at its worst.
AN_HOUR_S = 3600.0


def _host_in_session(last: dict[int, int], silent_s: float = AN_HOUR_S) -> HostLink:
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY)  # type: ignore[arg-type]
    link.adopt_session(SESSION, time.monotonic_ns() - int(silent_s * 1e9), last)
    return link


def _sealed(name: str, freshness: int, rng: np.random.Generator) -> tuple[int, bytes]:
    frame_id, packed = catalog.pack(name, {}, strict=False)
    body = bytearray(packed)
    body[2:] = bytes(rng.integers(0, 256, 6, dtype=np.uint8))  # any content
    return frame_id, seal(frame_id, body, freshness, SESSION)


def _flipped(frame_id: int, data: bytes, bit: int) -> tuple[int, bytes]:
    """As the fault proxy flips a CAN frame: the 2 id bytes then the payload;
    a flip above the 11-bit id arrives as the highest id."""
    raw = bytearray(frame_id.to_bytes(2, "little") + data)
    raw[bit // 8] ^= 1 << (bit % 8)
    return min(int.from_bytes(raw[:2], "little"), 0x7FF), bytes(raw[2:])


def _drops(link: HostLink) -> int:
    return sum(v for k, v in link.counters.snapshot().items() if k not in TRAFFIC)


@pytest.mark.parametrize("name", BOUND_TELEMETRY)
def test_no_single_bit_flip_of_a_bound_device_frame_is_used(name: str) -> None:
    """Every bit of the id and the payload, at freshness values across the
    epochs: the frame is dropped and counted once, never handed on (the old
    catch-up used about 1 in 400 of these; 1 in 90 with the folded implicit
    word of the final E2E input).

    The host has heard every stream up to the same epoch here. A flip of the
    id onto another stream whose freshness has other high bits differs from
    a frame of that stream in more than one bit, and CRC-8 lets 1 in 256 of
    those through (its residual rate for any multi-bit corruption;
    docs/threat-model.md): a rate, not a guarantee, so it is not claimed."""
    rng = np.random.default_rng(len(name))
    used = []
    # 3400 and 3900: the old catch-up took a flip of freshness bit 3 (byte 1)
    # in 3328..4095 as a frame 4 or 5 wraps on, every time (the difference is
    # an error pattern CRC-8/AUTOSAR does not see); the rest random.
    lasts = (0, 200, 255, 256, 3400, 3900, 70_000, *rng.integers(256, 1 << 24, 12).tolist())
    for last, step in itertools.product(lasts, (1, 2, 40)):
        frame_id, data = _sealed(name, last + step, rng)
        for bit in range(16 + 64):
            link = _host_in_session(dict.fromkeys(ALL_IDS, last))
            flipped_id, flipped = _flipped(frame_id, data, bit)
            if (flipped_id, flipped) == (frame_id, data):
                continue  # a flip of an id bit the 11-bit id does not have
            before = _drops(link)
            if link.receive(flipped_id, flipped) is not None:
                used.append((last, step, bit))
            assert _drops(link) == before + 1, (name, last, step, bit, link.counters.snapshot())
        # The intact frame is taken: the flips above were refused for their
        # flip. (Unless it skips frames and verifies session-less too: that
        # one is ambiguous and refused, 1 in 256, hal/e2e.py max_lost.)
        if not (step > 1 and intact(frame_id, data)):
            fresh = _host_in_session(dict.fromkeys(ALL_IDS, last))
            assert fresh.receive(frame_id, data) is not None
    assert not used, f"{name}: corrupted frames used at (last, step, bit) {used[:5]}"


def test_a_one_way_outage_is_recovered_on_the_second_frame_after_it() -> None:
    """PulseSync at 100 frames/s for 1 s, then 7 s not heard (700 frames
    lost, beyond two wraps of the low byte): back on the second frame."""
    rng = np.random.default_rng(7)
    link = _host_in_session({}, silent_s=0.0)
    frame_id = catalog.frame_id("PulseSync")
    t0 = time.monotonic_ns()
    for freshness in range(0, 101):
        now = t0 + freshness * 10_000_000
        assert link.receive(*_sealed("PulseSync", freshness, rng), now) is not None
    at = t0 + 100 * 10_000_000 + 7_000_000_000
    first = _sealed("PulseSync", 800, rng)
    assert link.receive(*first, at) is None
    assert link.counters["resyncs_held"] == 1
    second = link.receive(*_sealed("PulseSync", 801, rng), at + 10_000_000)
    assert second is not None and second.counter == 801
    assert link.counters["resyncs"] == 1
    assert link.counters["lost_frames"] == 700  # 101..799 and the held 800
    third = link.receive(*_sealed("PulseSync", 802, rng), at + 20_000_000)
    assert third is not None and third.counter == 802
    assert link.has_session and link.receive_view().position(frame_id) == 802


def test_the_catch_up_looks_no_further_than_the_stream_can_have_gone() -> None:
    """The same stream heard 60 ms ago: a frame that verifies only 256 or
    more frames on is not a catch-up, whatever its CRC says (hal/stream_pace.py)."""
    rng = np.random.default_rng(9)
    link = _host_in_session({}, silent_s=0.0)
    t0 = time.monotonic_ns()
    for freshness in range(0, 101):
        link.receive(*_sealed("PulseSync", freshness, rng), t0 + freshness * 10_000_000)
    soon = t0 + 106 * 10_000_000
    assert link.receive(*_sealed("PulseSync", 100 + 256 + 6, rng), soon) is None
    assert link.counters["resyncs_held"] == 0
    assert link.receive(*_sealed("PulseSync", 106, rng), soon) is not None


def test_a_stream_whose_first_frames_were_all_lost_is_found_too() -> None:
    rng = np.random.default_rng(8)
    link = _host_in_session({})
    assert link.receive(*_sealed("ChannelStatus", 3 * 256 + 17, rng)) is None
    confirmed = link.receive(*_sealed("ChannelStatus", 3 * 256 + 18, rng))
    assert confirmed is not None and confirmed.counter == 3 * 256 + 18


def test_a_held_value_from_a_corrupted_frame_does_not_stop_the_stream() -> None:
    """A corrupted frame that found a wrong epoch is held; the stream's
    next good frames read by the ordinary rule and drop the held value."""
    session = Freshness(SESSION)
    frame_id, packed = catalog.pack("DeviceStatus", {}, strict=False)
    session.accept(frame_id, 500)
    session._held_rx[frame_id] = [500 + 3 * 256 + 1]  # as if a corrupt frame had found it
    good = session.check(frame_id, seal(frame_id, packed, 501, SESSION), resync_epochs=4)
    assert (good.verdict, good.freshness) == (Verdict.NEW, 501)
    assert session._held_rx == {}


def test_a_held_value_is_confirmed_only_by_a_frame_ahead_of_it() -> None:
    session = Freshness(SESSION)
    frame_id, packed = catalog.pack("DeviceStatus", {}, strict=False)
    session.accept(frame_id, 100)
    outage = 100 + 2 * 256 + 50
    assert session.check(frame_id, seal(frame_id, packed, outage, SESSION), resync_epochs=4).held
    # The same frame again (a duplicate) does not confirm it, nor does an older one.
    again = session.check(frame_id, seal(frame_id, packed, outage, SESSION), resync_epochs=4)
    assert again.verdict is None
    older = session.check(frame_id, seal(frame_id, packed, outage - 5, SESSION), resync_epochs=4)
    assert older.verdict is None
    ahead = session.check(frame_id, seal(frame_id, packed, outage + 3, SESSION), resync_epochs=4)
    assert (ahead.verdict, ahead.freshness, ahead.lost) == (
        Verdict.NEW,
        outage + 3,
        outage + 2 - 100,
    )
