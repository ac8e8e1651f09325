"""The virtual stimulator's own rules (protocol 2 and its safety kernel),
driven deterministically with real frames."""

from __future__ import annotations

import itertools
from pathlib import Path

from hal.protocol import (
    PROTOCOL_VERSION,
    ConfigState,
    DeviceState,
    ErrorFlag,
    NackCode,
    NackField,
    Phase,
    ResetReason,
    Role,
)
from hal.sequence import Verdict
from sim.firmware import Firmware, Tx
from sim.nv_store import FileStore, MemoryStore
from tests.firmware_driver import Driver
from tests.safety_configs import standard_config, unused_config, with_channel


def pulses(out: list[Tx], channel: int) -> list[dict[str, float]]:
    return [
        dict(t.signals) for t in out if t.name == "PulseSync" and t.signals["channel"] == channel
    ]


# ------------------------------------------------------------------ power-on
def test_power_on_defaults() -> None:
    d = Driver()
    fw = d.fw
    assert (fw.state, fw.phase, fw.session, fw.config_state) == (
        DeviceState.DISARMED,
        Phase.STANDBY,
        None,
        ConfigState.NONE,
    )
    assert all(ch.output_ma == 0 and ch.target_ma == 0 for ch in fw.channels.values())
    assert fw.reset_reason is ResetReason.POWER_ON
    status = [t for t in d.advance(1000) if t.name == "SafetyStatus"]
    assert status and status[0].signals["config_state"] == ConfigState.NONE


def test_commands_need_a_session() -> None:
    d = Driver()
    assert d.cmd("SetCeiling", channel=1, ceiling_ma=100) is NackCode.NOT_CONNECTED


def test_arm_needs_a_stored_configuration() -> None:
    d = Driver()
    d.open_session()
    assert d.cmd("Arm", armed=1) is NackCode.NOT_CONFIGURED
    assert d.last_field is NackField.STORE
    assert d.store(standard_config()) is NackCode.ACK
    assert d.cmd("Arm", armed=1) is NackCode.ACK


def test_standing_needs_both_quadriceps_configured() -> None:
    d = Driver()
    d.connect_and_arm(unused_config())
    assert d.phase(Phase.STAND_UP) is NackCode.NOT_CONFIGURED
    assert d.last_field is NackField.ROLE


# --------------------------------------------------------------- sessions
def test_wrong_protocol_version_is_refused_in_a_frame_a_v1_peer_reads() -> None:
    d = Driver()
    out = d.send(d.frame("Connect", {"host_nonce": 1, "protocol_version": 1}, 9, None))
    assert d.code(out) is NackCode.BAD_VALUE and d.last_field is NackField.PROTOCOL_VERSION
    # Sealed exactly as protocol 1 sealed every message: no session extension.
    assert d.catalog.decode(*out[0].frame).signals["acked_seq"] == 9
    assert d.fw.session is None


def test_duplicate_command_is_reacked_not_reapplied() -> None:
    d = Driver()
    d.connect_and_arm()
    frame = d.frame(
        "SetChannel", {"channel": 3, "current_ma": 50, "pulse_width_us": 200, "frequency_hz": 20}
    )
    first = d.send(frame)
    applied = d.fw.counts["commands_applied"]
    again = d.send(frame)
    assert [t.frame for t in again] == [t.frame for t in first], "the identical ack frame"
    assert d.fw.counts["commands_applied"] == applied
    assert d.fw.counts["duplicates"] == 1


def test_stale_reordered_and_forged_commands_are_dropped_without_ack() -> None:
    d = Driver()
    d.connect_and_arm()
    d.set(3, 50, 200)
    last = d.session.last_rx("x") if d.session else None
    assert last is None
    current = d.fw.session.freshness.last_rx("commands") if d.fw.session else None
    assert current is not None
    old = d.frame(
        "SetChannel",
        {"channel": 3, "current_ma": 99, "pulse_width_us": 200, "frequency_hz": 20},
        current - 3,
    )
    assert d.send(old) == []
    assert d.fw.channels[3].target_ma == 50
    # Same number as the last command, other content: not a retry.
    forged = d.frame(
        "SetChannel",
        {"channel": 3, "current_ma": 98, "pulse_width_us": 200, "frequency_hz": 20},
        current,
    )
    assert d.send(forged) == []
    assert d.fw.channels[3].target_ma == 50


