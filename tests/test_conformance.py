"""Back-to-back conformance: the same tests against every way of reaching the
virtual stimulator (in-process pty, pty to another process, TCP, CAN virtual,
SLCAN over a pty to another process, and an in-memory bus in simulated time).
The host cannot tell them apart.

No fixed sleeps: a test that must let time pass (nothing changes after a
NACK, no pulse while latched) waits for the device's reports from that much
later (``observe``), on the client's clock: the wall clock on the real
backends, the simulated one on ``memory-simtime``.

What differs per backend runs on every one: the encoding of every setting and
of the device's reports (the round trip), a NACK carried back (the ceiling),
the emergency stop's copies, the heartbeat loss while standing on the link's
real timeouts, a host that vanishes and the next one (reconnection), and a
second host on a shared bus. The device's own decisions, the same whatever
carried the frame (which NACK for which command, the rules while standing,
no fallback when seated), run in simulated time and on one real backend, a
device process on a pty (``DEVICE_LOGIC``): on all six they were half of the
module's time (issue 27)."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import pytest

from hal.errors import CommandRejected
from hal.protocol import DeviceState, EStopSource, NackCode, NackField, Phase
from hal.safety_config import SafetyConfig
from stimulator.clients.client import PulseEvent, StimulatorClient
from stimulator.prescription.limits import LimitError
from tests.backends import SIM_TIME, Device, backend_params
from tests.safety_configs import standard_config

# The device's decisions, judged where the frame's carrier cannot matter:
# simulated time, and the product's arrangement (a device process on a pty).
DEVICE_LOGIC = pytest.mark.parametrize(
    "device", backend_params((SIM_TIME, "serial-pty-process")), indirect=True, scope="module"
)


@contextmanager
def fresh(device: Device, config: SafetyConfig | None = None) -> Iterator[StimulatorClient]:
    """A client on a device brought back to a known state (the device lives for
    the whole module, like a real one between sessions)."""
    with device.open(2.0) as stim:
        assert stim.wait_for(lambda s: s.device_state is not None, 1.0)
        state = stim.device_state
        if state is not None and state.in_fallback:
            stim.arm()  # take over, then stop: the quickest way back to seated
        status = stim.link.last_status
        standing = status is not None and Phase(int(status.signals["phase"])).is_standing
        if stim.device_state is not DeviceState.ESTOP and standing:
            stim.emergency_stop(EStopSource.CLI)
        if stim.wait_for(lambda s: s.device_state is DeviceState.ESTOP, 0.2):
            stim.reset_emergency_stop()
        stim.disarm()
        stim.set_phase(Phase.STANDBY)
        assert stim.wait_for(lambda s: s.device_state is DeviceState.DISARMED, 1.0)
        stim.write_safety_config(config or standard_config())
        for ch in range(1, 7):
            stim.set_sequence(ch, 0)
        yield stim


def observe(stim: StimulatorClient, duration_s: float) -> None:
    """Let ``duration_s`` pass as the device reports it: every channel
    reported again that long from now (on the client's clock)."""
    since_ns = stim.clock_ns() + int(duration_s * 1e9)
    assert stim.wait_for(
        lambda s: (
            bool(s.channel_reports)
            and min(r.host_rx_ns for r in s.channel_reports.values()) >= since_ns
        ),
        duration_s + 2.0,
    ), f"no report from {duration_s:g} s later"


def state_is(state: DeviceState) -> Callable[[StimulatorClient], bool]:
    return lambda s: s.device_state is state


def stand(stim: StimulatorClient, quads_ma: float = 150.0, hz: float = 25.0) -> None:
    """Stand up the way the device allows: quadriceps up in STAND_UP, then STANCE."""
    stim.set_phase(Phase.STAND_UP)
    for ch in (1, 2):
        stim.set_channel(ch, current_ma=quads_ma, pulse_width_us=300, frequency_hz=hz)
    # Not a timing claim (the rise takes ~0.13 s): generous for a device in
    # another process behind an SLCAN adapter on a loaded machine.
    assert stim.wait_for(lambda s: s.reported_ma(1) == quads_ma, 5.0)
    stim.set_phase(Phase.STANCE)


def test_settings_round_trip(device: Device) -> None:
    with fresh(device) as stim:
        stim.set_ceiling(2, 200)
        stim.arm()
        pulses: list[PulseEvent] = []
        stim.set_channel(2, current_ma=123.4, pulse_width_us=250, frequency_hz=33.3)
        assert stim.wait_for(lambda s: s.reported_ma(2) == 123.4, 1.0)
        stim.on_pulse(lambda p: pulses.append(p) if p.channel == 2 else None)
        report = stim.channel_reports[2]
        assert (report.ceiling_ma, report.pulse_width_us, report.frequency_hz) == (200, 250, 33.3)
        # A wait on the condition: 8 pulses take 0.24 s; the rest is room
        # for a loaded machine's slower reports (2 s missed, stop 36).
        assert stim.wait_for(lambda s: len(pulses) >= 8, 10.0)
        stamps = [p.device_time_us for p in pulses[:8]]
        gaps = {b - a for a, b in itertools.pairwise(stamps)}
        assert gaps == {round(1e6 / 33.3)}, "the device times the pulses itself, exactly"
        assert {p.current_ma for p in pulses} == {123.4}


def test_device_enforces_ceiling_when_host_check_bypassed(device: Device) -> None:
    with fresh(device) as stim:
        stim.set_ceiling(1, 150)
        stim.arm()
        stim.set_channel(1, current_ma=100, pulse_width_us=300, frequency_hz=20)
        with pytest.raises(LimitError):
            stim.set_channel(1, current_ma=151)
        with pytest.raises(CommandRejected) as info:
            stim.send_unchecked(
                "SetChannel", channel=1, current_ma=151, pulse_width_us=300, frequency_hz=20
            )
        assert (info.value.code, info.value.field) == (NackCode.ABOVE_CEILING, NackField.CURRENT)
        observe(stim, 0.25)
        assert stim.channel_reports[1].current_ma == 100, "a NACKed command changes nothing"


@pytest.mark.parametrize(
    ("signals", "code", "field"),
    [
        (
            {"channel": 1, "current_ma": 405, "pulse_width_us": 300, "frequency_hz": 20},
            NackCode.OUT_OF_RANGE,
            NackField.CURRENT,
        ),
        (
            {"channel": 1, "current_ma": 0, "pulse_width_us": 350, "frequency_hz": 20},
            NackCode.OUT_OF_RANGE,
            NackField.PULSE_WIDTH,
        ),
        (
            {"channel": 1, "current_ma": 0, "pulse_width_us": 99, "frequency_hz": 20},
            NackCode.OUT_OF_RANGE,
            NackField.PULSE_WIDTH,
        ),
        (
            {"channel": 1, "current_ma": 0, "pulse_width_us": 300, "frequency_hz": 60},
            NackCode.OUT_OF_RANGE,
            NackField.FREQUENCY,
        ),
        (
            {"channel": 1, "current_ma": 0, "pulse_width_us": 300, "frequency_hz": 9.9},
            NackCode.OUT_OF_RANGE,
            NackField.FREQUENCY,
        ),
        (
            {"channel": 7, "current_ma": 0, "pulse_width_us": 300, "frequency_hz": 20},
            NackCode.BAD_CHANNEL,
            NackField.CHANNEL,
        ),
        (
            {"channel": 0, "current_ma": 0, "pulse_width_us": 300, "frequency_hz": 20},
            NackCode.BAD_CHANNEL,
            NackField.CHANNEL,
        ),
    ],
)
@DEVICE_LOGIC
def test_set_channel_nack_codes(
    device: Device, signals: dict[str, float], code: NackCode, field: NackField
) -> None:
    with fresh(device) as stim:
        stim.set_ceiling(1, 400)
        stim.arm()
        with pytest.raises(CommandRejected) as info:
            stim.send_unchecked("SetChannel", **signals)
        assert (info.value.code, info.value.field) == (code, field)


@DEVICE_LOGIC
def test_other_nack_codes(device: Device) -> None:
    with fresh(device) as stim:
        stim.set_ceiling(1, 200)
        cases = [
            (
                (
                    "SetChannel",
                    {"channel": 1, "current_ma": 50, "pulse_width_us": 300, "frequency_hz": 20},
                ),
                NackCode.DISARMED,
                NackField.CURRENT,
            ),
            (
                ("SetCeiling", {"channel": 1, "ceiling_ma": 401}),
                NackCode.OUT_OF_RANGE,
                NackField.CEILING,
            ),
            (("ResetEmergencyStop", {"confirm": 0x5A}), NackCode.BAD_STATE, NackField.MESSAGE),
            (("ResetEmergencyStop", {"confirm": 0x00}), NackCode.BAD_VALUE, NackField.CONFIRM),
            (("SetPhase", {"phase": 9}), NackCode.BAD_VALUE, NackField.PHASE),
            (("SetPhase", {"phase": int(Phase.STANCE)}), NackCode.DISARMED, NackField.PHASE),
            (
                ("StoreBegin", {"region": 9, "length_bytes": 8}),
                NackCode.STORE_ERROR,
                NackField.REGION,
            ),
            (
                ("StoreCommit", {"region": 0, "image_crc": 1}),
                NackCode.STORE_ERROR,
                NackField.REGION,
            ),
            (
                ("SetSequence", {"channel": 1, "offset_us": 100_000}),
                NackCode.OUT_OF_RANGE,
                NackField.OFFSET,
            ),
        ]
        for (name, signals), code, field in cases:
            with pytest.raises(CommandRejected) as info:
                stim.send_unchecked(name, **signals)
            assert (info.value.code, info.value.field) == (code, field), name


def test_emergency_stop_latches_until_reset(device: Device) -> None:
    with fresh(device) as stim:
        stim.arm()
        stim.set_channel(1, current_ma=120, pulse_width_us=300, frequency_hz=40)
        stim.set_channel(2, current_ma=110, pulse_width_us=300, frequency_hz=40)
        assert stim.wait_for(lambda s: s.reported_ma(1) == 120, 1.0)
        pulses: list[PulseEvent] = []
        stim.on_pulse(pulses.append)
        stim.emergency_stop(EStopSource.CONSOLE)
        n_at_stop = len(pulses)
        assert stim.wait_for(state_is(DeviceState.ESTOP), 1.0)
        assert stim.wait_for(
            lambda s: all(r.current_ma == 0 for r in s.channel_reports.values()), 1.0
        )
        observe(stim, 0.2)
        # A pulse already on the wire when the stop was sent may still arrive.
        assert len(pulses) - n_at_stop <= 2
        n = len(pulses)
        observe(stim, 0.2)
        assert len(pulses) == n, "no pulse while latched"
        for attempt in (
            stim.arm,
            lambda: stim.send_unchecked(
                "SetChannel", channel=1, current_ma=10, pulse_width_us=300, frequency_hz=40
            ),
        ):
            with pytest.raises(CommandRejected) as info:
                attempt()
            assert info.value.code is NackCode.ESTOP_LATCHED
        stim.reset_emergency_stop()
        assert stim.wait_for(state_is(DeviceState.DISARMED), 1.0)
        stim.arm()
        observe(stim, 0.15)
        assert all(r.current_ma == 0 for r in stim.channel_reports.values()), (
            "after a reset, output starts again at 0 mA"
        )


# A 100 ms heartbeat timeout judged on the device's own pulses: beside a busy
# second worker every backend's first try failed once in CI. Run alone.
@pytest.mark.exclusive
def test_heartbeat_loss_while_standing_runs_safe_behaviour(device: Device) -> None:
    timeout_ms, grace_ms, ramp_ms = 100, 300, 600
    config = standard_config(
        heartbeat_timeout_ms=timeout_ms,
        grace_ms=grace_ms,
        ramp_down_ms=ramp_ms,
        min_sit_down_ms=500,
    )
    with fresh(device, config) as stim:
        stim.arm()
        stand(stim)
        # Mid-swing of the left leg: its quadriceps off, its peroneal on.
        stim.set_phase(Phase.SWING_LEFT)
        stim.set_channel(1, current_ma=0)
        stim.set_channel(3, current_ma=100, pulse_width_us=200, frequency_hz=25)
        pulses: list[PulseEvent] = []
        stim.on_pulse(pulses.append)
        observe(stim, 0.1)

        stim.link.pause_heartbeat()
        # Only that it happens, within waits a loaded 2-core machine keeps
        # (a CI run broke a 550 ms wall-clock bound once): the timing itself
        # is judged below on the device's clock, from its pulses, and the
        # detection latency is bench/link_latency.py's figure.
        assert stim.wait_for(state_is(DeviceState.FALLBACK_HOLD), 2.0)
        assert stim.wait_for(lambda s: s.link.session_lost, 2.0), "the session ends with the link"
        assert stim.wait_for(state_is(DeviceState.DISARMED), 5.0)

        # The fallback begins where the left quadriceps comes back after the swing.
        swing_end_us = max(
            p.device_time_us for p in pulses if p.channel == 3 and p.current_ma == 100
        )
        t_fallback_us = min(
            p.device_time_us for p in pulses if p.channel == 1 and p.device_time_us > swing_end_us
        )
        after = [p for p in pulses if p.device_time_us >= t_fallback_us]
        late_peroneal = [
            p for p in after if p.channel == 3 and p.device_time_us > t_fallback_us + 30_000
        ]
        assert not late_peroneal, "swing ended: peroneal off within its fall time (25 ms)"
        quad_l = [p.current_ma for p in after if p.channel == 1]
        peak = quad_l.index(max(quad_l))
        assert max(quad_l) == 160, "left quadriceps back on at its stored hold level"
        assert all(b <= a for a, b in itertools.pairwise(quad_l[peak:])), "then only down"
        assert 0 < quad_l[-1] < 160
        # The hold and the ramp take their time, on the device's own clock (a
        # loaded host sees both ends late by different amounts). The ramp is
        # linear from the hold level, so a pulse of c mA at t says the ramp
        # ends at t + c / hold x ramp: each must say grace + ramp after the
        # fallback began. When it began (T0, the device tick that saw the
        # heartbeat missing) is bounded from below by the swing's last full
        # peroneal pulse, less one peroneal period (the fall may start at the
        # tick after T0): T0 >= swing_end - 40 ms. (The first quadriceps pulse
        # after T0 is no bound: it waits for its own 25 Hz train and the
        # channel's offset in the sequence, and came up to 78 ms after T0 on
        # a loaded CI machine.) A stalled device thread sends the pulses it owes
        # stamped with their scheduled times but all at the current of the
        # later tick (and none once that is 0: the last pulse's time alone came
        # out 100 ms short so); of such a run of equal currents only the last
        # counts, with one period more for its tick.
        quad_l_pulses = sorted((p for p in after if p.channel == 1), key=lambda p: p.device_time_us)
        held_until_us = max(p.device_time_us for p in quad_l_pulses if p.current_ma == 160)
        ramp = [p for p in quad_l_pulses if p.device_time_us > held_until_us]
        assert len(ramp) >= 3, ramp
        period_ms = 1000 / 25  # stand() runs the quadriceps and the peroneal at 25 Hz
        tick_ms = 20  # the device's tick, at which the grace and the ramp are judged
        for k, p in enumerate(ramp):
            if k + 1 < len(ramp) and ramp[k + 1].current_ma == p.current_ma:
                continue  # owed by a stalled tick: the run's last one is judged
            stalled = k > 0 and ramp[k - 1].current_ma == p.current_ma
            ends_ms = (p.device_time_us - swing_end_us) / 1000 + p.current_ma / 160 * ramp_ms
            allowed_ms = grace_ms + ramp_ms - period_ms - tick_ms - (period_ms if stalled else 0)
            assert ends_ms >= allowed_ms, (p, ends_ms, ramp)
        observe(stim, 0.15)
        assert all(r.current_ma == 0 for r in stim.channel_reports.values())

        stim.link.resume_heartbeat()
        stim.connect()  # a new session: the old one ended with the link
        stim.arm()
        assert stim.wait_for(state_is(DeviceState.ARMED), 1.0)


@DEVICE_LOGIC
def test_heartbeat_loss_while_sitting_keeps_outputs_at_zero(device: Device) -> None:
    config = standard_config(
        heartbeat_timeout_ms=100, grace_ms=300, ramp_down_ms=600, min_sit_down_ms=500
    )
    with fresh(device, config) as stim:
        stim.arm()
        stim.set_channel(1, current_ma=80, pulse_width_us=300, frequency_hz=20)
        stim.link.pause_heartbeat()
        assert stim.wait_for(state_is(DeviceState.DISARMED), 1.0)
        assert stim.wait_for(lambda s: s.reported_ma(1) == 0, 1.0)
        observe(stim, 0.3)
        assert stim.device_state is DeviceState.DISARMED, "no fallback hold when seated"
        stim.link.resume_heartbeat()
        stim.connect()


def test_reconnection_after_host_goes_away(device: Device) -> None:
    with fresh(device) as first:
        first.arm()
        first.set_channel(1, current_ma=90, pulse_width_us=300, frequency_hz=20)
        # The first host dies without a word; the device must notice on its own.
        first.link.abandon()
        with device.open(2.0) as second:
            assert second.wait_for(state_is(DeviceState.DISARMED), 5.0)
            second.arm()
            second.set_channel(1, current_ma=60, pulse_width_us=300, frequency_hz=20)
            assert second.wait_for(lambda s: s.reported_ma(1) == 60, 5.0)
            second.disarm()


def test_a_second_host_is_refused_while_the_first_is_alive(device: Device) -> None:
    if not device.shared_bus:
        pytest.skip("a second host needs a shared bus; a serial port has one end")
    with fresh(device) as first, pytest.raises(CommandRejected) as info:
        device.open(0.5)
    assert info.value.code is NackCode.NOT_OWNER
    del first


@DEVICE_LOGIC
def test_the_device_refuses_unsafe_standing_commands(device: Device) -> None:
    with fresh(device) as stim:
        stim.arm()
        stand(stim)
        cases: tuple[tuple[Callable[[], object], NackCode], ...] = (
            (
                lambda: stim.send_unchecked(
                    "SetChannel", channel=1, current_ma=0, pulse_width_us=300, frequency_hz=25
                ),
                NackCode.STANCE_MIN,
            ),
            (
                lambda: stim.send_unchecked(
                    "SetChannel", channel=3, current_ma=90, pulse_width_us=200, frequency_hz=25
                ),
                NackCode.PHASE_RULE,
            ),
            (
                lambda: stim.send_unchecked("SetCeiling", channel=1, ceiling_ma=400),
                NackCode.BAD_STATE,
            ),
            (
                lambda: stim.send_unchecked("SetCeiling", channel=2, ceiling_ma=10),
                NackCode.STANCE_MIN,
            ),
            (lambda: stim.send_unchecked("Arm", armed=0), NackCode.PHASE_RULE),
            (
                lambda: stim.send_unchecked("SetPhase", phase=int(Phase.STANDBY)),
                NackCode.PHASE_RULE,
            ),
        )
        for call, code in cases:
            with pytest.raises(CommandRejected) as info:
                call()
            assert info.value.code is code
        observe(stim, 0.15)
        assert stim.reported_ma(1) == 150 and stim.reported_ma(3) == 0
        stim.emergency_stop(EStopSource.CLI)
