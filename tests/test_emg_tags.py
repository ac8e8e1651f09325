"""EMG tagged per batch (protocol 3, hal/emg_tags.py): the device follows each
batch of up to 8 EmgSamples with one DeviceAuthenticator, and the host reads
EMG only once its batch's tag verifies. Driven in simulated time, the
firmware and its EMG front end ticked by hand, the host link's receive path
with no wire: a node that forges, replays, injects or floods EMG moves
nothing, and the owner's next good batch is read with its true indices."""

from __future__ import annotations

import logging
import random

import pytest

from hal.auth import VIRTUAL_DEVICE_KEY, SessionKey
from hal.catalog import Decoded, load_catalog
from hal.e2e import seal
from hal.emg_tags import BATCH_FRAMES, BATCH_MAX_US, HELD_MAX, WAIT_NS
from hal.host_link import HostLink
from hal.protocol import NackCode
from tests.emg_rig import EmgRig, Sent, is_emg_tag
from tests.test_e2e_catch_up import _NoWire

catalog = load_catalog()
EMG = catalog.frame_id("EmgSamples")
TAG_ID = catalog.frame_id("DeviceAuthenticator")
Frame = tuple[int, bytes]
US = 1000  # ns


def batches(wire: list[Sent]) -> list[tuple[list[Sent], Sent]]:
    """The EmgSamples between two EMG batch tags, with the tag after them
    (the frames of a batch still open at the end are left out)."""
    out: list[tuple[list[Sent], Sent]] = []
    run: list[Sent] = []
    for sent in wire:
        if sent.frame[0] == EMG:
            run.append(sent)
        elif is_emg_tag(sent.frame):
            out.append((run, sent))
            run = []
    assert len(run) < BATCH_FRAMES
    return out


def host(key: SessionKey, check: bool = True) -> tuple[HostLink, list[tuple[Decoded, int]]]:
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY, check_device_tags=check)  # type: ignore[arg-type]
    link.adopt_session(key.session_id, 0, key=key)
    read: list[tuple[Decoded, int]] = []
    link.subscribe(lambda msg, now: read.append((msg, now)) if msg.name == "EmgSamples" else None)
    return link, read


def feed(link: HostLink, wire: list[Sent] | list[Frame], t_ns: int | None = None) -> None:
    for item in wire:
        if isinstance(item, Sent):
            link.receive(*item.frame, item.t_us * US if t_ns is None else t_ns)
        else:
            link.receive(*item, t_ns)


def emg_of(wire: list[Sent]) -> list[Sent]:
    return [s for s in wire if s.frame[0] == EMG]


def forged_emg(key: SessionKey, freshness: int, channel: int = 1, index: int = 0) -> Frame:
    """What a node that saw the challenge and the stream seals: the CRC right
    (session id, freshness), the samples its own."""
    fid, packed = catalog.pack(
        "EmgSamples", {"channel": channel, "sample_index": index, "sample0": 999, "sample1": -999}
    )
    return fid, seal(fid, packed, freshness, key.session_id)


def emg_tag(counter: int, tag: int) -> Frame:
    fid, packed = catalog.pack("DeviceAuthenticator", {"tagged_id": EMG, "tag": tag})
    return fid, seal(fid, packed, counter)


# ------------------------------------------------------------ the device
def test_the_device_tags_every_emg_frame_in_batches_of_at_most_eight() -> None:
    rig = EmgRig()
    key = rig.open()
    rig.stream(0b1, 2500)
    wire = rig.run(500_000)
    found = batches(wire)
    last_tag = max(i for i, s in enumerate(wire) if is_emg_tag(s.frame))
    assert sum(len(run) for run, _ in found) == len(emg_of(wire[:last_tag])) > 600
    sizes = [len(run) for run, _ in found]
    assert max(sizes) == BATCH_FRAMES and min(sizes) >= 1
    # Most are full: one tag per 8 frames, not one per frame.
    assert len(found) <= len(emg_of(wire)) / BATCH_FRAMES * 1.1
    freshness = 0
    for run, tag in found:
        frames = tuple(s.frame[1] for s in run)
        last = freshness + len(frames) - 1
        value = int(catalog.unpack(*tag.frame, 0).signals["tag"])
        assert tag.frame[1][1] == frames[-1][1]  # the tag's counter: the last frame's
        assert key.verify_batch(EMG, frames, last, value)
        assert not key.verify_batch(EMG, frames, last + 256, value)
        freshness = last + 1
        # No frame waits for its tag longer than the batch's bound.
        assert tag.t_us - run[0].t_us <= BATCH_MAX_US