def test_a_frame_from_256_commands_ago_is_stale_not_new() -> None:
    """Protocol 1's 8-bit window let a frame 129-255 commands old count as
    new; the implicit high bits make it fail its check."""
    d = Driver()
    d.connect_and_arm()
    recorded = d.frame("SetSequence", {"channel": 1, "offset_us": 4321})
    assert d.code(d.send(recorded)) is NackCode.ACK
    for _ in range(130):
        assert d.cmd("SetSequence", channel=1, offset_us=0) is NackCode.ACK
    assert d.send(recorded) == []
    for _ in range(126):
        d.cmd("SetSequence", channel=1, offset_us=0)
    # Exactly 256 commands later: its low byte is "next" again, its high bits are not.
    assert d.send(recorded) == []
    assert d.fw.channels[1].offset_us == 0
    assert d.fw.counts["foreign_frames"] >= 1


def test_replayed_connect_and_session_open_open_nothing() -> None:
    d = Driver()
    d.open_session(nonce=5)
    session = d.session
    assert session is not None and session.session_id is not None
    hello = d.frame("Connect", {"host_nonce": 5, "protocol_version": PROTOCOL_VERSION}, 0, None)
    opened = d.frame("SessionOpen", {"host_nonce_hi": 0x0123456789AB}, 0, session)
    d.cmd("CloseSession", reason=0)
    assert d.fw.session is None
    # The recorded SessionOpen is bound to a challenge used once already.
    assert d.code(d.send(opened)) is NackCode.BAD_SESSION
    # A replayed hello only makes the device offer a new challenge to nobody.
    assert [t.name for t in d.send(hello)] == ["SessionChallenge"]
    assert d.code(d.send(opened)) is NackCode.BAD_SESSION
    assert d.fw.session is None


def test_challenge_expires() -> None:
    d = Driver()
    out = d.send(
        d.frame("Connect", {"host_nonce": 1, "protocol_version": PROTOCOL_VERSION}, 0, None)
    )
    challenge = int(out[0].signals["challenge"])
    d.advance(1_100_000)
    from hal.e2e import Freshness

    frame = d.frame("SessionOpen", {"host_nonce_hi": 0}, 0, Freshness(challenge))
    assert d.code(d.send(frame)) is NackCode.BAD_SESSION


def test_a_second_host_cannot_connect_command_or_reset_but_can_stop() -> None:
    d = Driver()
    d.connect_and_arm()
    other = Driver()
    other.fw = d.fw
    other.now_us = d.now_us
    out = other.send(
        other.frame("Connect", {"host_nonce": 2, "protocol_version": PROTOCOL_VERSION}, 0, None)
    )
    assert other.code(out) is NackCode.NOT_OWNER
    assert (
        other.code(other.send(other.frame("Arm", {"armed": 0}, session=None))) is NackCode.NOT_OWNER
    )
    out = other.send(other.frame("EmergencyStop", {"source": 1}, 0, None))
    assert other.code(out) is NackCode.ACK
    assert d.fw.state is DeviceState.ESTOP and not d.fw.estop_by_owner
    reset = other.frame("ResetEmergencyStop", {"confirm": 0x5A}, session=None)
    assert other.code(other.send(reset)) is NackCode.NOT_OWNER
    assert d.fw.state is DeviceState.ESTOP
    assert d.cmd("ResetEmergencyStop", confirm=0x5A) is NackCode.ACK


def test_owner_estop_is_reported_as_the_owners() -> None:
    d = Driver()
    d.connect_and_arm()
    assert d.code(d.send(d.frame("EmergencyStop", {"source": 2}, 7))) is NackCode.ACK
    assert d.fw.estop_by_owner
    status = [t for t in d.advance(200_000) if t.name == "SafetyStatus"]
    assert status[-1].signals["estop_by_owner"] == 1


