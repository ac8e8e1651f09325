"""The virtual stimulator's own rules, driven deterministically."""

from __future__ import annotations

import itertools

from hal.protocol import DeviceState, NackCode, Phase, Role
from sim.firmware import Firmware
from tests.firmware_driver import Driver


def pulses(out: list, channel: int) -> list[dict]:  # type: ignore[type-arg]
    return [s for n, s in out if n == "PulseSync" and s["channel"] == channel]


def test_output_starts_at_zero_and_commands_need_a_session() -> None:
    d = Driver()
    assert all(ch.current_ma == 0 for ch in d.fw.channels.values())
    assert d.cmd("SetCeiling", channel=1, ceiling_ma=100) is NackCode.NOT_CONNECTED
    assert d.fw.channels[1].ceiling_ma == 0


def test_arming_needs_a_live_heartbeat() -> None:
    d = Driver()
    d.cmd("Connect", session_nonce=1, protocol_version=1)
    assert d.cmd("Arm", armed=1) is NackCode.BAD_STATE
    d.heartbeat()
    assert d.cmd("Arm", armed=1) is NackCode.ACK


def test_wrong_protocol_version_is_refused() -> None:
    d = Driver()
    assert d.cmd("Connect", session_nonce=1, protocol_version=2) is NackCode.BAD_VALUE
    assert not d.fw.connected


def test_duplicate_command_is_reacked_not_reapplied() -> None:
    d = Driver()
    d.connect_and_arm({1: 200})
    msg = d.decoded("SetChannel", 77, channel=1, current_ma=50, pulse_width_us=300, frequency_hz=20)
    first = d.raw(msg)
    applied = d.fw.counts["commands_applied"]
    again = d.raw(msg)
    assert again == first
    assert d.fw.counts["commands_applied"] == applied
    assert d.fw.counts["duplicates"] == 1


def test_stale_and_reordered_commands_are_dropped_without_ack() -> None:
    d = Driver()
    d.connect_and_arm({1: 200})
    d.cmd("SetChannel", channel=1, current_ma=50, pulse_width_us=300, frequency_hz=20)
    old = d.decoded(
        "SetChannel",
        (d.seq - 3) & 0xFF,
        channel=1,
        current_ma=180,
        pulse_width_us=300,
        frequency_hz=20,
    )
    assert d.raw(old) == []
    assert d.fw.channels[1].current_ma == 50
    assert d.fw.counts["stale"] == 1
    # Same sequence number as the last command but other content: not a retry.
    forged = d.decoded(
        "SetChannel", d.seq, channel=1, current_ma=190, pulse_width_us=300, frequency_hz=20
    )
    assert d.raw(forged) == []
    assert d.fw.channels[1].current_ma == 50


def test_emergency_stop_acts_even_with_a_stale_counter() -> None:
    d = Driver()
    d.connect_and_arm({1: 200})
    d.cmd("SetChannel", channel=1, current_ma=50, pulse_width_us=300, frequency_hz=20)
    out = d.raw(d.decoded("EmergencyStop", (d.seq - 10) & 0xFF, source=2))
    assert out and out[0][1]["code"] == NackCode.ACK
    assert d.fw.state is DeviceState.ESTOP
    assert d.fw.channels[1].current_ma == 0


def test_lowering_a_ceiling_pulls_the_output_down() -> None:
    d = Driver()
    d.connect_and_arm({1: 200})
    d.cmd("SetChannel", channel=1, current_ma=150, pulse_width_us=300, frequency_hz=20)
    d.cmd("SetCeiling", channel=1, ceiling_ma=90)
    assert d.fw.channels[1].current_ma == 90


def test_pulses_follow_frequency_and_programmed_sequence() -> None:
    d = Driver()
    d.connect_and_arm({1: 200, 2: 200})
    d.cmd("SetSequence", channel=1, offset_us=0)
    d.cmd("SetSequence", channel=2, offset_us=5000)
    d.cmd("SetChannel", channel=1, current_ma=100, pulse_width_us=300, frequency_hz=25)
    d.cmd("SetChannel", channel=2, current_ma=100, pulse_width_us=300, frequency_hz=25)
    out = d.advance(1_000_000)
    t1 = [p["device_time_us"] for p in pulses(out, 1)]
    t2 = [p["device_time_us"] for p in pulses(out, 2)]
    assert len(t1) in (24, 25, 26)
    assert {b - a for a, b in itertools.pairwise(t1)} == {40_000}
    assert {(b - a) % 40_000 for a, b in zip(t1, t2, strict=False)} == {5000}


def test_frequency_change_keeps_the_train_continuous() -> None:
    d = Driver()
    d.connect_and_arm({1: 200})
    d.cmd("SetChannel", channel=1, current_ma=100, pulse_width_us=300, frequency_hz=20)
    first = pulses(d.advance(200_000), 1)
    d.cmd("SetChannel", channel=1, current_ma=100, pulse_width_us=300, frequency_hz=50)
    second = pulses(d.advance(200_000), 1)
    gap = second[0]["device_time_us"] - first[-1]["device_time_us"]
    assert gap == 20_000


