"""Hostile review of the device safety kernel, round 2 (issue 25, items 1, 2,
6, 7 and 8): a buggy or hostile host, a noisy line, a corrupt or failing
store and a faulty clock against the firmware (``sim.firmware``,
``sim.kernel``, ``hal.swing_ledger``).

Every test asserts the guarantee as stated. The ones marked BREAK in their
docstring fail on the code they were written against (the attack works);
the ones marked HELD pass and cover a class of attack the existing suites
did not.

Clock conventions: ``d.now_us`` is the true clock; a reading handed to the
firmware below the last one is a backward reading (a glitch, or a frame
stamped at reception by a link thread and handed over after the tick)."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

import hypothesis
import pytest
from hypothesis import strategies as st

from hal.e2e import Freshness
from hal.protocol import (
    RESET_CONFIRM,
    Control,
    DeviceState,
    ErrorFlag,
    EStopSource,
    Handle,
    NackCode,
    NackField,
    Phase,
    ResetReason,
)
from sim import kernel
from sim.firmware import Firmware
from sim.nv_store import FileStore, MemoryStore
from tests.exhaustive_local import ModelPack
from tests.firmware_driver import Driver
from tests.local_fixtures import HARDWARE, local_driver, stored_driver
from tests.safety_configs import standard_config

# Deterministic: a failure here is the attack working, not a flake.
pytestmark = pytest.mark.flaky(reruns=0)

TICK_US = 1000
JUNK = (0x123, b"\x00" * 7)  # a frame of the wrong length: a noisy line


def _standing(start_us: int = 5_000_000) -> Driver:
    d = Driver()
    d.now_us = start_us  # room for the clock to go back
    d.connect_and_arm()
    d.stand()
    return d


def _tick(d: Driver, reading_us: int | None = None) -> None:
    """One device tick 1 ms of true time later, read as ``reading_us``."""
    d.now_us += TICK_US
    d.sent.extend(d.fw.tick(d.now_us if reading_us is None else reading_us))


def _late_heartbeat(d: Driver, late_us: int) -> None:
    """A genuine heartbeat, stamped ``late_us`` before the last tick."""
    d.fw.receive_frame(*d.frame("HostHeartbeat", {"host_time_ms": 0}), d.now_us - late_us)


def _quiet_until(d: Driver, state: DeviceState, limit: int = 20_000) -> None:
    for _ in range(limit):
        if d.fw.state is state:
            return
        d.advance(TICK_US, heartbeat_every_us=None)
    raise AssertionError(f"never reached {state.name}")


def _chord(d: Driver) -> None:
    """Both swing buttons within 0.3 s (the walker's two-button chord)."""
    d.fw.walker_event(Handle.LEFT, Control.SWING, True, d.now_us)
    d.advance(50_000)
    d.fw.walker_event(Handle.RIGHT, Control.SWING, True, d.now_us)
    d.advance(50_000)
    d.fw.walker_event(Handle.LEFT, Control.SWING, False, d.now_us)
    d.fw.walker_event(Handle.RIGHT, Control.SWING, False, d.now_us)


def _restart(d: Driver, reason: ResetReason = ResetReason.WATCHDOG) -> None:
    """A device reset as DeviceRunner.restart does it: same store, same pack."""
    d.fw = Firmware(d.fw.profile, d.fw.store, reset_reason=reason, battery=d.fw.battery)
    d.session = None
    d.fw.tick(d.now_us)


class FlakyStore(MemoryStore):
    """A store whose next ``fail`` writes raise and keep nothing (flash busy,
    a brown-out during the write)."""

    def __init__(self) -> None:
        super().__init__()
        self.fail = 0

    def write(self, region: int, data: bytes) -> None:
        if self.fail:
            self.fail -= 1
            raise OSError("flash busy")
        super().write(region, data)


# ------------------------------------------------- 1 and 8: outputs, slew
def test_lowering_a_ceiling_while_standing_moves_the_output_at_its_fall_rate() -> None:
    """BREAK (items 1/8, slew bypass). SetCeiling may lower a ceiling while
    armed (down to the stance minimum): the device clamps ``output_ma`` to it
    directly, so a standing quadriceps at 160 mA drops to 60 mA in one tick,
    80x its stored standing fall rate (hold / min_sit_down = 80 mA/s).
    Root cause: Firmware._store_config clamps ch.output_ma, not via slew.
    (Accepted today; a refusal while the output is above the new ceiling
    passes this test too.)"""
    d = _standing()
    before = d.fw.channels[1].output_ma
    assert before == 160.0
    d.cmd("SetCeiling", channel=1, ceiling_ma=60)  # refusing it would be a fix too
    _tick(d)
    cfg = d.fw.channels[1].safety
    assert cfg is not None and d.fw.config is not None
    fall = kernel.fall_rate_ma_per_s(cfg, d.fw.phase, d.fw.config.min_sit_down_ms)
    bound = fall * kernel.MAX_STEP_US / 1e6
    after = d.fw.channels[1].output_ma
    assert before - after <= bound + 1e-6, f"{before} -> {after} mA in one tick (bound {bound})"


def test_a_take_over_mid_stand_up_still_brings_the_quadriceps_to_the_floor() -> None:
    """BREAK (item 1 and the kernel's stance floor). Link lost mid stand-up
    (quadriceps at 30 mA, rising): the fallback holds in STANCE; a new
    session's Arm takes over with every demand set to the present output, so
    the device is ARMED in STANCE with both quadriceps at ~31 mA, under their
    60 mA stance minimum, for as long as the host likes (a SetChannel up to
    40 mA is refused STANCE_MIN, a swing is accepted on a 31 mA stance leg).
    Root cause: Firmware._arm (take-over branch) copies output into target
    without the upright floor (kernel.stance_floor_ma)."""
    d = Driver()
    d.connect_and_arm()
    assert d.phase(Phase.STAND_UP) is NackCode.ACK
    for ch in (1, 2):
        assert d.set(ch, 30) is NackCode.ACK
    d.advance(100_000)
    _quiet_until(d, DeviceState.FALLBACK_HOLD)
    d.open_session(nonce=9)
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    assert (d.fw.state, d.fw.phase) == (DeviceState.ARMED, Phase.STANCE)
    d.advance(500_000)  # 0 -> 60 mA at the stored rate takes 50 ms
    for ch in (1, 2):
        cfg = d.fw.channels[ch].safety
        assert cfg is not None
        assert d.fw.channels[ch].output_ma >= cfg.stance_min_ma - kernel.TOLERANCE_MA, (
            f"quadriceps {ch} at {d.output(ch)} mA in STANCE half a second after the take-over"
        )


def test_frames_stamped_before_the_tick_do_not_speed_up_the_stand_up() -> None:
    """BREAK (items 1 and 8). A link thread that stamps frames at reception
    hands each heartbeat over 4 ms after its stamp. Firmware.device_time_us
    re-bases on the older reading, so the next tick counts 1 + 4 ms: the
    device clock runs 5x, and an unstood quadriceps rises 0 -> 55 mA in
    10 ms of clock (the rate allows 12 mA). Root cause:
    Firmware.device_time_us sets _raw_last_us to a backward reading, so the
    return to the true time is counted as time again."""
    d = Driver()
    d.now_us = 1_000_000
    d.connect_and_arm()
    assert d.phase(Phase.STAND_UP) is NackCode.ACK
    for ch in (1, 2):
        assert d.set(ch, 160) is NackCode.ACK
    for _ in range(10):
        _tick(d)
        _late_heartbeat(d, 4000)
    cfg = d.fw.channels[1].safety
    assert cfg is not None
    allowed = cfg.max_rise_ma_per_s * 10 * TICK_US / 1e6
    assert d.fw.channels[1].output_ma <= allowed + 1e-6, (d.fw.channels[1].output_ma, allowed)


def test_frames_stamped_before_the_tick_do_not_shorten_the_fallback_hold() -> None:
    """BREAK (item 8). In the fallback's hold, a noisy line delivers junk
    frames stamped 4 ms before the tick: each tick then counts 5 ms (within
    MAX_STEP_US, so not even a fault on the tick), and the 2 s hold ends
    after 0.4 s of clock. Root cause: Firmware.device_time_us (as above)."""
    d = _standing()
    _quiet_until(d, DeviceState.FALLBACK_HOLD)
    t0 = d.now_us
    while d.fw.state is DeviceState.FALLBACK_HOLD and d.now_us - t0 < 3_000_000:
        _tick(d)
        d.fw.receive_frame(*JUNK, d.now_us - 4000)
    config = d.fw.config
    assert config is not None
    held_ms = (d.now_us - t0) / 1000
    assert held_ms >= config.grace_ms - 5, f"hold of {config.grace_ms} ms lasted {held_ms} ms"


def test_a_single_backward_clock_reading_is_not_counted_on_its_return() -> None:
    """BREAK (item 8). One tick reads the clock 3 s back, the next reads the
    true time again (1 ms later): the device counts the 3 s back as time
    (+3.001 s), the session times out and a walking patient gets the
    fallback and is sat down for a single bad reading. Root cause:
    Firmware.device_time_us re-bases on every backward reading."""
    d = _standing()
    d.advance(20_000)
    _tick(d, d.now_us + TICK_US - 3_000_000)  # one reading 3 s back
    _tick(d)  # the clock is right again
    d.heartbeat()
    d.advance(20_000)
    assert "host_link_lost" not in d.fw.counts, "the session ended on one bad reading"
    assert d.fw.state is DeviceState.ARMED
    assert d.fw.counts.get("clock_faults", 0) >= 1, "and the fault is counted"


# ------------------------------------------------ 2: swings over time
def test_a_backward_timestamp_does_not_shorten_the_double_stance() -> None:
    """BREAK (items 2 and 8). The left swing ends; one frame stamped 230 ms
    early arrives in the double stance; the next tick counts +231 ms; the
    right swing starts 2 ms of clock after the left one ended (minimum
    200 ms). Root cause: Firmware.device_time_us (the ledger runs on it)."""
    d = _standing()
    assert d.phase(Phase.SWING_LEFT) is NackCode.ACK
    d.advance(500_000)
    assert d.phase(Phase.STANCE) is NackCode.ACK
    _tick(d)
    _late_heartbeat(d, 230_000)
    _tick(d)
    assert d.phase(Phase.SWING_RIGHT) is NackCode.PHASE_RULE, "2 ms of double stance"
    assert d.last_field is NackField.DOUBLE_STANCE


def test_backward_timestamps_do_not_let_one_leg_exceed_its_swing_share() -> None:
    """BREAK (items 2 and 8). In each double stance a stream of frames
    stamped 200 ms early (heartbeats kept up, so the session lives) moves
    the device clock ~12 s in 60 ms of clock: the sliding window forgets every
    swing, and one leg chains 1.5 s swings, ~96 % of 10 s of clock in swing
    (the share is 60 %). Root cause: Firmware.device_time_us."""
    d = _standing()
    config = d.fw.config
    assert config is not None
    spans: list[tuple[int, int]] = []
    start = d.now_us
    while d.now_us - start < 11_000_000:
        if d.phase(Phase.SWING_LEFT) is NackCode.ACK:
            t0 = d.now_us
            while d.fw.phase is Phase.SWING_LEFT and d.now_us - t0 < config.max_swing_ms * 1000:
                d.advance(TICK_US)
            spans.append((t0, d.now_us))
            d.phase(Phase.STANCE)
        for _ in range(60):  # the double stance, its frames 200 ms early
            d.heartbeat()
            _late_heartbeat(d, 200_000)
            _tick(d)
        d.advance(TICK_US)
    hi = d.now_us
    lo = hi - config.swing_window_ms * 1000
    used = sum(max(0, min(b, hi) - max(a, lo)) for a, b in spans)
    assert used <= config.swing_bounds.budget_us + 2 * TICK_US, (
        f"left leg {used / 1000:.0f} ms in swing of the last {config.swing_window_ms} ms of clock"
    )


def test_an_estop_does_not_reset_the_double_stance() -> None:
    """BREAK (item 2). A swing, an e-stop, the owner's reset, Arm, STAND_UP,
    STANCE and a new swing, all before the next tick: the new swing starts
    0 ms after the last one ended (minimum 200 ms). The ledger is cleared by
    any change to STANDBY, and an e-stop of a standing patient is one (he
    was never seated). Root cause: Firmware._set_phase calls
    SwingLedger.clear() on every STANDBY (via _power_down), which also forgets
    last_end_us."""
    d = _standing()
    assert d.phase(Phase.SWING_LEFT) is NackCode.ACK
    d.advance(300_000)
    d.send(d.frame("EmergencyStop", {"source": int(EStopSource.CONSOLE)}))
    assert d.fw.state is DeviceState.ESTOP
    assert d.cmd("ResetEmergencyStop", confirm=RESET_CONFIRM) is NackCode.ACK
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    assert d.phase(Phase.STAND_UP) is NackCode.ACK
    assert d.phase(Phase.STANCE) is NackCode.ACK
    assert d.phase(Phase.SWING_RIGHT) is NackCode.PHASE_RULE, "0 ms of double stance"
    # Both refusals are right here (the quadriceps have not stood yet either);
    # once they have, the double stance since the swing still counts.
    assert d.last_field in (NackField.DOUBLE_STANCE, NackField.STANCE_MIN)
    d.advance(60_000)
    assert d.phase(Phase.SWING_RIGHT) is NackCode.PHASE_RULE, "60 ms of double stance"
    assert d.last_field is NackField.DOUBLE_STANCE


def test_a_stopped_clock_still_ends_a_swing_and_is_reported() -> None:
    """BREAK (items 2 and 8; a gap rather than a slip). The clock stops:
    ticks keep coming (the loop runs), every reading is the same. A zero
    interval is no fault (kernel.clock_fault), so nothing is counted or
    flagged, and the swing (peroneal on, the swing leg's quadriceps off)
    never ends: 3 s of ticks, twice max_swing_ms; the heartbeat timeout and
    the fallback's timers are frozen the same way. Root cause:
    kernel.clock_fault / Firmware.tick treat any number of zero intervals
    as normal, and every safety timer runs on the clock alone."""
    d = _standing()
    assert d.phase(Phase.SWING_LEFT) is NackCode.ACK
    stuck = d.now_us
    for _ in range(3000):
        d.heartbeat()
        d.fw.tick(stuck)
    assert d.fw.error_flags() & ErrorFlag.CLOCK_FAULT, "a clock that stopped is not reported"
    assert d.fw.phase is Phase.STANCE, "the swing still runs after 3000 ticks"


# ------------------------------------------------------------ 6: battery
def _critical(d: Driver) -> None:
    fw = d.fw
    load = fw.standing_load_ma()
    fw.battery.set_usable_mas(fw.critical_mas() - 1.0, load)


def test_the_walker_chord_during_the_battery_sit_down_in_local_mode_drops_no_one() -> None:
    """BREAK (item 6, with item 4). Local walk, standing at 160 mA; the pack
    goes critical and the device starts its own sit-down (FALLBACK_HOLD), and
    emergency-stops the programme's core, which is then in STANDBY. The
    patient hears the buzzer and presses both swing buttons: the core takes
    the chord for a seated stop, the device e-stops, and every output goes
    160 -> 0 mA at once with the patient standing. Root cause:
    Firmware._start_battery_sit_down calls executor.core.emergency_stop
    (core to STANDBY while he stands) and Firmware._local_tick acts on
    step.estop in every state, the device's own sit-down included."""
    d = local_driver("standard-walk")
    d.walker(Handle.RIGHT, Control.RUN)
    d.advance(2_100_000)
    assert (d.fw.phase, d.output(1)) == (Phase.STANCE, 160.0)
    _critical(d)
    d.advance(20_000)
    assert d.fw.battery_sit_down and d.fw.state is DeviceState.FALLBACK_HOLD
    _chord(d)
    outs = []
    for _ in range(200):
        d.advance(TICK_US)
        outs.append(d.fw.channels[1].output_ma)
    state: DeviceState = d.fw.state  # (not narrowed by the assert above)
    assert state is not DeviceState.ESTOP, "the chord cut a standing patient's outputs"
    assert min(outs) > 0, "a standing patient dropped during the device's sit-down"


def test_a_critical_battery_in_a_fallback_from_a_sit_down_pushes_no_one_back_up() -> None:
    """BREAK (item 6). The host is sitting him down (SIT_DOWN, quadriceps at
    80 mA) and the link is lost: the fallback's hold raises the standing
    channels back to the hold level (160 mA). The pack goes critical at
    81 mA, during that rise: the device goes on pushing him up to 160 mA
    (and holds 2 s) before the ramp. The battery rule acts only while ARMED,
    and the same ordering bites when both happen in one tick (the link loss
    is handled first). Root cause: Firmware._battery_rules ignores
    FALLBACK_HOLD; Firmware._end_session -> _start_fallback never uses
    never_raise for a patient on his way down (SIT_DOWN) or up."""
    d = stored_driver()
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    d.stand()
    assert d.phase(Phase.SIT_DOWN) is NackCode.ACK
    for quad in (1, 2):
        assert d.set(quad, 80) is NackCode.ACK
    d.advance(1_200_000)
    assert d.output(1) == 80.0
    # On his way down, the fallback goes on with the sit-down (no hold).
    _quiet_until(d, DeviceState.FALLBACK_RAMP)
    _critical(d)
    at_critical = {c: ch.output_ma for c, ch in d.fw.channels.items()}
    highest = dict(at_critical)
    for _ in range(3000):
        d.advance(TICK_US, heartbeat_every_us=None)
        for c, ch in d.fw.channels.items():
            highest[c] = max(highest[c], ch.output_ma)
    for c in (1, 2, 5, 6):
        assert highest[c] <= at_critical[c] + 1e-6, (
            f"channel {c} pushed {at_critical[c]} -> {highest[c]} mA on a critical pack"
        )


# --------------------------------------------------------------- 7: latch
def test_a_corrupt_store_keeps_a_stored_estop_latched(tmp_path: Path) -> None:
    """BREAK (item 7: any damaged record reads as latched). The device
    button stops a standing patient (latched in the store file); the file is
    damaged (one byte; CRC mismatch, CORRUPT). After the power cycle the
    device is DISARMED, not ESTOP, and the host's ordinary set-up (store the
    configuration, Arm) arms it: the threat model's "refuses to arm anyway"
    does not hold, as storing a configuration is allowed while DISARMED and
    rewrites the store without the latch record. Root cause:
    Firmware._load_latch reads a CORRUPT store as no record."""
    path = tmp_path / "device.nv"
    d = Driver(store=FileStore(path))
    d.connect_and_arm()
    d.stand()
    d.fw.press_device_estop(d.now_us)
    raw = bytearray(path.read_bytes())
    raw[-1] ^= 0xFF
    path.write_bytes(bytes(raw))
    d2 = Driver(HARDWARE, store=FileStore(path))
    d2.open_session()
    d2.advance(1000)
    d2.store(standard_config())
    assert d2.cmd("Arm", armed=1) is NackCode.ESTOP_LATCHED, (
        f"armed after a power cycle with a damaged store: {d2.fw.state.name}"
    )


def test_an_estop_whose_latch_write_failed_is_stored_once_the_store_works() -> None:
    """BREAK (item 7). The latch write of an e-stop fails once (flash busy):
    counted in store_errors, nothing else. The host's second EmergencyStop
    and 1 s of ticks with a working store never write it again, no error
    flag tells the host; a watchdog reset then comes up DISARMED. Root
    cause: Firmware._estop persists the latch only on the transition into
    ESTOP and never retries a failed Firmware._persist_latch; error_flags
    ignores store_errors."""
    store = FlakyStore()
    d = Driver(store=store)
    d.connect_and_arm()
    d.stand()
    store.fail = 1
    d.send(d.frame("EmergencyStop", {"source": int(EStopSource.CONSOLE)}))
    assert d.fw.state is DeviceState.ESTOP and d.fw.counts.get("store_errors") == 1
    d.advance(100_000)
    d.send(d.frame("EmergencyStop", {"source": int(EStopSource.CONSOLE)}))
    d.advance(1_000_000)
    _restart(d)
    assert d.fw.state is DeviceState.ESTOP, "the e-stop was forgotten by a reset"


def test_a_reset_whose_store_write_fails_stays_latched_after_a_restart() -> None:
    """HELD (item 7, the ESTOP -> DISARMED transition). If the cleared
    record cannot be written, the store still says latched: a reset comes
    back ESTOP (the safe side)."""
    store = FlakyStore()
    d = Driver(store=store)
    d.connect_and_arm()
    d.send(d.frame("EmergencyStop", {"source": int(EStopSource.CONSOLE)}))
    store.fail = 1
    assert d.cmd("ResetEmergencyStop", confirm=RESET_CONFIRM) is NackCode.ACK
    _restart(d)
    assert d.fw.state is DeviceState.ESTOP


def test_a_foreign_sessionless_estop_survives_a_restart_and_only_an_owner_resets() -> None:
    """HELD (item 7). A session-less EmergencyStop from another node stops a
    standing patient; it is latched across a reset (not by the owner); a
    session-less or foreign-session reset is refused; only the confirmed
    reset of the session that now owns the device clears it."""
    d = _standing()
    d.send(d.frame("EmergencyStop", {"source": int(EStopSource.WALKER)}, session=None))
    assert d.fw.state is DeviceState.ESTOP and not d.fw.estop_by_owner
    _restart(d)
    assert d.fw.state is DeviceState.ESTOP and not d.fw.estop_by_owner
    assert d.fw.estop_source is EStopSource.WALKER
    reset = {"confirm": RESET_CONFIRM}
    d.code(d.send(d.frame("ResetEmergencyStop", reset, session=None)))
    assert d.fw.state is DeviceState.ESTOP
    d.open_session(nonce=4)
    d.send(d.frame("ResetEmergencyStop", reset, session=Freshness(0x1234_5678)))
    assert d.fw.state is DeviceState.ESTOP, "a foreign session's reset"
    assert d.cmd("ResetEmergencyStop", confirm=0) is NackCode.BAD_VALUE
    assert d.fw.state is DeviceState.ESTOP
    assert d.cmd("ResetEmergencyStop", confirm=RESET_CONFIRM) is NackCode.ACK
    state: DeviceState = d.fw.state
    assert state is DeviceState.DISARMED


def test_a_local_mode_estop_survives_a_restart_and_the_run_button_cannot_rearm() -> None:
    """HELD (item 7, local mode). The walker's chord seated e-stops the
    device; after a reset the device is back in local mode, latched, and
    the run button (which arms a disarmed local device) does nothing."""
    d = local_driver("standard-walk")
    _chord(d)
    assert d.fw.state is DeviceState.ESTOP
    _restart(d)
    assert d.fw.state is DeviceState.ESTOP and d.fw.executor is not None
    for _ in range(3):
        d.walker(Handle.RIGHT, Control.RUN)
        d.advance(300_000)
    assert d.fw.state is DeviceState.ESTOP and d.fw.phase is Phase.STANDBY
    assert all(ch.output_ma == 0 for ch in d.fw.channels.values())


# ------------------------------------------------------ 2: held classes
def test_a_fallback_from_a_swing_then_a_take_over_cannot_swing_at_once() -> None:
    """HELD (item 2). The fallback's STANCE ends the swing in the ledger: a
    take-over right after it cannot start either swing without the double
    stance."""
    d = _standing()
    assert d.phase(Phase.SWING_LEFT) is NackCode.ACK
    d.advance(300_000)
    _quiet_until(d, DeviceState.FALLBACK_HOLD)
    d.open_session(nonce=5)
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    for phase in (Phase.SWING_RIGHT, Phase.SWING_LEFT):
        assert d.phase(phase) is NackCode.PHASE_RULE
        assert d.last_field is NackField.DOUBLE_STANCE


def test_repeating_setphase_of_the_same_swing_does_not_extend_it() -> None:
    """HELD (item 2). SetPhase SWING_LEFT again every 10 ms of a left swing
    restarts neither its maximum nor its share: it ends at max_swing_ms."""
    d = _standing()
    config = d.fw.config
    assert config is not None
    assert d.phase(Phase.SWING_LEFT) is NackCode.ACK
    t0 = d.now_us
    while d.fw.phase is Phase.SWING_LEFT and d.now_us - t0 < 3 * config.max_swing_ms * 1000:
        assert d.phase(Phase.SWING_LEFT) is NackCode.ACK
        d.advance(10_000)
    assert d.now_us - t0 <= config.max_swing_ms * 1000 + 10_000


# ------------------------------------------ 8: properties over the clock
readings = st.lists(
    st.tuples(
        st.booleans(),  # this tick's reading is a glitch (never two in a row)
        st.integers(1, 3_000_000),  # how far back a glitched tick reads
        st.lists(  # frames and handle events since the last tick: their stamps
            st.tuples(st.sampled_from(["frame", "walker"]), st.integers(-5_000_000, 20_000)),
            max_size=3,
        ),
    ),
    min_size=1,
    max_size=40,
)


def _run_clock(script: list[tuple[bool, int, list[tuple[str, int]]]]) -> Iterator[tuple[int, int]]:
    """A seated model firmware on a true 1 ms clock with the scripted
    readings; yields (device time advance, clock high-water advance)."""
    fw = Firmware(HARDWARE, pack=ModelPack)
    t = start = 10_000_000
    fw.tick(t)
    device0, high = fw.clock.device_us, t
    glitched = False
    for glitch, back, events in script:
        for kind, offset in events:
            stamp = t + offset
            high = max(high, stamp)
            if kind == "frame":
                fw.receive_frame(*JUNK, stamp)
            else:
                fw.walker_event(Handle.LEFT, Control.RUN, False, stamp)
        t += TICK_US
        glitch = glitch and not glitched
        glitched = glitch
        reading = t - back if glitch else t
        high = max(high, reading)
        fw.tick(reading)
        yield fw.clock.device_us - device0, high - start


@hypothesis.settings(max_examples=60, deadline=None, derandomize=True)
@hypothesis.given(script=readings)
def test_no_mix_of_early_and_late_stamps_runs_device_time_ahead_of_the_clock(
    script: list[tuple[bool, int, list[tuple[str, int]]]],
) -> None:
    """BREAK (item 8, as a property). A true clock in 1 ms ticks; frames
    and handle events stamped anywhere from 5 s early to 20 ms late, and
    isolated tick readings that are back: "a clock going back counts as no
    time", so the device clock never gets ahead of the furthest reading the
    clock ever gave (the high-water mark). Shrinks to one frame stamped
    1 us before the last tick: the next tick gains 1 us. Root cause:
    Firmware.device_time_us re-bases on a backward reading."""
    for device_advance, clock_advance in _run_clock(script):
        assert device_advance <= clock_advance, (device_advance, clock_advance)


@hypothesis.settings(max_examples=25, deadline=None, derandomize=True)
@hypothesis.given(
    backs=st.lists(
        st.tuples(st.sampled_from(["tick", "frame", "none"]), st.integers(1, 2_000_000)),
        min_size=5,
        max_size=40,
    )
)
def test_pulse_times_never_go_back_nor_ahead_of_the_device_after_clock_faults(
    backs: list[tuple[str, int]],
) -> None:
    """HELD (item 8: pulses scheduled after a step back). Standing, with
    backward tick readings and backward frame stamps mixed in: every
    channel's PulseSync times keep increasing by at least its period, and
    none is stamped after the device time at which it was sent."""
    d = _standing()
    last: dict[int, int] = {}
    for kind, back in backs:
        d.heartbeat()
        if kind == "frame":
            d.fw.receive_frame(*JUNK, d.now_us - back)
        d.now_us += TICK_US
        out = d.fw.tick(d.now_us - back if kind == "tick" else d.now_us)
        device_now = d.fw.clock.device_us
        for tx in out:
            if tx.name != "PulseSync":
                continue
            c, stamp = int(tx.signals["channel"]), int(tx.signals["device_time_us"])
            assert stamp <= device_now & 0xFFFFFFFF
            if c in last:
                assert stamp - last[c] >= d.fw.channels[c].period_us - 1, (c, last[c], stamp)
            last[c] = stamp


# ------------------------------------------ 1: a property over more paths
FAST = standard_config(heartbeat_timeout_ms=50, grace_ms=200, ramp_down_ms=500, min_sit_down_ms=500)
UPRIGHT_PHASES = [Phase.STAND_UP, Phase.STANCE, Phase.SWING_LEFT, Phase.SWING_RIGHT, Phase.SIT_DOWN]
ops = st.lists(
    st.one_of(
        st.tuples(st.just("phase"), st.sampled_from([*UPRIGHT_PHASES, Phase.STANDBY])),
        st.tuples(st.just("set"), st.sampled_from([0, 30, 60, 100, 160, 220])),
        st.tuples(st.just("wait"), st.integers(1, 60)),
        st.tuples(st.just("quiet"), st.integers(40, 500)),
        st.tuples(st.just("takeover"), st.just(0)),
        st.tuples(st.just("estop_reset_arm"), st.just(0)),
        st.tuples(st.just("ceiling"), st.sampled_from([60, 100, 160])),
    ),
    min_size=1,
    max_size=14,
)


@hypothesis.settings(max_examples=40, deadline=None, derandomize=True)
@hypothesis.given(start=st.sampled_from(["seated", "stand_up", "standing", "swing"]), script=ops)
def test_no_path_through_fallbacks_takeovers_stops_and_ceilings_skips_the_stand_up(
    start: str, script: list[tuple[str, int]]
) -> None:
    """HELD (item 1, over the paths the existing property does not take):
    phase changes with no tick between them (a swing, STANCE and SIT_DOWN
    at once), link loss into the fallback's hold and ramp, a new session's
    take-over, e-stop, reset and re-arm, ceilings lowered while standing,
    from seated, mid stand-up, standing or in a swing. A quadriceps that has
    not stood since it last sat never rises faster than its stored rate."""
    d = Driver()
    d.connect_and_arm(FAST)
    if start == "stand_up":
        d.phase(Phase.STAND_UP)
        d.set(1, 30)
        d.set(2, 30)
    elif start in ("standing", "swing"):
        d.stand()
        if start == "swing":
            d.phase(Phase.SWING_LEFT)
            d.set(1, 0)
    nonce = itertools.count(2)
    cfg = {c: d.fw.channels[c].safety for c in (1, 2)}
    stood = {c: d.fw.channels[c].stood for c in (1, 2)}
    prev = {c: d.fw.channels[c].output_ma for c in (1, 2)}

    def tick(heartbeat: bool) -> None:
        if heartbeat:
            d.heartbeat()
        d.now_us += TICK_US
        d.fw.tick(d.now_us)
        for c in (1, 2):
            ch, safety = d.fw.channels[c], cfg[c]
            assert safety is not None
            out = ch.output_ma
            if not stood[c]:
                assert out - prev[c] <= safety.max_rise_ma_per_s * TICK_US / 1e6 + 1e-6, (
                    c,
                    prev[c],
                    out,
                    d.fw.phase.name,
                    d.fw.state.name,
                )
            phase = d.fw.phase
            if not phase.is_standing:
                stood[c] = False
            elif out >= safety.stance_min_ma - kernel.TOLERANCE_MA:
                stood[c] = True
            elif not kernel.exempt_swing_quad(safety.role, phase):
                stood[c] = False
            prev[c] = out

    for op, arg in script:
        if op == "phase":  # no tick after it: several phases may come at once
            d.phase(Phase(arg))
        elif op == "set":
            d.set(1, arg)
            d.set(2, arg)
        elif op == "wait":
            for _ in range(arg):
                tick(True)
        elif op == "quiet":
            for _ in range(arg):
                tick(False)
        elif op == "takeover":
            if d.fw.session is None:
                d.open_session(nonce=next(nonce))
            d.cmd("Arm", armed=1)
        elif op == "estop_reset_arm":
            if d.fw.session is None:
                d.open_session(nonce=next(nonce))
            d.send(d.frame("EmergencyStop", {"source": int(EStopSource.CONSOLE)}))
            d.cmd("ResetEmergencyStop", confirm=RESET_CONFIRM)
            d.cmd("Arm", armed=1)
        elif op == "ceiling":
            d.cmd("SetCeiling", channel=1, ceiling_ma=arg)
        hypothesis.event(f"{d.fw.state.name}/{d.fw.phase.name}")
    tick(True)
