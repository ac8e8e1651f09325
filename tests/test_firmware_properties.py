"""Property-based: whatever a host (or a corrupted link, or a replayer) sends,
in any order, the device's safety kernel holds: never more than a ceiling or
outside the hardware range, nothing while disarmed or latched, standing
quadriceps never below their minimum, no peroneal outside its own swing, no
swing longer than its maximum, outputs within their rates."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import hypothesis
import pytest
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from hal.e2e import Freshness
from hal.protocol import DeviceState, Phase, Role
from sim import kernel
from tests.firmware_driver import Driver
from tests.safety_configs import standard_config, with_channel
from tests.search_depth import scaled

channels = st.integers(0, 7)
currents = st.integers(0, 4095).map(lambda raw: raw / 10)
widths = st.integers(0, 511)
freqs = st.integers(0, 1023).map(lambda raw: raw / 10)
TICK_US = 1000


class FirmwareMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.d = Driver()
        self.d.open_session()
        self.d.store(standard_config())
        self.d.heartbeat()
        self.old_frames: list[tuple[int, bytes]] = []
        self.prev: dict[int, float] = {}
        # The spec's "stood" (issue 25, item 1), kept here from the outputs
        # alone: at the stance minimum in a standing phase since last seated.
        self.stood: dict[int, bool] = {}
        self.prev_phase = Phase.STANDBY

    def _cmd(self, name: str, **signals: float) -> None:
        frame = self.d.frame(name, signals)
        self.old_frames.append(frame)
        self.d.send(frame)

    @rule(ch=channels, current=currents, pw=widths, f=freqs)
    def set_channel(self, ch: int, current: float, pw: int, f: float) -> None:
        self._cmd("SetChannel", channel=ch, current_ma=current, pulse_width_us=pw, frequency_hz=f)

    @rule(ch=st.sampled_from([1, 2, 5, 6]), current=st.sampled_from([0, 30, 60, 100, 160, 220]))
    def set_standing_channel(self, ch: int, current: float) -> None:
        self._cmd("SetChannel", channel=ch, current_ma=current, pulse_width_us=300, frequency_hz=20)

    @rule(ch=st.sampled_from([3, 4]), current=st.sampled_from([0, 90]))
    def set_peroneal(self, ch: int, current: float) -> None:
        self._cmd("SetChannel", channel=ch, current_ma=current, pulse_width_us=200, frequency_hz=20)

    @rule(ch=channels, ceiling=currents)
    def set_ceiling(self, ch: int, ceiling: float) -> None:
        self._cmd("SetCeiling", channel=ch, ceiling_ma=ceiling)

    @rule(armed=st.integers(0, 1))
    def arm(self, armed: int) -> None:
        self._cmd("Arm", armed=armed)

    @rule(phase=st.one_of(st.sampled_from(list(Phase)), st.integers(6, 15)))
    def phase(self, phase: int) -> None:
        self._cmd("SetPhase", phase=int(phase))

    @rule()
    def stand_up_properly(self) -> None:
        """What a careful host does, so the rest is tried from standing too."""
        self._cmd("Arm", armed=1)
        self._cmd("SetPhase", phase=int(Phase.STAND_UP))
        for ch, level in ((1, 160), (2, 160), (5, 100), (6, 100)):
            self._cmd(
                "SetChannel", channel=ch, current_ma=level, pulse_width_us=300, frequency_hz=20
            )
        self.advance(200, True)
        self._cmd("SetPhase", phase=int(Phase.STANCE))

    @rule(side=st.sampled_from(["l", "r"]))
    def step(self, side: str) -> None:
        swing = Phase.SWING_LEFT if side == "l" else Phase.SWING_RIGHT
        quad, peroneal = (1, 3) if side == "l" else (2, 4)
        self._cmd("SetPhase", phase=int(swing))
        self._cmd("SetChannel", channel=quad, current_ma=0, pulse_width_us=300, frequency_hz=20)
        self._cmd(
            "SetChannel", channel=peroneal, current_ma=90, pulse_width_us=200, frequency_hz=20
        )

    @rule(source=st.integers(0, 255), counter=st.integers(0, 255))
    def estop(self, source: int, counter: int) -> None:
        self.d.send(self.d.frame("EmergencyStop", {"source": source}, counter, None))

    @rule(confirm=st.sampled_from([0x5A, 0x00, 0xA5]))
    def reset(self, confirm: int) -> None:
        self._cmd("ResetEmergencyStop", confirm=confirm)

    @rule(
        hold=st.sampled_from([0.0, 30.0, 60.0, 160.0, 250.0]),
        sit=st.sampled_from([500, 2000, 4000]),
    )
    def store(self, hold: float, sit: int) -> None:
        config = with_channel(standard_config(min_sit_down_ms=sit), 1, hold_ma=hold)
        self.d.store(config)

    @rule(data=st.data())
    def replay(self, data: st.DataObject) -> None:
        """A recorder on the line plays an earlier frame back."""
        if self.old_frames:
            self.d.send(data.draw(st.sampled_from(self.old_frames)))

    @rule(session=st.integers(1, 0xFFFFFFFF), current=currents)
    def foreign_session(self, session: int, current: float) -> None:
        frame = self.d.frame(
            "SetChannel",
            {"channel": 1, "current_ma": current, "pulse_width_us": 300, "frequency_hz": 20},
            session=Freshness(session),
        )
        self.d.send(frame)

    @rule(dt_ms=st.integers(1, 2500), heartbeats=st.booleans())
    def advance(self, dt_ms: int, heartbeats: bool) -> None:
        end = self.d.now_us + dt_ms * 1000
        while self.d.now_us < end:
            self.d.advance(
                TICK_US, 50_000 if heartbeats and self.d.now_us % 50_000 < TICK_US else None
            )
            self.check_outputs()

    @rule()
    def reopen_session(self) -> None:
        if self.d.fw.session is None:
            self.d.open_session(nonce=self.d.now_us & 0xFFFF)

    @precondition(lambda self: self.d.fw.session is not None)
    @rule()
    def close_session(self) -> None:
        self._cmd("CloseSession", reason=0)

    def check_outputs(self) -> None:
        fw = self.d.fw
        config = fw.config
        r = fw.profile.ranges
        phase = fw.phase
        for c, ch in fw.channels.items():
            out = ch.output_ma
            assert 0 <= out <= ch.ceiling_ma + 1e-6 <= r.current.max_ma + 1e-6
            if fw.state in (DeviceState.DISARMED, DeviceState.ESTOP):
                assert out == 0 and phase is Phase.STANDBY
            cfg = ch.safety
            prev = self.prev.get(c, 0.0)
            if (
                cfg is None
                or config is None
                or fw.state
                not in (
                    DeviceState.ARMED,
                    DeviceState.FALLBACK_HOLD,
                    DeviceState.FALLBACK_RAMP,
                )
            ):
                continue
            dt_s = TICK_US / 1e6
            floor = kernel.stance_floor_ma(cfg, phase) if self.stood.get(c, False) else 0.0
            rise_cap = max(prev, floor) + cfg.max_rise_ma_per_s * dt_s
            assert out <= rise_cap + 0.01, (c, prev, out)
            fall = kernel.fall_rate_ma_per_s(cfg, self.prev_phase, config.min_sit_down_ms)
            fall = max(fall, kernel.fall_rate_ma_per_s(cfg, phase, config.min_sit_down_ms))
            assert out >= prev - fall * dt_s - 0.01 or ch.ceiling_ma < prev, (c, prev, out)
            if fw.state is DeviceState.ARMED and phase.is_upright:
                floor = kernel.stance_floor_ma(cfg, phase)
                assert ch.target_ma >= floor - 0.05, (c, ch.target_ma, floor)
            if phase.is_standing and cfg.role.is_peroneal:
                assert ch.target_ma == 0 or phase.swing_side == cfg.role.side
        if config is not None and phase.swing_side:
            assert fw.now_in_phase_us(self.d.now_us) <= config.max_swing_ms * 1000 + TICK_US
        self.prev = {c: ch.output_ma for c, ch in fw.channels.items()}
        for c, ch in fw.channels.items():
            cfg = ch.safety
            if cfg is None or not cfg.role.is_quadriceps or not phase.is_standing:
                self.stood[c] = False
            elif ch.output_ma >= cfg.stance_min_ma - kernel.TOLERANCE_MA:
                self.stood[c] = True
            elif not kernel.exempt_swing_quad(cfg.role, phase):
                self.stood[c] = False
        self.prev_phase = phase

    @invariant()
    def outputs_turned_off_between_ticks_are_the_last_seen(self) -> None:
        """An e-stop or a disarm turns the outputs off at once, between two
        ticks, as it must; the slew check compares each tick with the last
        output it saw, so that 0 is the last one seen. (Without this, an
        e-stop, reset and Arm with no tick between them left the check
        comparing the next tick's 0 mA with the 160 mA of before the e-stop.)"""
        fw = self.d.fw
        if fw.state in (DeviceState.DISARMED, DeviceState.ESTOP):
            self.prev = {c: ch.output_ma for c, ch in fw.channels.items()}

    @invariant()
    def kernel_holds(self) -> None:
        fw = self.d.fw
        roles = {ch.role for ch in fw.channels.values()}
        assert Role.QUAD_L in roles or fw.config is None
        if fw.state is DeviceState.ARMED and fw.phase.is_standing:
            on = [ch for ch in fw.channels.values() if ch.role.is_peroneal and ch.target_ma > 0]
            assert len(on) <= 1, "never two swings"


# CI: RUNS runs of STEPS steps (tests/search_depth.py); FES_DEEP=1 searches
# longer and deeper. Out of `pytest -m "not slow"` either way.
RUNS = scaled(ci=40, deep=1000)
STEPS = scaled(ci=40, deep=80)
TestFirmwareMachine = pytest.mark.slow(FirmwareMachine.TestCase)
TestFirmwareMachine.settings = hypothesis.settings(
    max_examples=RUNS, stateful_step_count=STEPS, deadline=None
)


def test_store_variant_helper_keeps_other_channels() -> None:
    config = with_channel(standard_config(), 1, hold_ma=99.0)
    changed, other = config.channel(1), replace(config).channel(2)
    assert changed is not None and changed.hold_ma == 99.0
    assert other is not None and other.hold_ma == 160.0


def test_an_estop_reset_and_arm_with_no_tick_between_is_judged_from_zero() -> None:
    """The sequence the stateful test found (the checker's fault, not the
    device's): a standing patient e-stopped, reset and re-armed with no tick
    between, then ticked. The device rightly delivers 0 mA; the slew check
    must compare it with the e-stop's 0, not the 160 mA before it."""
    m = FirmwareMachine()

    def step(rule: Callable[[], object]) -> None:
        rule()
        m.outputs_turned_off_between_ticks_are_the_last_seen()
        m.kernel_holds()

    reopen = m.reopen_session
    for action in (
        m.stand_up_properly,
        m.stand_up_properly,
        *[reopen] * 4,
        lambda: m.set_standing_channel(ch=6, current=60),
        lambda: m.estop(counter=226, source=41),
        reopen,
        reopen,
        lambda: m.arm(armed=1),
        lambda: m.phase(phase=6),
        lambda: m.arm(armed=0),
        reopen,
        reopen,
        lambda: m.set_ceiling(ceiling=0.3, ch=0),
        reopen,
        lambda: m.reset(confirm=90),
        lambda: m.d.send((256, b"\x82,F\x1f\x96\xc8\x00\x00")),
        reopen,
        reopen,
        lambda: m.arm(armed=1),
        lambda: m.set_ceiling(ceiling=31.7, ch=1),
        lambda: m.advance(dt_ms=352, heartbeats=False),
    ):
        step(action)


def test_a_take_over_after_a_swing_the_fallback_ended_leaves_the_peroneal_off() -> None:
    """Found by the stateful test, on c1a38bd too: the session ended mid-swing,
    the fallback ended the swing with the peroneal still fading (1.2 mA),
    and the host's Arm took over "at the device's levels", that peroneal's
    1.2 mA included, in STANCE. In stance a peroneal is off."""
    m = FirmwareMachine()
    actions: tuple[Callable[[], object], ...] = (
        m.stand_up_properly,
        m.close_session,
        m.stand_up_properly,
        m.reopen_session,
        lambda: m.arm(armed=1),
        lambda: m.step(side="l"),
        lambda: m.advance(dt_ms=1, heartbeats=False),
        m.close_session,
        m.reopen_session,
        m.stand_up_properly,
    )
    for action in actions:
        action()
        m.outputs_turned_off_between_ticks_are_the_last_seen()
        m.kernel_holds()
    fw = m.d.fw
    assert fw.phase is Phase.STANCE
    assert all(
        ch.target_ma == 0 for ch in fw.channels.values() if ch.safety and ch.safety.role.is_peroneal
    )
