"""A node on the link forging the device's telemetry to our host, in
simulated time (tests/sim_world.py): the product's client in a protocol 3
session with the virtual device, and a forger stepped on the same clock that
hands the host, at every step, frames sealed right for the live session
(the session id and the next freshness of each stream, which a node that
watches the link knows) but without the session key: a DeviceStatus that
says the device latched an e-stop with an empty battery, a ChannelStatus
reporting 200 mA on channel 1, and a NACK for the command the host waits
on, each followed by a DeviceAuthenticator with a tag it had to guess. The
host acts on none of it and its session lives on; the device's own frames
are read as ever."""

from __future__ import annotations

import random

from hal.catalog import load_catalog
from hal.e2e import seal
from hal.protocol import DeviceState, NackCode, NackField, ResetReason
from hal.transport import FrameTransport
from stimulator.clients.client import StimulatorClient
from tests.forwarding_transport import ForwardingTransport
from tests.safety_configs import standard_config
from tests.sim_world import SimWorld

catalog = load_catalog()
STATUS = catalog.frame_id("DeviceStatus")
CHANNEL = catalog.frame_id("ChannelStatus")
ACK = catalog.frame_id("CommandAck")
SET_CHANNEL = catalog.frame_id("SetChannel")
TAG_ID = catalog.frame_id("DeviceAuthenticator")


class Forger:
    """Stepped by the world's clock: one burst of forged telemetry a step."""

    def __init__(self, stim: StimulatorClient, seed: int) -> None:
        self.stim = stim
        self.rng = random.Random(seed)
        self.sent = 0
        self.on = True

    def _forge(self, name: str, signals: dict[str, int]) -> None:
        link = self.stim.link
        session_id = link.session_id
        if session_id is None:
            return
        fid, packed = catalog.pack(name, signals)
        position = link.receive_view().position(fid)
        freshness = (position if position is not None else 0) + 1
        data = seal(fid, packed, freshness, session_id)
        tag_id, tag = catalog.pack(
            "DeviceAuthenticator", {"tagged_id": fid, "tag": self.rng.getrandbits(32)}
        )
        now = self.stim.clock_ns()
        link.receive(fid, data, now)
        link.receive(tag_id, seal(tag_id, tag, data[1]), now)
        self.sent += 1

    def step(self, now_ns: int) -> None:
        del now_ns
        if not self.on:
            return
        self._forge(
            "DeviceStatus",
            {
                "state": int(DeviceState.ESTOP),
                "phase": 0,
                "battery_pct": 3,
                "host_link_ok": 1,
            },
        )
        self._forge(
            "ChannelStatus",
            {"channel": 1, "current_ma": 200, "pulse_width_us": 300, "frequency_hz": 20},
        )
        self._forge(
            "CommandAck",
            {
                "acked_id": SET_CHANNEL,
                "acked_seq": 0,
                "code": int(NackCode.OUT_OF_RANGE),
                "detail": int(NackField.CURRENT),
            },
        )


def test_forged_telemetry_moves_nothing_and_the_session_lives_on() -> None:
    world = SimWorld()
    with world.open_client(2.0) as stim:
        stim.write_safety_config(standard_config())
        forger = Forger(stim, seed=28)
        world.clock.attach_peer(forger.step)
        session_id = stim.link.session_id
        battery: list[int] = []
        states: list[DeviceState | None] = []
        reported: list[float] = []

        def watch() -> bool:
            status = stim.link.last_status
            if status is not None:
                battery.append(int(status.signals["battery_pct"]))
            states.append(stim.device_state)
            report = stim.channel_reports.get(1)
            if report is not None:
                reported.append(report.current_ma)
            return False

        stim.arm()
        stim.set_channel(1, current_ma=60, pulse_width_us=300, frequency_hz=20)
        assert stim.wait_for(lambda s: s.reported_ma(1) == 60, 1.0)
        world.clock.wait_for(watch, 2.0)
        forger.on = False
        assert forger.sent > 300
        assert stim.link.counters["device_tag_failures"] >= forger.sent // 2
        # Nothing of it reached the host's view of the device.
        assert 3 not in battery and DeviceState.ESTOP not in states
        assert 200 not in reported and reported and set(reported) == {60}
        assert stim.device_state is DeviceState.ARMED
        # The session is the one it opened, alive, and commands still work.
        assert stim.link.session_id == session_id and not stim.link.session_lost
        stim.set_channel(1, current_ma=40, pulse_width_us=300, frequency_hz=20)
        assert stim.wait_for(lambda s: s.reported_ma(1) == 40, 1.0)
        stim.disarm()


class SpoiledTags(ForwardingTransport):
    """The device's line, with every DeviceAuthenticator's tag spoiled while
    ``spoil`` is set (its CRC re-sealed, so only the tag is wrong): the
    device's own frames stop verifying at the host."""

    def __init__(self, inner: FrameTransport) -> None:
        super().__init__(inner)
        self.spoil = False

    def send(self, frame_id: int, data: bytes) -> None:
        if self.spoil and frame_id == TAG_ID:
            msg = catalog.unpack(frame_id, data, data[1])
            _, packed = catalog.pack(
                "DeviceAuthenticator",
                {"tagged_id": int(msg.signals["tagged_id"]), "tag": int(msg.signals["tag"]) ^ 1},
            )
            data = seal(frame_id, packed, data[1])
        self.inner.send(frame_id, data)


