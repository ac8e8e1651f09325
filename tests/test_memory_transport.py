"""The in-memory transport pair (hal/memory_transport.py): frames pass both
ways in order without a thread, a full end drops and counts, a closed end
fails like a port that went away; a HostLink's receiver thread reads it
like any transport."""

from __future__ import annotations

import pytest

from hal.auth import VIRTUAL_DEVICE_KEY
from hal.catalog import load_catalog
from hal.e2e import seal
from hal.host_link import HostLink
from hal.memory_transport import MAX_QUEUED_FRAMES, memory_pair

catalog = load_catalog()


def test_frames_pass_both_ways_in_order_without_a_thread() -> None:
    host, device = memory_pair()
    for i in range(5):
        host.send(0x100 + i, bytes([i] * 8))
    device.send(0x190, bytes(8))
    assert [device.recv(0.0) for _ in range(6)] == [
        *((0x100 + i, bytes([i] * 8)) for i in range(5)),
        None,
    ]
    assert host.recv(0.0) == (0x190, bytes(8)) and host.recv(0.0) is None
    assert host.counters["frames_tx"] == 5 and device.counters["frames_tx"] == 1


def test_a_sent_buffer_changed_afterwards_does_not_change_the_frame() -> None:
    host, device = memory_pair()
    data = bytearray(8)
    host.send(0x100, data)  # type: ignore[arg-type]
    data[0] = 0xFF
    assert device.recv(0.0) == (0x100, bytes(8))


def test_a_full_end_drops_and_counts() -> None:
    host, device = memory_pair()
    for _ in range(MAX_QUEUED_FRAMES + 3):
        host.send(0x100, bytes(8))
    assert device.pending() == MAX_QUEUED_FRAMES
    assert host.counters["tx_dropped"] == 3


def test_a_closed_end_fails_like_a_port_that_went_away() -> None:
    host, device = memory_pair()
    device.close()
    with pytest.raises(OSError):
        host.send(0x100, bytes(8))
    assert device.recv(1.0) is None  # returns at once: nothing will come


def test_a_host_links_receiver_thread_reads_its_end() -> None:
    host_end, device_end = memory_pair()
    link = HostLink(host_end, pairing_key=VIRTUAL_DEVICE_KEY).start(
        connect=False, heartbeat_thread=False
    )
    try:
        fid, packed = catalog.pack(
            "DeviceStatus", {"state": 1, "phase": 0, "battery_pct": 80, "host_link_ok": 0}
        )
        device_end.send(fid, seal(fid, packed, 0))
        assert link.wait_alive(2.0)
        assert link.last_status is not None and link.last_status.name == "DeviceStatus"
    finally:
        link.abandon()
