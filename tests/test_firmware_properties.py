"""Property-based: whatever a host (or a corrupted link) sends, in any order,
the device never delivers more than a ceiling, never outside the hardware
range, never while disarmed or latched."""

from __future__ import annotations

from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from hal.protocol import DeviceState
from tests.firmware_driver import Driver

channels = st.integers(0, 7)
currents = st.integers(0, 4095).map(lambda raw: raw / 10)
widths = st.integers(0, 511)
freqs = st.integers(0, 1023).map(lambda raw: raw / 10)


class FirmwareMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.d = Driver()
        self.d.cmd("Connect", session_nonce=1, protocol_version=1)
        self.d.heartbeat()

    @rule(ch=channels, current=currents, pw=widths, f=freqs)
    def set_channel(self, ch: int, current: float, pw: int, f: float) -> None:
        self.d.cmd("SetChannel", channel=ch, current_ma=current, pulse_width_us=pw, frequency_hz=f)

    @rule(ch=channels, ceiling=currents)
    def set_ceiling(self, ch: int, ceiling: float) -> None:
        self.d.cmd("SetCeiling", channel=ch, ceiling_ma=ceiling)

    @rule(armed=st.integers(0, 1))
    def arm(self, armed: int) -> None:
        self.d.cmd("Arm", armed=armed)

    @rule(phase=st.integers(0, 15))
    def phase(self, phase: int) -> None:
        self.d.cmd("SetPhase", phase=phase)

    @rule(ch=channels, role=st.integers(0, 15), hold=currents)
    def fallback(self, ch: int, role: int, hold: float) -> None:
        self.d.cmd("SetFallback", channel=ch, role=role, hold_current_ma=hold)

    @rule(hb=st.integers(0, 2000), grace=st.integers(0, 12000), ramp=st.integers(0, 12000))
    def timing(self, hb: int, grace: int, ramp: int) -> None:
        self.d.cmd("SetSafetyTiming", heartbeat_timeout_ms=hb, grace_ms=grace, ramp_down_ms=ramp)

    @rule(source=st.integers(0, 255))
    def estop(self, source: int) -> None:
        self.d.raw(self.d.decoded("EmergencyStop", self.d.seq, source=source))

    @rule(confirm=st.sampled_from([0x5A, 0x00, 0xA5]))
    def reset(self, confirm: int) -> None:
        self.d.cmd("ResetEmergencyStop", confirm=confirm)

    @rule(back=st.integers(0, 255))
    def replay_old_sequence(self, back: int) -> None:
        self.d.raw(
            self.d.decoded(
                "SetChannel",
                (self.d.seq - back) & 0xFF,
                channel=1,
                current_ma=400,
                pulse_width_us=300,
                frequency_hz=50,
            )
        )

    @rule(dt_ms=st.integers(1, 3000), heartbeats=st.booleans())
    def advance(self, dt_ms: int, heartbeats: bool) -> None:
        before = len(self.d.sent)
        out = self.d.advance(dt_ms * 1000, 50_000 if heartbeats else None)
        for name, s in out:
            if name == "PulseSync":
                ch = self.d.fw.channels[int(s["channel"])]
                assert 0 < s["current_ma"] <= 400
                assert s["current_ma"] <= ch.ceiling_ma + 1e-9
        assert len(self.d.sent) >= before

    @rule(dt_ms=st.integers(1, 400))
    def host_restart(self, dt_ms: int) -> None:
        self.d.advance(dt_ms * 1000, None)
        self.d.cmd("Connect", session_nonce=self.d.now_us & 0xFFFF, protocol_version=1)

    @invariant()
    def outputs_within_limits(self) -> None:
        fw = self.d.fw
        r = fw.profile.ranges
        for ch in fw.channels.values():
            out = fw.output_ma(ch, self.d.now_us)
            assert 0 <= out <= ch.ceiling_ma <= r.current.max_ma
            assert r.pulse_width_ok(ch.pulse_width_us)
            assert r.frequency_ok(ch.frequency_hz)
            if fw.state in (DeviceState.DISARMED, DeviceState.ESTOP):
                assert out == 0


TestFirmwareMachine = FirmwareMachine.TestCase
TestFirmwareMachine.settings = __import__("hypothesis").settings(
    max_examples=100, stateful_step_count=30, deadline=None
)