def test_emergency_stop_acts_whatever_its_counter() -> None:
    d = Driver()
    d.connect_and_arm()
    d.set(3, 50, 200)
    out = d.send(d.frame("EmergencyStop", {"source": 2}, 200))
    assert d.code(out) is NackCode.ACK
    assert d.fw.state is DeviceState.ESTOP and d.fw.phase is Phase.STANDBY
    assert all(ch.output_ma == 0 for ch in d.fw.channels.values())
    assert d.code(d.send(d.frame("EmergencyStop", {"source": 2}, 200))) is NackCode.ACK


def test_foreign_and_duplicate_heartbeats_never_count() -> None:
    d = Driver()
    d.connect_and_arm()
    hb = d.frame("HostHeartbeat", {"host_time_ms": 0})
    d.send(hb)
    from hal.e2e import Freshness

    foreign = Freshness(0x1234)
    for _ in range(20):
        d.now_us += 20_000
        d.send(hb)  # the same frame again and again
        d.send(d.frame("HostHeartbeat", {"host_time_ms": 1}, session=foreign))
        d.fw.tick(d.now_us)
    assert d.fw.session is None, "the session ended: nobody proved to be alive"
    assert d.fw.counts["heartbeat_duplicates"] >= 10
    assert any(e.event == "host_link_lost" for e in d.fw.log)
    assert d.cmd("Arm", armed=1) in (NackCode.NOT_CONNECTED, None)


def test_unknown_command_ids_are_answered_unsupported() -> None:
    d = Driver()
    d.open_session()
    assert d.session is not None
    out = d.send(d.raw(0x106, bytes(8)))  # protocol 1's SetSafetyTiming
    assert d.code(out) is NackCode.UNSUPPORTED
    assert d.send((0x17F, bytes(8))) == []  # not sealed for the session: dropped
    assert d.fw.counts["unknown_ids"] == 1


def test_close_session_while_standing_is_a_link_loss() -> None:
    d = Driver()
    d.connect_and_arm()
    d.stand()
    assert d.cmd("CloseSession", reason=0) is NackCode.ACK
    assert d.fw.session is None and d.fw.state is DeviceState.FALLBACK_HOLD


# ------------------------------------------------------------ the kernel
def test_standing_quadriceps_never_below_the_stance_minimum() -> None:
    d = Driver()
    d.connect_and_arm()
    d.stand()
    assert d.set(1, 0) is NackCode.STANCE_MIN and d.last_channel == 1
    assert d.set(2, 59) is NackCode.STANCE_MIN
    assert d.set(1, 60) is NackCode.ACK
    assert d.phase(Phase.SWING_LEFT) is NackCode.ACK
    assert d.set(1, 0) is NackCode.ACK, "the swing leg's quadriceps may go off"
    assert d.set(2, 0) is NackCode.STANCE_MIN, "the standing leg's may not"


def test_peroneal_only_in_its_own_swing_so_never_two_swings() -> None:
    d = Driver()
    d.connect_and_arm()
    d.stand()
    assert d.set(3, 90, 200) is NackCode.PHASE_RULE
    assert d.phase(Phase.SWING_LEFT) is NackCode.ACK
    assert d.set(3, 90, 200) is NackCode.ACK
    assert d.set(4, 90, 200) is NackCode.PHASE_RULE
    assert d.phase(Phase.SWING_RIGHT) is NackCode.PHASE_RULE, "no swing out of a swing"
    assert d.phase(Phase.STANCE) is NackCode.ACK
    assert d.fw.channels[3].target_ma == 0, "ending a swing turns its peroneal off"