def test_when_the_devices_own_frames_stop_verifying_the_device_is_lost() -> None:
    """Nothing of a frame whose tag fails is used, so the host's device
    timeout takes over as for a silent device (the supervisor's DEVICE
    LOST); when the tags verify again, the device is back."""
    world = SimWorld()
    line = SpoiledTags(world.device.transport)
    world.device.transport = line
    with world.open_client(2.0) as stim:
        assert stim.device_alive
        heard = stim.link.last_status
        line.spoil = True
        world.clock.run_for(1.0)
        assert not stim.device_alive
        assert stim.link.counters["device_tag_failures"] > 50
        assert stim.link.last_status == heard, "no status of a spoiled tag was read"
        line.spoil = False
        assert world.clock.wait_for(lambda: stim.device_alive, 1.0)
        assert stim.link.last_status != heard


# The host's device timeout and the device's status period (LinkTiming, the
# default profile): what docs/safety.md promises a reset is noticed within.
DEVICE_TIMEOUT_S = 0.25
STATUS_PERIOD_S = 0.05
HEARTBEAT_TIMEOUT_S = 0.25


def _ended_after_s(stim: StimulatorClient, start_ns: int) -> float:
    ended = stim.link.session_ended_ns
    assert ended is not None
    return (ended - start_ns) / 1e9


def test_the_devices_tagged_end_of_a_session_is_believed_at_once() -> None:
    """The owner's heartbeats stop (a hung host): the device ends the session
    at its heartbeat timeout and tags its first statuses after the end under
    the ended session's key; the host believes two of them as they come, so
    it learns of the end within two status periods of it, long before its
    own device timeout would let an untagged status count, and never calls
    the device lost."""
    world = SimWorld()
    with world.open_client(2.0) as stim:
        start = world.clock()
        stim.link.pause_heartbeat()
        assert world.clock.wait_for(lambda: stim.link.session_lost, 2.0)
        noticed_s = _ended_after_s(stim, start)
        assert noticed_s <= HEARTBEAT_TIMEOUT_S + 3 * STATUS_PERIOD_S, noticed_s
        assert noticed_s < HEARTBEAT_TIMEOUT_S + DEVICE_TIMEOUT_S, "read by its tags"
        assert stim.link.counters["device_lost"] == 0 and stim.device_alive
        assert stim.link.counters["device_tag_failures"] == 0
        print(f"\nheartbeat timeout: the host noticed the end {noticed_s * 1000:.0f} ms on")


def test_a_device_reset_still_ends_the_session_within_the_device_timeout() -> None:
    """A device that reset lost the session key: its statuses come
    session-less and untagged. The host says DEVICE LOST at its device
    timeout (docs/safety.md row 10) and believes the untagged statuses once
    no bound status came for that timeout: the session ends within the
    device timeout and two status periods."""
    world = SimWorld()
    with world.open_client(2.0) as stim:
        world.clock.run_for(0.2)
        start = world.clock()
        world.device.restart(ResetReason.WATCHDOG)
        assert world.clock.wait_for(lambda: stim.link.session_lost, 2.0)
        noticed_s = _ended_after_s(stim, start)
        lost = stim.link.lost_events
        assert lost and (lost[0] - start) / 1e9 <= DEVICE_TIMEOUT_S + STATUS_PERIOD_S
        assert noticed_s <= DEVICE_TIMEOUT_S + 2 * STATUS_PERIOD_S, noticed_s
        assert world.clock.wait_for(lambda: stim.device_alive, 0.2), "heard again, session-less"
        print(f"\ndevice reset: the host noticed the end {noticed_s * 1000:.0f} ms on")


def test_forged_session_less_end_statuses_do_not_end_a_live_session() -> None:
    """A node on the link says the device ended the session: session-less
    DeviceStatus frames with the host link down (two, then twenty, in
    pairs back to back, so that no bound status comes between the two of a
    pair; every other one with a guessed tag). The device still reports,
    bound and tagged: the host's session lives on, commands work."""
    world = SimWorld()
    rng = random.Random(31)
    with world.open_client(2.0) as stim:
        session_id = stim.link.session_id
        fid, packed = catalog.pack(
            "DeviceStatus", {"state": 1, "phase": 0, "battery_pct": 80, "host_link_ok": 0}
        )
        counter = 0
        for forged in (2, 20):
            for i in range(forged):
                data = seal(fid, packed, counter)
                counter += 1
                stim.link.receive(fid, data, world.clock())
                if i % 2:
                    _, tag = catalog.pack(
                        "DeviceAuthenticator", {"tagged_id": fid, "tag": rng.getrandbits(32)}
                    )
                    stim.link.receive(TAG_ID, seal(TAG_ID, tag, data[1]), world.clock())
                    world.clock.run_for(STATUS_PERIOD_S)
            assert stim.link.session_id == session_id and not stim.link.session_lost, forged
        assert stim.link.counters["sessions_lost"] == 0 and stim.device_alive
        stim.write_safety_config(standard_config())
        stim.arm()
        assert stim.wait_for(lambda s: s.device_state is DeviceState.ARMED, 1.0)
        stim.disarm()
