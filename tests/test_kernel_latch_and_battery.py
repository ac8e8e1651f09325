"""Issue 25, items 6 and 7.

6. Below the critical charge the device sits a standing patient down from
   every armed state (a host's sit-down and a taken-over fallback included),
   never pushing him back up, and before brown-out: an exhaustive check over
   the states a standing patient can be in × battery levels.
7. The e-stop latch survives a device reset and a power cycle (kept in the
   non-volatile store) until the owner's confirmed reset."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import hypothesis
import pytest
from hypothesis import strategies as st

from hal.protocol import DeviceState, EStopSource, NackCode, Phase, ResetReason
from sim.firmware import LATCH_REGION, Firmware
from sim.nv_store import FileStore, MemoryStore
from tests.firmware_driver import Driver
from tests.local_fixtures import HARDWARE, stored_driver

RESET_CONFIRM = 0x5A


# ------------------------------------------------------------ 6. battery
def _standing() -> Driver:
    d = stored_driver()
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    d.stand()
    return d


def _stand_up() -> Driver:
    d = stored_driver()
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    assert d.phase(Phase.STAND_UP) is NackCode.ACK
    for ch in (1, 2):
        assert d.set(ch, 160) is NackCode.ACK
    d.advance(50_000)
    return d


def _stance() -> Driver:
    return _standing()


def _swing(phase: Phase) -> Callable[[], Driver]:
    def build() -> Driver:
        d = _standing()
        assert d.phase(phase) is NackCode.ACK, d.last_field
        return d

    return build


def _host_sit_down() -> Driver:
    d = _standing()
    assert d.phase(Phase.SIT_DOWN) is NackCode.ACK
    for ch in (1, 2):
        assert d.set(ch, 100) is NackCode.ACK
    d.advance(20_000)
    return d


def _quiet_until(d: Driver, state: DeviceState) -> None:
    for _ in range(10_000):
        if d.fw.state is state:
            return
        d.advance(1000, heartbeat_every_us=None)
    raise AssertionError(f"never reached {state.name}")


def _fallback_hold() -> Driver:
    d = _standing()
    _quiet_until(d, DeviceState.FALLBACK_HOLD)
    return d


def _fallback_ramp() -> Driver:
    d = _standing()
    _quiet_until(d, DeviceState.FALLBACK_RAMP)
    d.advance(200, heartbeat_every_us=None)
    return d


def _taken_over(state: DeviceState) -> Callable[[], Driver]:
    def build() -> Driver:
        d = _standing()
        _quiet_until(d, state)
        d.open_session(nonce=7)
        assert d.cmd("Arm", armed=1) is NackCode.ACK, d.last_field
        assert d.fw.state is DeviceState.ARMED
        return d

    return build


SITUATIONS: dict[str, Callable[[], Driver]] = {
    "stand_up": _stand_up,
    "stance": _stance,
    "swing_left": _swing(Phase.SWING_LEFT),
    "swing_right": _swing(Phase.SWING_RIGHT),
    "host_sit_down": _host_sit_down,
    "fallback_hold": _fallback_hold,
    "fallback_ramp": _fallback_ramp,
    "taken_over_hold": _taken_over(DeviceState.FALLBACK_HOLD),
    "taken_over_ramp": _taken_over(DeviceState.FALLBACK_RAMP),
}


def _stubborn_host(d: Driver) -> None:
    """A host that holds his stance level whatever the device does."""
    if d.fw.state is DeviceState.ARMED and d.fw.phase.is_standing:
        for ch in (1, 2):
            d.set(ch, 160)


@pytest.mark.parametrize("extra_s", [0.0, 0.3, 2.0])
@pytest.mark.parametrize("situation", sorted(SITUATIONS))
def test_a_critical_battery_sits_the_patient_down_from_every_armed_state(
    situation: str, extra_s: float
) -> None:
    d = SITUATIONS[situation]()
    assert d.fw.phase.is_standing, (situation, d.fw.phase)
    fw = d.fw
    load = fw.standing_load_ma()
    fw.battery.set_usable_mas(fw.critical_mas() + load * extra_s, load)
    heartbeat = fw.state is DeviceState.ARMED
    sitting_from: dict[int, float] | None = None
    for tick in range(40_000):
        before = {c: ch.output_ma for c, ch in fw.channels.items()}
        d.tick(heartbeat_every_us=50_000 if heartbeat else None)
        if tick % 100 == 0:
            _stubborn_host(d)
        assert fw.powered, f"{situation}: browned out in {fw.phase.name}"
        if fw.battery_sit_down and sitting_from is None:
            sitting_from = before
        if sitting_from is not None:
            for c, ch in fw.channels.items():
                if ch.role.is_standing:
                    assert ch.output_ma <= max(before[c], sitting_from[c]) + 1e-6, (
                        situation,
                        c,
                        before[c],
                        ch.output_ma,
                    )
        if fw.state is DeviceState.DISARMED and fw.phase is Phase.STANDBY:
            break
    assert fw.state is DeviceState.DISARMED and fw.phase is Phase.STANDBY, situation
    assert all(ch.output_ma == 0 for ch in fw.channels.values())
    events = [e.event for e in fw.log]
    assert "brown_out" not in events


# --------------------------------------------------------------- 7. latch
def _restart(d: Driver, reason: ResetReason = ResetReason.WATCHDOG) -> None:
    d.fw = Firmware(HARDWARE, d.fw.store, reset_reason=reason, battery=d.fw.battery)
    d.session = None
    d.fw.tick(d.now_us)


def test_the_latch_survives_a_watchdog_reset_until_the_owners_reset() -> None:
    d = _standing()
    d.send(d.frame("EmergencyStop", {"source": int(EStopSource.CONSOLE)}))
    assert d.fw.state is DeviceState.ESTOP
    _restart(d)
    state: DeviceState = d.fw.state
    assert state is DeviceState.ESTOP, "the stop is remembered"
    assert d.fw.estop_source is EStopSource.CONSOLE and d.fw.estop_by_owner
    d.open_session(nonce=3)
    assert d.cmd("Arm", armed=1) is NackCode.ESTOP_LATCHED
    assert d.phase(Phase.STAND_UP) is NackCode.ESTOP_LATCHED
    assert d.cmd("ResetEmergencyStop", confirm=RESET_CONFIRM) is NackCode.ACK
    assert d.fw.state in (DeviceState.DISARMED,)
    _restart(d)
    assert d.fw.state in (DeviceState.DISARMED,), "and the reset is remembered too"


def test_the_latch_survives_a_power_cycle(tmp_path: Path) -> None:
    path = tmp_path / "device.nv"
    d = Driver(store=FileStore(path))
    d.connect_and_arm()
    d.stand()
    d.fw.press_device_estop(d.now_us)
    fw = Firmware(HARDWARE, FileStore(path), reset_reason=ResetReason.POWER_ON)
    assert fw.state is DeviceState.ESTOP
    assert fw.estop_source is EStopSource.DEVICE_BUTTON


@hypothesis.settings(max_examples=200, deadline=None, derandomize=True)
@hypothesis.given(record=st.binary(max_size=8))
def test_a_damaged_latch_record_reads_as_latched(record: bytes) -> None:
    """Whatever the latch region holds, the device starts; anything but the
    cleared record keeps the patient stopped (a latch is never guessed away)."""
    store = MemoryStore()
    store.write(LATCH_REGION, record)
    fw = Firmware(HARDWARE, store)
    assert (fw.state is DeviceState.ESTOP) is (record != b"\x00")


ops = st.lists(
    st.sampled_from(["estop", "owner_reset", "bad_reset", "restart", "arm", "stand"]),
    max_size=14,
)


@hypothesis.settings(max_examples=60, deadline=None, derandomize=True)
@hypothesis.given(script=ops)
def test_after_any_sequence_a_restart_is_latched_iff_the_last_stop_was_not_reset(
    script: list[str],
) -> None:
    d = stored_driver()
    latched = False
    for op in script:
        if d.session is None:
            d.open_session(nonce=len(d.sent) & 0xFFFF or 1)
        if op == "estop":
            d.send(d.frame("EmergencyStop", {"source": int(EStopSource.WALKER)}))
            latched = True
        elif op == "owner_reset":
            if d.cmd("ResetEmergencyStop", confirm=RESET_CONFIRM) is NackCode.ACK:
                latched = False
        elif op == "bad_reset":
            d.cmd("ResetEmergencyStop", confirm=0)
        elif op == "restart":
            _restart(d)
        elif op == "arm":
            d.cmd("Arm", armed=1)
        elif op == "stand" and d.fw.state is DeviceState.ARMED and d.fw.phase is Phase.STANDBY:
            d.stand()
        d.advance(2000)
        assert (d.fw.state is DeviceState.ESTOP) is latched, (op, d.fw.state)
        if latched:
            assert all(ch.output_ma == 0 for ch in d.fw.channels.values())