def test_the_device_ends_a_swing_itself_after_its_maximum() -> None:
    d = Driver()
    d.connect_and_arm()
    d.stand()
    d.phase(Phase.SWING_LEFT)
    d.set(1, 0)
    d.set(3, 90, 200)
    out = d.advance(1_499_000)
    assert d.fw.phase is Phase.SWING_LEFT
    out = d.advance(2000)
    assert d.fw.phase is Phase.STANCE
    assert d.fw.channels[3].target_ma == 0
    assert d.fw.channels[1].target_ma == 160, "quadriceps back at its level before the swing"
    assert d.fw.error_flags() & ErrorFlag.SWING_ENDED_BY_DEVICE
    status = [t for t in out if t.name == "DeviceStatus"]
    assert status and status[-1].signals["phase"] == Phase.STANCE, "reported at once"
    d.advance(100_000)
    assert not pulses(d.advance(500_000), 3), "no peroneal pulse once the swing is over"


def test_a_jump_is_slewed_within_the_stored_rise_rate() -> None:
    d = Driver()
    d.connect_and_arm(with_channel(standard_config(), 3, ceiling_ma=400.0, max_charge_uc=120.0))
    assert d.set(3, 400, 200) is NackCode.ACK
    out = d.advance(400_000)
    amps = [p["current_ma"] for p in pulses(out, 3)]
    assert amps[0] <= 1200 * 0.05 + 0.1
    assert all(b - a <= 1200 * 0.05 + 0.2 for a, b in itertools.pairwise(amps))
    assert amps[-1] == 400


def test_standing_channels_fall_no_faster_than_the_minimum_sit_down() -> None:
    d = Driver()
    d.connect_and_arm()
    d.stand()
    assert d.phase(Phase.SIT_DOWN) is NackCode.ACK
    for ch in (1, 2, 5, 6):
        assert d.set(ch, 0) is NackCode.ACK
    d.advance(1_000_000)
    # hold 160 mA over min_sit_down 2 s: 80 mA/s, so ~80 mA left after 1 s.
    assert 78 <= d.output(1) <= 82
    # "Seated" is accepted, but the device finishes the sit-down first.
    assert d.phase(Phase.STANDBY) is NackCode.ACK
    assert d.fw.phase is Phase.SIT_DOWN
    d.advance(500_000)
    assert 38 <= d.output(1) <= 42 and d.fw.phase is Phase.SIT_DOWN
    d.advance(600_000)
    assert d.output(1) == 0 and d.fw.phase is Phase.STANDBY


def test_sitting_is_refused_until_every_standing_channel_is_asked_for_zero() -> None:
    d = Driver()
    d.connect_and_arm()
    d.stand()
    assert d.phase(Phase.STANDBY) is NackCode.PHASE_RULE, "no drop from stance to seated"
    d.phase(Phase.SIT_DOWN)
    assert d.phase(Phase.STANDBY) is NackCode.PHASE_RULE and d.last_field is NackField.CURRENT
    assert d.cmd("Arm", armed=0) is NackCode.PHASE_RULE, "disarming drops a standing patient"


def test_entering_stance_brings_the_quadriceps_to_their_minimum() -> None:
    d = Driver()
    d.connect_and_arm()
    d.phase(Phase.STAND_UP)
    d.set(1, 20)
    assert d.phase(Phase.STANCE) is NackCode.ACK
    assert d.fw.channels[1].target_ma == 60
    assert d.fw.channels[2].target_ma == 60


def test_dose_caps() -> None:
    d = Driver()
    d.connect_and_arm(with_channel(standard_config(), 3, max_rms_ma=10.0))
    # 120 mA at 200 µs 20 Hz: 7.6 mA r.m.s. (fine); at 300 µs 50 Hz: 14.7 mA.
    assert d.set(3, 0, 300, 50) is NackCode.ACK
    d.phase(Phase.STANDBY)
    assert d.set(3, 120, 200, 20) is NackCode.ACK
    assert d.set(3, 120, 300, 50) is NackCode.DOSE_LIMIT and d.last_field is NackField.RMS
    # Charge cap 36 µC (ceiling x 300 µs) on channel 3: 120 mA x 300 µs = 36 µC is fine.
    d2 = Driver()
    d2.connect_and_arm(with_channel(standard_config(), 3, max_charge_uc=20.0))
    assert d2.set(3, 100, 300) is NackCode.DOSE_LIMIT and d2.last_field is NackField.CHARGE
    assert d2.set(3, 100, 200) is NackCode.ACK