def stand_and_swing_left(d: Driver) -> None:
    d.connect_and_arm({1: 200, 2: 200, 3: 120})
    d.cmd("SetFallback", channel=1, role=int(Role.QUAD_L), hold_current_ma=0)
    d.cmd("SetFallback", channel=2, role=int(Role.QUAD_R), hold_current_ma=0)
    d.cmd("SetFallback", channel=3, role=int(Role.PERONEAL_L), hold_current_ma=0)
    d.cmd("SetSafetyTiming", heartbeat_timeout_ms=250, grace_ms=2000, ramp_down_ms=3000)
    d.cmd("SetPhase", phase=int(Phase.STANCE))
    d.cmd("SetChannel", channel=1, current_ma=140, pulse_width_us=300, frequency_hz=20)
    d.cmd("SetChannel", channel=2, current_ma=150, pulse_width_us=300, frequency_hz=20)
    d.advance(100_000)
    d.cmd("SetPhase", phase=int(Phase.SWING_LEFT))
    d.cmd("SetChannel", channel=1, current_ma=0, pulse_width_us=300, frequency_hz=20)
    d.cmd("SetChannel", channel=3, current_ma=90, pulse_width_us=200, frequency_hz=20)


def test_link_loss_mid_swing_ends_swing_holds_then_ramps_down() -> None:
    d = Driver()
    stand_and_swing_left(d)
    t_last_hb = d.fw.last_heartbeat_us
    assert t_last_hb is not None
    out = d.advance(260_000, heartbeat_every_us=None)
    assert d.fw.state is DeviceState.FALLBACK_HOLD
    # Without a configured hold level the quadriceps go back to their stance current.
    assert d.fw.output_ma(d.fw.channels[1], d.now_us) == 140
    assert d.fw.output_ma(d.fw.channels[2], d.now_us) == 150
    assert d.fw.output_ma(d.fw.channels[3], d.now_us) == 0
    lost_at = next(e.t_us for e in d.fw.log if e.event == "host_link_lost")
    assert 250_000 < lost_at - t_last_hb <= 251_000
    out = d.advance(2_000_000, heartbeat_every_us=None)
    assert d.fw.state is DeviceState.FALLBACK_RAMP
    out = d.advance(1_500_000, heartbeat_every_us=None)
    mid = pulses(out, 1)[-1]["current_ma"]
    assert 50 < mid < 90
    out = d.advance(1_600_000, heartbeat_every_us=None)
    assert d.fw.state is DeviceState.DISARMED
    assert all(d.fw.output_ma(ch, d.now_us) == 0 for ch in d.fw.channels.values())


def test_arm_during_fallback_takes_over_without_a_jump() -> None:
    d = Driver()
    stand_and_swing_left(d)
    d.advance(2_800_000, heartbeat_every_us=None)  # into the ramp
    level = d.fw.output_ma(d.fw.channels[1], d.now_us)
    assert 0 < level < 140
    d.heartbeat()
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    assert d.fw.state is DeviceState.ARMED
    assert abs(d.fw.channels[1].current_ma - level) < 1.0


def test_commands_during_fallback_are_refused_until_takeover() -> None:
    d = Driver()
    stand_and_swing_left(d)
    d.advance(300_000, heartbeat_every_us=None)
    assert (
        d.cmd("SetChannel", channel=2, current_ma=10, pulse_width_us=300, frequency_hz=20)
        is NackCode.BAD_STATE
    )


def test_new_session_while_armed_counts_as_losing_the_old_one() -> None:
    d = Driver()
    stand_and_swing_left(d)
    assert d.cmd("Connect", session_nonce=999, protocol_version=1) is NackCode.ACK
    assert d.fw.state is DeviceState.FALLBACK_HOLD


def test_battery_drains_with_delivered_current() -> None:
    idle, busy = Driver(), Driver()
    idle.connect_and_arm({1: 200})
    busy.connect_and_arm({1: 200})
    busy.cmd("SetChannel", channel=1, current_ma=200, pulse_width_us=300, frequency_hz=20)
    idle.advance(2_000_000)
    busy.advance(2_000_000)
    assert idle.fw.battery_pct == 100.0
    assert busy.fw.battery_pct < 100.0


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
    d = Driver()
    d.fw = Firmware(profile)
    d.cmd("Connect", session_nonce=1, protocol_version=1)
    assert d.cmd("SetCeiling", channel=1, ceiling_ma=200) is NackCode.OUT_OF_RANGE


def test_connect_is_accepted_whatever_its_sequence_number() -> None:
    d = Driver()
    d.connect_and_arm({1: 100})
    d.cmd("Arm", armed=0)
    last_seq = d.seq
    # A new host whose first number collides with the old session's last one.
    out = d.raw(d.decoded("Connect", last_seq, session_nonce=4242, protocol_version=1))
    assert out and out[0][1]["code"] == NackCode.ACK
    assert d.fw.session_nonce == 4242