@pytest.mark.parametrize("rate_hz", [1000, 2000])
def test_a_slow_stream_is_tagged_within_the_batch_bound(rate_hz: int) -> None:
    rig = EmgRig()
    rig.open()
    rig.stream(0b1, rate_hz)
    found = batches(rig.run(300_000))
    assert found
    assert max(tag.t_us - run[0].t_us for run, tag in found) <= BATCH_MAX_US


def test_the_end_of_the_stream_and_of_the_session_close_the_batch() -> None:
    rig = EmgRig()
    key = rig.open()
    rig.stream(0b1, 2500)
    rig.run(105_000)
    assert rig.command("SetEmgStream", channel_mask=0, sample_rate_hz=0) is NackCode.ACK
    stop_us = rig.d.now_us
    wire = rig.run(5_000)
    found = batches(rig.wire)
    assert found[-1][1].t_us <= stop_us + 1000  # the next tick
    assert not emg_of(wire)
    # And a session's end: its last batch is tagged under its own key.
    rig.stream(0b1, 2500)
    rig.run(103_000)
    assert rig.command("Arm", armed=0) is NackCode.ACK
    assert rig.command("CloseSession", reason=0) is NackCode.ACK
    rig.run(2_000)
    run, tag = batches(rig.wire)[-1]
    link, read = host(key)
    feed(link, rig.wire)
    assert [m.counter for m, _ in read][-len(run) :] == list(
        range(read[-1][0].counter - len(run) + 1, read[-1][0].counter + 1)
    )
    assert link.counters["emg_batches_dropped"] == 0 and tag.frame[1][1] == run[-1].frame[1][1]


# -------------------------------------------------------------- the host
def recorded(
    seconds_us: int = 200_000, mask: int = 0b1, seed: int = 0
) -> tuple[SessionKey, list[Sent]]:
    rig = EmgRig(seed)
    key = rig.open()
    rig.stream(mask, 2500)
    return key, rig.run(seconds_us)


def test_the_host_reads_every_batch_in_order_with_its_sample_indices() -> None:
    key, wire = recorded(mask=0b11)
    link, read = host(key)
    feed(link, wire)
    last_tag = max(i for i, s in enumerate(wire) if is_emg_tag(s.frame))
    sent = emg_of(wire[:last_tag])
    assert [m.counter for m, _ in read] == list(range(len(sent)))
    indices = [(int(m.signals["channel"]), int(m.signals["sample_index"])) for m, _ in read]
    expected = [
        (
            int(catalog.unpack(*s.frame, 0).signals["channel"]),
            int(catalog.unpack(*s.frame, 0).signals["sample_index"]),
        )
        for s in sent
    ]
    assert indices == expected
    # Each is stamped with when its own frame arrived, not its batch's tag.
    assert [t for _, t in read] == [s.t_us * US for s in sent]
    assert link.counters["emg_batches_dropped"] == 0
    assert link.counters["device_tag_failures"] == 0


def test_emg_is_held_until_its_batch_tag_verifies() -> None:
    key, wire = recorded()
    link, read = host(key)
    run, tag = batches(wire)[0]
    feed(link, [s.frame for s in run], 0)
    assert read == [] and link.receive_view().position(EMG) is None
    feed(link, [tag.frame], 0)
    assert [m.counter for m, _ in read] == list(range(len(run)))
    assert link.receive_view().position(EMG) == len(run) - 1