def test_ceilings_rise_only_while_disarmed_and_never_below_the_stance_minimum() -> None:
    d = Driver()
    d.connect_and_arm()
    assert d.cmd("SetCeiling", channel=1, ceiling_ma=400) is NackCode.BAD_STATE
    assert d.last_field is NackField.CEILING
    d.stand()
    assert d.cmd("SetCeiling", channel=1, ceiling_ma=0) is NackCode.STANCE_MIN
    # Standing, a ceiling under the present output would cut it at once,
    # past every stored rate: the demand comes down first (issue 25).
    assert d.cmd("SetCeiling", channel=1, ceiling_ma=120) is NackCode.PHASE_RULE
    assert d.last_field is NackField.CEILING
    assert d.set(1, 120) is NackCode.ACK
    d.advance(1_000_000)
    assert d.cmd("SetCeiling", channel=1, ceiling_ma=120) is NackCode.ACK
    stored = d.fw.config.channel(1) if d.fw.config is not None else None
    assert stored is not None and stored.hold_ma == 120, "the hold level follows it down"
    # Seated, a lowered ceiling pulls the demand and the output down at once.
    d2 = Driver()
    d2.connect_and_arm()
    assert d2.set(1, 100) is NackCode.ACK
    d2.advance(200_000)
    assert d2.cmd("SetCeiling", channel=1, ceiling_ma=70) is NackCode.ACK
    assert d2.fw.channels[1].target_ma == 70 and d2.fw.channels[1].output_ma == 70


def test_phase_order() -> None:
    d = Driver()
    d.connect_and_arm()
    assert d.phase(Phase.STANCE) is NackCode.PHASE_RULE
    assert d.phase(Phase.SWING_LEFT) is NackCode.PHASE_RULE
    assert d.phase(Phase.STAND_UP) is NackCode.ACK
    assert d.phase(Phase.SWING_RIGHT) is NackCode.PHASE_RULE
    assert d.cmd("SetPhase", phase=9) is NackCode.BAD_VALUE


def test_configuration_changes_only_while_disarmed() -> None:
    d = Driver()
    d.connect_and_arm()
    assert d.store(standard_config()) is NackCode.BAD_STATE
    assert d.last_field is NackField.REGION


# -------------------------------------------------------------- fallback
def stand_and_swing_left(d: Driver) -> None:
    d.connect_and_arm()
    d.stand(quads_ma=140)
    d.set(2, 150)
    d.advance(100_000)
    d.phase(Phase.SWING_LEFT)
    d.set(1, 0)
    d.set(3, 90, 200)
    d.advance(100_000)


def test_link_loss_mid_swing_ends_swing_holds_then_ramps_down() -> None:
    d = Driver()
    stand_and_swing_left(d)
    assert d.fw.session is not None
    t_last_hb = d.fw.session.last_heartbeat_us
    d.advance(260_000, heartbeat_every_us=None)
    assert d.fw.state is DeviceState.FALLBACK_HOLD and d.fw.phase is Phase.STANCE
    lost_at = next(e.t_us for e in d.fw.log if e.event == "host_link_lost")
    assert 250_000 < lost_at - t_last_hb <= 251_000
    d.advance(300_000, heartbeat_every_us=None)
    # The stored hold level (160 mA) for both, whatever the host last sent.
    assert d.output(1) == 160 and d.output(3) == 0
    assert 150 <= d.output(2) <= 160
    d.advance(1_800_000, heartbeat_every_us=None)
    assert d.fw.state is DeviceState.FALLBACK_RAMP and d.fw.phase is Phase.SIT_DOWN
    out = d.advance(1_500_000, heartbeat_every_us=None)
    mid = pulses(out, 1)[-1]["current_ma"]
    assert 70 < mid < 90
    d.advance(1_600_000, heartbeat_every_us=None)
    assert d.fw.state is DeviceState.DISARMED and d.fw.phase is Phase.STANDBY
    assert all(ch.output_ma == 0 for ch in d.fw.channels.values())


