"""The host link on an injected clock, driven by one thread in simulated
time: the heartbeat step (``heartbeat_due`` / ``tick``), the device's
liveness, the withheld heartbeat of a stalled owner and the ack wait all
run on the clock the link was given, over an in-memory transport pair
(hal/memory_transport.py)."""

from __future__ import annotations

import time

import pytest

from hal.auth import VIRTUAL_DEVICE_KEY
from hal.catalog import load_catalog
from hal.e2e import Freshness, intact, seal
from hal.errors import CommandTimeout
from hal.host_link import CommandRecord, HostLink, LinkTiming
from hal.memory_transport import memory_pair
from tests.sim_clock import SimClock

SESSION = 0x5EED1234
MS = 1_000_000
catalog = load_catalog()
HEARTBEAT = catalog.frame_id("HostHeartbeat")
STATUS = catalog.frame_id("DeviceStatus")
LIVE = {"state": 1, "phase": 2, "battery_pct": 80, "host_link_ok": 1}


def _run(link: HostLink, clock: SimClock, until_ns: int, step_ns: int = MS) -> None:
    """What a simulated-time driver does in place of the heartbeat thread."""
    while clock.now_ns < until_ns:
        if link.heartbeat_due(clock.now_ns):
            link.tick(clock.now_ns)
        clock.now_ns += step_ns


def _status(freshness: int) -> tuple[int, bytes]:
    fid, packed = catalog.pack("DeviceStatus", LIVE)
    return fid, seal(fid, packed, freshness, SESSION)


def test_heartbeats_go_out_every_period_of_simulated_time_bound_to_the_session() -> None:
    clock = SimClock()
    host_end, device_end = memory_pair()
    link = HostLink(
        host_end, LinkTiming(heartbeat_period_s=0.05), clock=clock, pairing_key=VIRTUAL_DEVICE_KEY
    )
    link.adopt_session(SESSION)
    _run(link, clock, 1000 * MS)
    beats = []
    while (frame := device_end.recv(0.0)) is not None:
        beats.append(frame)
    assert len(beats) == 20  # at 0, 50, ... 950 ms
    device = Freshness(SESSION)
    for i, (frame_id, data) in enumerate(beats):
        assert frame_id == HEARTBEAT
        assert intact(frame_id, data, SESSION, i)  # bound, freshness 0, 1, ...
        check = device.check(frame_id, data)
        assert check.freshness == i
        msg = catalog.unpack(frame_id, data, i, True)
        assert msg.signals["host_time_ms"] == 50 * i  # the link's clock, not the wall's
    assert set(link.heartbeat_intervals_ns) == {50 * MS}


def test_the_device_is_lost_once_its_status_is_older_than_the_timeout() -> None:
    clock = SimClock()
    host_end, _device_end = memory_pair()
    timing = LinkTiming(heartbeat_period_s=0.05, device_timeout_s=0.25)
    link = HostLink(host_end, timing, clock=clock, pairing_key=VIRTUAL_DEVICE_KEY)
    link.adopt_session(SESSION)
    told: list[bool] = []
    link.on_link_change(told.append)
    assert link.receive(*_status(1)) is not None  # heard at t = 0
    assert link.device_alive and told == [True]
    _run(link, clock, 300 * MS)
    assert link.device_alive  # 250 ms is not older than the timeout
    _run(link, clock, 301 * MS)
    assert not link.device_alive and told == [True, False]
    assert link.lost_events == [300 * MS]


def test_a_stalled_owner_has_its_heartbeats_withheld_in_simulated_time() -> None:
    clock = SimClock()
    host_end, device_end = memory_pair()
    link = HostLink(
        host_end, LinkTiming(heartbeat_period_s=0.05), clock=clock, pairing_key=VIRTUAL_DEVICE_KEY
    )
    link.adopt_session(SESSION)
    link.require_liveness(0.12)
    _run(link, clock, 100 * MS)  # 0 and 50 ms: the proof is fresh
    link.prove_alive()
    _run(link, clock, 400 * MS)  # proved at 100 ms: 100, 150, 200 go; 250..350 not
    sent = device_end.pending()
    assert (sent, link.counters["heartbeats_withheld"]) == (5, 3)


def test_a_tick_that_fell_behind_does_not_burst() -> None:
    clock = SimClock()
    host_end, device_end = memory_pair()
    link = HostLink(
        host_end, LinkTiming(heartbeat_period_s=0.05), clock=clock, pairing_key=VIRTUAL_DEVICE_KEY
    )
    link.adopt_session(SESSION)
    link.tick(0)
    assert not link.heartbeat_due(49 * MS) and link.heartbeat_due(50 * MS)
    link.tick(1000 * MS)  # suspended for a second
    assert not link.heartbeat_due(1049 * MS) and link.heartbeat_due(1050 * MS)
    assert device_end.pending() == 2


def test_the_ack_wait_is_measured_on_the_links_clock() -> None:
    """A command nobody answers times out after ``attempts`` x the ack
    timeout of the link's clock: 30 simulated seconds here, a moment of the
    wall's (a clock that runs 100 ms per reading)."""

    class FastClock:
        def __init__(self) -> None:
            self.now_ns = 0

        def __call__(self) -> int:
            self.now_ns += 100 * MS
            return self.now_ns

    clock = FastClock()
    host_end, device_end = memory_pair()
    timing = LinkTiming(ack_timeout_s=10.0, max_retries=2)
    link = HostLink(host_end, timing, clock=clock, pairing_key=VIRTUAL_DEVICE_KEY)
    link.adopt_session(SESSION)
    records: list[CommandRecord] = []
    link.on_command(records.append)
    t0 = time.monotonic()
    with pytest.raises(CommandTimeout):
        link.command("Arm", {"armed": 1})
    assert time.monotonic() - t0 < 5.0
    assert device_end.pending() == 3 and link.counters["retries"] == 2
    (record,) = records
    assert record.outcome == "timeout" and record.done_ns - record.sent_ns >= 30_000 * MS


def test_a_link_started_without_its_heartbeat_thread_beats_only_when_ticked() -> None:
    clock = SimClock()
    host_end, device_end = memory_pair()
    link = HostLink(host_end, clock=clock, pairing_key=VIRTUAL_DEVICE_KEY).start(
        connect=False, heartbeat_thread=False
    )
    try:
        link.adopt_session(SESSION)
        time.sleep(0.2)  # four periods of the wall's time
        assert device_end.pending() == 0
        link.tick(clock())
        assert device_end.pending() == 1
    finally:
        link.abandon()