def test_a_forged_frame_in_place_of_a_real_one_drops_the_batch_counted(
    caplog: pytest.LogCaptureFixture,
) -> None:
    key, wire = recorded()
    link, read = host(key)
    (zeroth, tag0), (first, tag1), (second, tag2) = batches(wire)[:3]
    feed(link, [*(s.frame for s in zeroth), tag0.frame], 0)
    n0 = len(zeroth)
    swapped = [s.frame for s in first]
    swapped[3] = forged_emg(key, n0 + 3)
    with caplog.at_level(logging.ERROR, logger="hal.host_link"):
        feed(link, [*swapped, tag1.frame], 0)
        assert len(read) == n0 and link.counters["device_tag_failures"] == 1
        feed(link, [*(s.frame for s in second), tag2.frame], 0)
    # The honest cost: the batch is lost whole, counted; the next is read,
    # and the stream knows what it lost.
    assert link.counters["emg_batches_dropped"] == 1
    assert link.counters["device_tags_missing"] == len(first)
    start = n0 + len(first)
    assert [m.counter for m, _ in read[n0:]] == list(range(start, start + len(second)))
    assert link.counters["lost_frames"] == len(first)
    assert "device frame 0x600: no tag" in caplog.text


def test_a_frame_injected_mid_batch_fails_it_and_the_next_batch_is_read() -> None:
    key, wire = recorded()
    link, read = host(key)
    (first, tag1), (second, tag2) = batches(wire)[:2]
    frames = [s.frame for s in first]
    for counter in (4, 40):  # a copy of a real counter, and one of its own
        injected = [*frames[:4], forged_emg(key, counter), *frames[4:], tag1.frame]
        link, read = host(key)
        feed(link, injected, 0)
        assert read == []
        feed(link, [*(s.frame for s in second), tag2.frame], 0)
        assert [m.counter for m, _ in read] == [len(first) + k for k in range(len(second))]
        assert link.counters["emg_batches_dropped"] == 1


def test_a_forged_batch_tag_costs_the_owner_nothing() -> None:
    key, wire = recorded()
    link, read = host(key)
    run, tag = batches(wire)[0]
    frames = [s.frame for s in run]
    # Ahead of the owner's tag, for the same last frame, and for one inside it.
    feed(link, [*frames, emg_tag(frames[-1][1][1], 0xDEADBEEF), emg_tag(frames[2][1][1], 7)], 0)
    assert read == [] and link.counters["device_tag_failures"] == 2
    feed(link, [tag.frame], 0)
    assert [m.counter for m, _ in read] == list(range(len(run)))
    assert link.counters["emg_batches_dropped"] == 0


def test_a_forged_batch_of_the_forgers_own_is_never_read() -> None:
    key, _ = recorded()
    link, read = host(key)
    rng = random.Random(3)
    frames = [forged_emg(key, k, index=2 * k) for k in range(BATCH_FRAMES)]
    for _ in range(64):
        feed(link, [*frames, emg_tag(frames[-1][1][1], rng.getrandbits(32))], 0)
    assert read == [] and link.receive_view().position(EMG) is None
    assert link.counters["device_tag_failures"] == 64


def test_a_replayed_batch_of_an_earlier_epoch_or_session_moves_nothing() -> None:
    key, wire = recorded(1_200_000)
    found = batches(wire)
    link, read = host(key)
    # The first 256 frames and more read; then batch 0 again (its counters
    # come round: an earlier epoch), frames and tag exactly as recorded.
    upto = next(
        i for i, (run, _) in enumerate(found) if sum(len(r) for r, _ in found[: i + 1]) > 300
    )
    for run, tag in found[: upto + 1]:
        feed(link, [*run, tag])
    n = len(read)
    replay = [*(s.frame for s in found[0][0]), found[0][1].frame]
    feed(link, replay, found[upto][1].t_us * US)
    assert len(read) == n
    # Another session's batch (the same device, a new session: its own key).
    other_key, other = recorded(seed=1)
    assert other_key.session_id != key.session_id
    run, tag = batches(other)[0]
    feed(link, [*(s.frame for s in run), tag.frame], found[upto][1].t_us * US)
    assert len(read) == n
    # And the owner's next batch is read with the right counters.
    nxt, nxt_tag = found[upto + 1]
    feed(link, [*nxt, nxt_tag])
    assert [m.counter for m, _ in read[n:]] == [
        read[n - 1][0].counter + 1 + k for k in range(len(nxt))
    ]