def test_a_new_session_takes_over_the_fallback_without_a_jump() -> None:
    d = Driver()
    stand_and_swing_left(d)
    d.advance(2_800_000, heartbeat_every_us=None)  # into the ramp
    level = d.output(1)
    assert 0 < level < 160
    assert d.cmd("Arm", armed=1) is None, "the old session is gone: its frames are dropped"
    d.open_session(nonce=77)
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    assert d.fw.state is DeviceState.ARMED and d.fw.phase is Phase.SIT_DOWN
    assert abs(d.fw.channels[1].target_ma - level) < 1.0


def test_commands_during_fallback_are_refused_until_takeover() -> None:
    d = Driver()
    stand_and_swing_left(d)
    d.advance(300_000, heartbeat_every_us=None)
    d.open_session(nonce=3)
    assert d.set(2, 100) is NackCode.BAD_STATE
    assert d.cmd("Arm", armed=0) is NackCode.BAD_STATE, "nobody ends a fallback by disarming"


def test_link_loss_seated_switches_off_at_once() -> None:
    d = Driver()
    d.connect_and_arm()
    d.set(3, 50, 200)
    d.advance(300_000, heartbeat_every_us=None)
    assert d.fw.state is DeviceState.DISARMED and d.output(3) == 0


# ------------------------------------------------------------- the store
def test_the_configuration_survives_a_restart(tmp_path: Path) -> None:
    path = tmp_path / "store.bin"
    d = Driver(store=FileStore(path))
    d.connect_and_arm()
    crc = d.fw.config.crc() if d.fw.config else 0
    again = Firmware(d.fw.profile, FileStore(path), ResetReason.WATCHDOG)
    assert again.config_state is ConfigState.VALID and again.config is not None
    assert again.config.crc() == crc
    assert (again.state, again.phase, again.session) == (DeviceState.DISARMED, Phase.STANDBY, None)
    assert again.reset_reason is ResetReason.WATCHDOG


def test_a_corrupt_store_refuses_to_arm_and_says_why(tmp_path: Path) -> None:
    path = tmp_path / "store.bin"
    d = Driver(store=FileStore(path))
    d.connect_and_arm()
    raw = bytearray(path.read_bytes())
    raw[20] ^= 0x04
    path.write_bytes(bytes(raw))
    d2 = Driver(store=FileStore(path))
    assert d2.fw.config_state is ConfigState.CORRUPT and "CRC" in d2.fw.config_why
    d2.open_session()
    # It may have held an e-stop latch: latched until the owner resets it.
    assert d2.cmd("Arm", armed=1) is NackCode.ESTOP_LATCHED
    assert d2.cmd("ResetEmergencyStop", confirm=0x5A) is NackCode.ACK
    assert d2.cmd("Arm", armed=1) is NackCode.NOT_CONFIGURED
    assert d2.fw.error_flags() & ErrorFlag.NOT_CONFIGURED


def test_bad_images_are_refused_and_the_old_one_kept() -> None:
    d = Driver()
    d.open_session()
    assert d.store(standard_config()) is NackCode.ACK
    assert d.fw.config is not None
    old = d.fw.config.crc()
    bad_hold = with_channel(standard_config(), 1, hold_ma=30.0)
    assert d.store(bad_hold) is NackCode.STORE_ERROR
    assert (d.last_field, d.last_channel) == (NackField.HOLD_CURRENT, 1)
    assert d.store(standard_config(min_sit_down_ms=5000)) is NackCode.STORE_ERROR
    assert d.last_field is NackField.RAMP_DOWN
    # Half sent: commit before the last chunk.
    image = standard_config(grace_ms=100).to_bytes()
    d.cmd("StoreBegin", region=0, length_bytes=len(image))
    d.cmd("StoreWrite", region=0, chunk=0, data=int.from_bytes(image[:4], "little"))
    assert d.cmd("StoreCommit", region=0, image_crc=0) is NackCode.STORE_ERROR
    assert d.last_field is NackField.IMAGE_INCOMPLETE
    assert d.cmd("StoreBegin", region=0, length_bytes=4096) is NackCode.STORE_ERROR
    # Regions 1-8 are program slots (tests/test_program_slots.py); 9-15 are none.
    assert d.cmd("StoreBegin", region=9, length_bytes=8) is NackCode.STORE_ERROR
    assert d.fw.config.crc() == old


