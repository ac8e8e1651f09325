"""The device is safe on its own, whatever a host sends (issue: device safety
kernel and protocol v2). A raw peer (tests/raw_peer.py) with no host-side
checks drives the virtual stimulator, as a buggy host, a second host and a
recorder/replayer on the line would. Every case below was accepted by
protocol 1.

The cases run in simulated time (the device and the peers on one clock and
one in-memory bus: tests/sim_peer.py), so a loaded machine cannot change a
result. Real-time smoke tests stay, alone in the exclusive phase: the unsafe
standing commands over a real pty to another process and over a virtual CAN
bus, and the store across a device process's power cut."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path

import pytest

from hal.crc import crc32c
from hal.e2e import Freshness, intact
from hal.protocol import ConfigState, DeviceState, NackCode, NackField, Phase, ResetReason
from hal.safety_config import SafetyConfig
from tests.backends import device_process, inprocess_can_virtual
from tests.raw_peer import RawPeer
from tests.safety_configs import standard_config
from tests.sim_peer import open_peer, sim_device, world_at

SWING_MAX_S = 1.5


def can_device() -> AbstractContextManager[str]:
    return inprocess_can_virtual("hostile")


SIM = "memory-simtime"
BACKENDS = {
    "serial-pty-process": lambda: device_process("--serial", "pty"),
    "can-virtual": can_device,
    SIM: sim_device,
}
# The CAN device and the peers (receive and heartbeat threads each) are
# threads of this process on the protocol's real timeouts: run alone
# (python -m tests, phase 2). Beside a busy second worker the owner's reset
# went unanswered for 3 s twice in a row in CI.
REAL = pytest.mark.exclusive
SIM_TIME = pytest.param(SIM, marks=pytest.mark.sim_time)
# The real-time smoke: one case on each real backend, and on the simulated one.
EVERY_BACKEND = [
    pytest.param("serial-pty-process", marks=REAL),
    pytest.param("can-virtual", marks=REAL),
    SIM_TIME,
]


@pytest.fixture(params=[SIM_TIME])
def address(request: pytest.FixtureRequest) -> Iterator[str]:
    with BACKENDS[request.param]() as addr:
        yield addr


@contextmanager
def peer(address: str) -> Iterator[RawPeer]:
    p = open_peer(address)
    try:
        p.status(2.0)
        yield p
    finally:
        p.close()


def store(p: RawPeer, config: SafetyConfig) -> NackCode | None:
    image = config.to_bytes()
    assert p.cmd("StoreBegin", region=0, length_bytes=len(image)) is NackCode.ACK
    padded = image + bytes(-len(image) % 4)
    for chunk in range(len(padded) // 4):
        data = int.from_bytes(padded[4 * chunk : 4 * chunk + 4], "little")
        assert p.cmd("StoreWrite", region=0, chunk=chunk, data=data) is NackCode.ACK
    return p.cmd("StoreCommit", region=0, image_crc=crc32c(image))


def set_ch(
    p: RawPeer, channel: int, current: float, pw: int = 300, hz: float = 20
) -> NackCode | None:
    return p.cmd(
        "SetChannel", channel=channel, current_ma=current, pulse_width_us=pw, frequency_hz=hz
    )


def owned(p: RawPeer, config: SafetyConfig | None = None) -> None:
    assert p.open_session() is NackCode.ACK
    p.start_heartbeats()
    assert store(p, config or standard_config()) is NackCode.ACK
    assert p.cmd("Arm", armed=1) is NackCode.ACK


def stand(p: RawPeer) -> None:
    assert p.cmd("SetPhase", phase=int(Phase.STAND_UP)) is NackCode.ACK
    for ch in (1, 2):
        assert set_ch(p, ch, 150) is NackCode.ACK
    p.pause(0.2)
    assert p.cmd("SetPhase", phase=int(Phase.STANCE)) is NackCode.ACK


def reported(p: RawPeer, channel: int) -> float:
    start = len(p.seen)
    msg = p.wait(
        lambda m: m.name == "ChannelStatus" and m.signals["channel"] == channel, 1.0, start
    )
    return float(msg.signals["current_ma"])


def pulses_of(p: RawPeer, channel: int, since: int) -> list[tuple[int, float]]:
    return [
        (int(s.msg.signals["device_time_us"]), float(s.msg.signals["current_ma"]))
        for s in p.seen[since:]
        if s.msg.name == "PulseSync" and s.msg.signals["channel"] == channel
    ]


# ------------------------------------------------ 1. unsafe standing commands
@pytest.mark.parametrize("address", EVERY_BACKEND, indirect=True)
def test_unsafe_commands_while_standing_are_refused_or_limited(address: str) -> None:
    with peer(address) as p:
        owned(p)
        stand(p)
        assert set_ch(p, 1, 0) is NackCode.STANCE_MIN
        assert set_ch(p, 2, 0) is NackCode.STANCE_MIN
        assert p.cmd("SetCeiling", channel=1, ceiling_ma=400) is NackCode.BAD_STATE
        assert p.cmd("SetCeiling", channel=2, ceiling_ma=20) is NackCode.STANCE_MIN
        assert set_ch(p, 1, 400) is NackCode.ABOVE_CEILING
        assert p.cmd("SetPhase", phase=int(Phase.STANDBY)) is NackCode.PHASE_RULE
        assert p.cmd("Arm", armed=0) is NackCode.PHASE_RULE
        # 150 -> 220 mA in one command: accepted, delivered within the rise rate.
        start = len(p.seen)
        assert set_ch(p, 1, 220) is NackCode.ACK
        p.pause(0.4)
        amps = [a for _, a in pulses_of(p, 1, start)]
        assert amps[-1] == 220
        assert all(b - a <= 1200 * 0.05 + 0.2 for a, b in itertools.pairwise(amps)), amps
        assert reported(p, 1) == 220 and reported(p, 2) == 150


def test_both_peroneals_never_on_and_a_held_swing_is_ended_by_the_device(address: str) -> None:
    with peer(address) as p:
        owned(p)
        stand(p)
        assert set_ch(p, 3, 90, 200) is NackCode.PHASE_RULE, "no peroneal in double stance"
        assert p.cmd("SetPhase", phase=int(Phase.SWING_LEFT)) is NackCode.ACK
        # From the ack on: a status the device sent before it applied the
        # swing still says STANCE (and once passed for the swing's end).
        swing_at = len(p.seen)
        t_swing = p.now_s()
        assert set_ch(p, 1, 0) is NackCode.ACK
        assert set_ch(p, 3, 90, 200) is NackCode.ACK
        assert set_ch(p, 4, 90, 200) is NackCode.PHASE_RULE, "never both peroneals"
        assert p.cmd("SetPhase", phase=int(Phase.SWING_RIGHT)) is NackCode.PHASE_RULE
        # The host holds the swing 3 s; the device ends it at 1.5 s on its own.
        ended = p.wait(
            lambda m: m.name == "DeviceStatus" and m.signals["phase"] == Phase.STANCE,
            3.0,
            swing_at,
        )
        assert int(ended.signals["error_flags"]) & (1 << 5)
        held_s = p.now_s() - t_swing
        assert SWING_MAX_S - 0.1 <= held_s <= SWING_MAX_S + 0.5, held_s
        p.pause(0.2)
        assert reported(p, 3) == 0 and reported(p, 1) >= 60


# ---------------------------------- 2. configuration before arming or standing
def test_no_configuration_no_arm_and_no_standing_without_quadriceps(address: str) -> None:
    with peer(address) as p:
        assert p.open_session() is NackCode.ACK
        p.start_heartbeats()
        code, fld = p.exchange(p.frame("Arm", {"armed": 1}))
        assert (code, fld) == (NackCode.NOT_CONFIGURED, NackField.STORE)
        from tests.safety_configs import unused_config

        assert store(p, unused_config()) is NackCode.ACK
        assert p.cmd("Arm", armed=1) is NackCode.ACK
        code, fld = p.exchange(p.frame("SetPhase", {"phase": int(Phase.STAND_UP)}))
        assert (code, fld) == (NackCode.NOT_CONFIGURED, NackField.ROLE)


def test_link_loss_holds_the_stored_level_whatever_the_host_last_sent(address: str) -> None:
    with peer(address) as p:
        owned(p)
        stand(p)
        p.cmd("SetPhase", phase=int(Phase.SWING_LEFT))
        set_ch(p, 1, 0)
        start = len(p.seen)
        p.stop_heartbeats()  # the host hangs mid-swing
        p.wait(
            lambda m: m.name == "DeviceStatus" and m.signals["state"] == DeviceState.FALLBACK_HOLD,
            1.0,
            start,
        )
        p.pause(0.4)
        assert reported(p, 1) == 160 and reported(p, 2) == 160, "the stored hold, not 0"


# ----------------------------------------------------------------- 3. replay
def test_recorded_frames_replayed_later_never_apply(address: str) -> None:
    with peer(address) as p:
        owned(p)
        zero_quad = p.send(
            p.frame(
                "SetChannel",
                {"channel": 1, "current_ma": 0, "pulse_width_us": 300, "frequency_hz": 20},
            )
        )
        hot = p.send(
            p.frame(
                "SetChannel",
                {"channel": 3, "current_ma": 120, "pulse_width_us": 300, "frequency_hz": 50},
            )
        )
        p.pause(0.1)
        set_ch(p, 3, 0)
        stand(p)
        # The window wrap: more than 128, then exactly 256 commands later.
        for _ in range(300):
            p.send(p.frame("SetSequence", {"channel": 6, "offset_us": 0}))
        p.pause(0.3)
        for frame in (zero_quad, hot):
            # Dropped (stale); at worst (1 in 256) refused as session-less.
            assert p.exchange(frame, 0.2)[0] in (None, NackCode.NOT_OWNER)
        p.pause(0.2)
        assert reported(p, 1) == 150 and reported(p, 3) == 0


def test_a_replayed_connect_or_session_open_opens_nothing(address: str) -> None:
    with peer(address) as p:
        owned(p)
        hello = p.sent[0]
        opened = p.sent[1]
        assert p.cmd("Arm", armed=0) is NackCode.ACK
        assert p.cmd("CloseSession", reason=0) is NackCode.ACK
        p.stop_heartbeats()
        old = p.session
        p.session = None
        start = len(p.seen)
        p.send(hello)  # the device offers a challenge to nobody
        p.wait(lambda m: m.name == "SessionChallenge", 1.0, start)
        code, fld = p.exchange(opened)
        # Refused as sealed for a spent challenge; or, 1 in 256 (the new
        # challenge is random and the old frame's CRC happens to check out
        # under it), refused by its tag, which is the old session key's.
        assert (code, fld) in (
            (NackCode.BAD_SESSION, NackField.CHALLENGE),
            (NackCode.NOT_PAIRED, NackField.PAIRING),
        )
        # The old session's commands are refused: no session is open.
        p.session = old
        # Dropped; at worst (1 in 256 it passes the session-less check) refused.
        assert p.exchange(p.frame("Arm", {"armed": 1}), 0.2)[0] in (None, NackCode.NOT_CONNECTED)
        p.session = None
        code, _ = p.exchange(p.frame("Arm", {"armed": 1}, session=None))
        assert code is NackCode.NOT_CONNECTED


def test_another_sessions_frames_never_apply(address: str) -> None:
    with peer(address) as p:
        owned(p)
        stand(p)
        foreign = Freshness(0x0BADF00D)
        for k in range(5):
            p.send(
                p.frame(
                    "SetChannel",
                    {"channel": 2, "current_ma": 0, "pulse_width_us": 300, "frequency_hz": 20},
                    k,
                    session=foreign,
                )
            )
            p.send(p.frame("Arm", {"armed": 0}, k, session=foreign))
        p.pause(0.3)
        assert reported(p, 2) == 150
        status = p.status()
        assert status.signals["state"] == DeviceState.ARMED
        assert int(status.signals["error_flags"]) & (1 << 6), "seen and flagged"


# ------------------------------------------------------------ 4. sessions
def test_foreign_and_duplicate_heartbeats_do_not_mask_a_loss(address: str) -> None:
    with peer(address) as p:
        owned(p)
        stand(p)
        p.stop_heartbeats()
        last = p.send(p.frame("HostHeartbeat", {"host_time_ms": 0}))
        foreign = Freshness(0x12345678)
        start = len(p.seen)
        t0 = p.now_s()
        while p.now_s() - t0 < 1.0:
            p.send(last)  # a replayer repeating the host's last heartbeat
            p.send(p.frame("HostHeartbeat", {"host_time_ms": 0}, session=foreign))
            p.pause(0.02)
        msg = p.wait(
            lambda m: m.name == "DeviceStatus" and m.signals["state"] == DeviceState.FALLBACK_HOLD,
            0.1,
            start,
        )
        assert not msg.bound, "the session ended with the link"


def test_a_second_host_cannot_take_over_reset_or_co_control_but_can_stop(address: str) -> None:
    with peer(address) as owner, peer(address) as other:
        # The owner's session must outlive any GIL hiccup of this one process
        # (device, two peers, their heartbeat and receive threads): at 250 ms a
        # loaded run lost it, and the second host's Connect got a challenge.
        owned(owner, standard_config(heartbeat_timeout_ms=1000))
        assert other.hello()[1] is NackCode.NOT_OWNER
        assert other.sessionless_cmd("Arm", armed=0) is NackCode.NOT_OWNER
        stop = other.frame("EmergencyStop", {"source": 1}, 0, None)
        assert other.exchange(stop)[0] is NackCode.ACK
        owner.wait(
            lambda m: m.name == "DeviceStatus" and m.signals["state"] == DeviceState.ESTOP, 3.0
        )
        safety = owner.wait(lambda m: m.name == "SafetyStatus", 3.0, len(owner.seen))
        # Another's stop, unless its 8-bit CRC happens to verify bound to the
        # owner's session too (1 in 256 sessions; docs/protocol.md: "a claim").
        assert owner.session is not None
        claimed = intact(*stop, owner.session.session_id, stop[1][1])
        assert safety.signals["estop_by_owner"] == int(claimed), "reported as another's stop"
        assert other.sessionless_cmd("ResetEmergencyStop", confirm=0x5A) is NackCode.NOT_OWNER
        assert owner.status().signals["state"] == DeviceState.ESTOP
        assert owner.cmd("ResetEmergencyStop", confirm=0x5A) is NackCode.ACK


# ------------------------------------------------------------- 5. defaults
def test_phase_and_outputs_after_stop_reset_and_a_new_session(address: str) -> None:
    with peer(address) as p:
        owned(p)
        stand(p)
        assert p.exchange(p.frame("EmergencyStop", {"source": 5}, 0))[0] is NackCode.ACK
        status = p.status()
        assert (status.signals["state"], status.signals["phase"]) == (
            DeviceState.ESTOP,
            Phase.STANDBY,
        )
        assert p.cmd("ResetEmergencyStop", confirm=0x5A) is NackCode.ACK
        status = p.status()
        assert (status.signals["state"], status.signals["phase"]) == (
            DeviceState.DISARMED,
            Phase.STANDBY,
        )
        assert p.cmd("CloseSession", reason=0) is NackCode.ACK
        p.stop_heartbeats()
        p.session = None
        assert p.open_session() is NackCode.ACK
        status = p.status()
        assert (status.signals["state"], status.signals["phase"]) == (
            DeviceState.DISARMED,
            Phase.STANDBY,
        )
        assert reported(p, 1) == 0


# ------------------------------------------------------------ 6. the store
@REAL
def test_the_stored_configuration_survives_a_restart_and_a_corrupt_store_refuses_to_arm(
    tmp_path: Path,
) -> None:
    path = tmp_path / "device-store.bin"
    config = standard_config()
    with device_process("--serial", "pty", "--store", str(path)) as address, peer(address) as p:
        owned(p, config)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.device_main", "--serial", "pty", "--store", str(path)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        address = proc.stdout.readline().split()[1]
        with peer(address) as p:
            safety = p.wait(lambda m: m.name == "SafetyStatus", 2.0)
            assert safety.signals["config_crc"] == config.crc()
            assert safety.signals["config_state"] == ConfigState.VALID
            assert safety.signals["reset_reason"] == ResetReason.POWER_ON
            assert p.status().signals["state"] == DeviceState.DISARMED
    finally:
        os.kill(proc.pid, signal.SIGKILL)  # a power cut, not a shutdown
        proc.wait(timeout=5)
    raw = bytearray(path.read_bytes())
    raw[30] ^= 0x01
    path.write_bytes(bytes(raw))
    with device_process("--serial", "pty", "--store", str(path)) as address, peer(address) as p:
        safety = p.wait(lambda m: m.name == "SafetyStatus", 2.0)
        assert safety.signals["config_state"] == ConfigState.CORRUPT
        assert p.open_session() is NackCode.ACK
        p.start_heartbeats()
        # A store that cannot be read may have held an e-stop latch: the
        # device comes up latched (never guessed away), and the owner resets.
        assert p.status().signals["state"] == DeviceState.ESTOP
        code, fld = p.exchange(p.frame("Arm", {"armed": 1}))
        assert code is NackCode.ESTOP_LATCHED
        code, fld = p.exchange(p.frame("ResetEmergencyStop", {"confirm": 0x5A}))
        assert code is NackCode.ACK
        code, fld = p.exchange(p.frame("Arm", {"armed": 1}))
        assert (code, fld) == (NackCode.NOT_CONFIGURED, NackField.STORE)
        assert int(p.status().signals["error_flags"]) & (1 << 4)


def test_a_watchdog_reset_comes_up_disarmed_and_says_why(address: str) -> None:
    runner = world_at(address).device
    with peer(address) as p:
        owned(p)
        stand(p)
        start = len(p.seen)
        runner.restart(ResetReason.WATCHDOG)
        status = p.wait(lambda m: m.name == "DeviceStatus" and not m.bound, 1.0, start)
        assert (status.signals["state"], status.signals["phase"]) == (
            DeviceState.DISARMED,
            Phase.STANDBY,
        )
        safety = p.wait(lambda m: m.name == "SafetyStatus" and not m.bound, 1.0, start)
        assert safety.signals["reset_reason"] == ResetReason.WATCHDOG
        assert safety.signals["config_state"] == ConfigState.VALID