def test_a_flood_of_forged_emg_is_counted_and_the_owners_next_batch_is_read() -> None:
    key, wire = recorded()
    link, read = host(key)
    (first, tag1), (second, tag2) = batches(wire)[:2]
    flood = [forged_emg(key, k) for k in range(3 * HELD_MAX)]
    feed(
        link, [*(s.frame for s in first[:2]), *flood, *(s.frame for s in first[2:]), tag1.frame], 0
    )
    assert link.counters["device_tag_hold_overflows"] > 0
    dropped = link.counters["emg_batches_dropped"]
    assert dropped >= 1 and read == []
    feed(link, [*(s.frame for s in second), tag2.frame], 0)
    assert [m.counter for m, _ in read] == [len(first) + k for k in range(len(second))]
    # Every frame held is accounted for: read, or given up and counted.
    assert link.counters["device_tags_missing"] + len(read) == len(first) + len(flood) + len(second)


def test_frames_whose_batch_tag_never_comes_are_given_up_after_the_wait() -> None:
    key, wire = recorded()
    link, read = host(key)
    run, _ = batches(wire)[0]
    feed(link, [s.frame for s in run], 0)
    link.release_held(WAIT_NS)
    assert link.counters["emg_batches_dropped"] == 0
    link.release_held(WAIT_NS + 1)
    assert link.counters["emg_batches_dropped"] == 1
    assert link.counters["device_tags_missing"] == len(run) and read == []


def test_a_host_that_checks_no_device_tags_reads_emg_by_its_crc_as_before() -> None:
    key, wire = recorded()
    link, read = host(key, check=False)
    feed(link, wire)
    assert [m.counter for m, _ in read] == list(range(len(emg_of(wire))))
    assert link.counters["device_tags_unchecked"] == len([s for s in wire if s.frame[0] == TAG_ID])


def test_a_batch_tag_that_overtakes_its_last_frame_still_releases_the_batch() -> None:
    """On CAN the tag (0x0F6) wins arbitration over a waiting 0x600: it may
    arrive before the batch's last frame. It is kept and tried when that
    frame comes; a forged one kept so costs the owner nothing."""
    key, wire = recorded()
    link, read = host(key)
    (first, tag1), (second, tag2) = batches(wire)[:2]
    frames = [s.frame for s in first]
    feed(link, [*frames[:-1], tag1.frame, frames[-1]], 0)
    assert [m.counter for m, _ in read] == list(range(len(first)))
    assert link.counters["device_tags_without_frame"] == 1
    frames = [s.frame for s in second]
    forged = emg_tag(frames[-1][1][1], 0x0BADF00D)
    feed(link, [*frames[:-1], forged, frames[-1], tag2.frame], 0)
    assert [m.counter for m, _ in read] == list(range(len(first) + len(second)))
    assert link.counters["device_tag_failures"] == 1
    assert link.counters["emg_batches_dropped"] == 0


def test_a_baseline_device_sends_no_batch_tags() -> None:
    """``--accept-untagged`` (bench/auth_cost.py's protocol-2 baseline): no
    tag of any kind, EMG included."""
    rig = EmgRig()
    rig.open()
    rig.d.fw.context.accept_untagged = True
    rig.stream(0b1, 2500)
    wire = rig.run(100_000)
    assert emg_of(wire) and not any(s.frame[0] == TAG_ID for s in wire)