def test_a_watchdog_reset_comes_up_disarmed_with_the_stored_configuration() -> None:
    store = MemoryStore()
    d = Driver(store=store)
    d.connect_and_arm()
    d.stand()
    fw = Firmware(d.fw.profile, store, ResetReason.WATCHDOG)
    assert fw.config_state is ConfigState.VALID
    assert (fw.state, fw.phase) == (DeviceState.DISARMED, Phase.STANDBY)
    status = [t for t in fw.tick(0) if t.name == "SafetyStatus"]
    assert status[0].signals["reset_reason"] == ResetReason.WATCHDOG


# ------------------------------------------------------------- pulses
def test_pulses_follow_frequency_and_programmed_sequence() -> None:
    d = Driver()
    d.connect_and_arm()
    d.cmd("SetSequence", channel=3, offset_us=0)
    d.cmd("SetSequence", channel=4, offset_us=5000)
    d.set(3, 100, 200, 25)
    d.set(4, 100, 200, 25)
    out = d.advance(1_000_000)
    t1 = [p["device_time_us"] for p in pulses(out, 3)]
    t2 = [p["device_time_us"] for p in pulses(out, 4)]
    assert len(t1) in (24, 25, 26)
    assert {b - a for a, b in itertools.pairwise(t1)} == {40_000}
    assert {(b - a) % 40_000 for a, b in zip(t1, t2, strict=False)} == {5000}


def test_frequency_change_keeps_the_train_continuous() -> None:
    d = Driver()
    d.connect_and_arm()
    d.set(3, 100, 200, 20)
    first = pulses(d.advance(200_000), 3)
    d.set(3, 100, 200, 50)
    second = pulses(d.advance(200_000), 3)
    gap = second[0]["device_time_us"] - first[-1]["device_time_us"]
    assert gap == 20_000


def test_battery_drains_with_delivered_current() -> None:
    """The electronics draw whatever the outputs do; delivered pulses add to it
    (sim/battery.py; the run-time figures are in tests/test_battery.py)."""
    idle, busy = Driver(), Driver()
    idle.connect_and_arm()
    busy.connect_and_arm()
    busy.set(3, 100, 200)
    idle.advance(2_000_000)
    busy.advance(2_000_000)
    assert idle.fw.battery_pct < 100.0
    assert busy.fw.battery_pct < idle.fw.battery_pct


def test_firmware_profile_narrowing_is_enforced() -> None:
    from hal.profile import HardwareProfile

    profile = HardwareProfile.model_validate(
        {
            "schema_version": 1,
            "kind": "hardware_profile",
            "name": "narrow",
            "ranges": {"current": {"max_ma": 150}},
        }
    )
    d = Driver(profile=profile)
    d.open_session()
    assert d.store(standard_config()) is NackCode.STORE_ERROR
    assert d.last_field is NackField.CEILING


def test_verdicts_rebuild_the_high_bits() -> None:
    from hal.e2e import rebuild

    assert rebuild(None, 5) == (Verdict.NEW, 5)
    assert rebuild(300, 300 & 0xFF) == (Verdict.DUPLICATE, 300)
    assert rebuild(300, (300 + 100) & 0xFF) == (Verdict.NEW, 400)
    assert rebuild(300, (300 - 100) & 0xFF) == (Verdict.STALE, 200)
    assert rebuild(255, 0) == (Verdict.NEW, 256)
    assert Role.QUAD_L.is_standing and not Role.PERONEAL_L.is_standing
