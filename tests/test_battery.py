"""The virtual stimulator's battery (issue 18; sim/battery.py, docs/battery.md):
the pack's run time at the seed's load against the seed's 1.5 h, voltage sag,
the cut-off, and what the device does with it: warnings, no stand-up it
cannot finish, a standing patient sat down before the pack browns out."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import sim.device.battery_rules as battery_rules
from bench.battery_runtime import SEED_LOAD, calibrate
from bench.battery_runtime import main as bench_main
from hal.protocol import (
    BatteryLevel,
    Control,
    DeviceState,
    ErrorFlag,
    Handle,
    NackCode,
    NackField,
    Phase,
    ResetReason,
)
from sim.battery import Pack, PackSpec, run_time_h
from sim.firmware import Firmware
from tests.firmware_driver import Driver
from tests.local_fixtures import HARDWARE, local_driver, stored_driver

DOC = (Path(__file__).resolve().parent.parent / "docs" / "battery.md").read_text()


# ------------------------------------------------------------------ the pack
def test_run_time_at_the_seeds_load_is_the_seeds_1_5_h() -> None:
    spec = PackSpec()
    assert run_time_h(spec, *SEED_LOAD) == pytest.approx(1.5, rel=0.005)
    # The only free parameter, recomputed: the model is held to the seed.
    assert calibrate(spec, 1.5) == pytest.approx(spec.electronics_ma, abs=0.5)
    # Read as a continuous current, the seed's figures contradict themselves.
    assert spec.capacity_mah / (4 * 200) == 0.625


def test_the_run_time_table_in_the_docs_is_the_models(capsys: pytest.CaptureFixture[str]) -> None:
    bench_main([])
    rows = [
        line
        for line in capsys.readouterr().out.splitlines()
        if line.startswith("| ") and "h |" in line
    ]
    assert len(rows) >= 5
    for row in rows:
        assert row in DOC, row


def test_voltage_sags_under_load_and_the_cut_off_is_one_volt_per_cell() -> None:
    pack = Pack()
    assert pack.voltage_v < pack.open_circuit_v, "the electronics alone sag it"
    pack.load_ma = 870.0
    assert pack.voltage_v == pytest.approx(pack.open_circuit_v - 0.870 * 10 * 0.025)
    assert pack.spec.cut_off_v == 10.0
    pack.soc = 0.0
    assert pack.below_cut_off
    pack.set_usable_mas(3600.0, 300.0)
    assert pack.usable_mas(300.0) == pytest.approx(3600.0, rel=1e-6)
    assert not pack.below_cut_off


def test_time_left_is_estimated_at_the_present_load() -> None:
    pack = Pack()
    idle_left_h = pack.time_left_s() / 3600
    assert idle_left_h == pytest.approx(500 / pack.spec.electronics_ma, rel=0.01)
    for _ in range(60 * 20):  # a minute of 4 channels at 200 mA, 300 µs, 20 Hz
        for _channel in range(4):
            pack.pulse(200, 300)
        pack.draw(1 / 20)
    spec = pack.spec
    load = spec.electronics_ma + 4 * spec.stimulation_ma(200, 300, 20, pack.voltage_v)
    assert pack.estimate_ma == pytest.approx(load, rel=0.01)
    left_h = pack.time_left_s() / 3600
    assert left_h == pytest.approx(pack.usable_mas(load) / 3600 / load, rel=0.01)
    assert left_h < idle_left_h * 0.85, "a heavier load, less time left"


# ---------------------------------------------------------------- the device
def test_low_charge_is_flagged_to_the_host_and_shown_on_the_handle_units() -> None:
    d = stored_driver()
    d.fw.battery.soc = 0.14
    out = d.advance(200_000)
    assert d.fw.error_flags() & ErrorFlag.LOW_BATTERY
    assert d.fw.handle_indicator is BatteryLevel.LOW
    warnings = [e for e in d.fw.log if e.event == "handle_warning"]
    assert warnings and warnings[-1].detail["level"] == "LOW"
    status = [t.signals for t in out if t.name == "BatteryStatus"]
    assert status[0]["level"] == BatteryLevel.LOW
    assert status[0]["remaining_mah"] == pytest.approx(70, abs=2)
    assert 10.0 < status[0]["voltage_v"] < 12.5
    assert status[0]["time_left_min"] == pytest.approx(70 / 270 * 60, rel=0.1)


def nearly_empty(d: Driver, extra_s: float) -> None:
    """Leave the pack with the critical reserve plus ``extra_s`` of standing."""
    fw = d.fw
    load = fw.standing_load_ma()
    fw.battery.set_usable_mas(fw.critical_mas() + load * extra_s, load)


def test_a_stand_up_the_charge_cannot_cover_is_refused_remote() -> None:
    d = stored_driver()
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    nearly_empty(d, 30.0)  # less than a stand-up, a minute and a sit-down
    assert d.fw.stand_up_block() is not None
    assert d.phase(Phase.STAND_UP) is NackCode.BATTERY and d.last_field is NackField.BATTERY
    assert d.fw.phase is Phase.STANDBY
    nearly_empty(d, 80.0)
    assert d.phase(Phase.STAND_UP) is NackCode.ACK


def test_a_stand_up_the_charge_cannot_cover_is_refused_local() -> None:
    d = local_driver("standard-walk")
    nearly_empty(d, 30.0)
    d.walker(Handle.RIGHT, Control.RUN)
    assert d.fw.phase is Phase.STANDBY
    refused = [e for e in d.fw.log if e.event == "local_refused"]
    assert refused and "right run: battery:" in str(refused[-1].detail["detail"])


@pytest.mark.parametrize("local", [False, True])
def test_below_the_critical_level_a_standing_patient_is_sat_down_before_brown_out(
    local: bool,
) -> None:
    if local:
        d = local_driver("standard-walk")
        d.walker(Handle.RIGHT, Control.RUN)
        d.advance(2_100_000)
    else:
        d = stored_driver()
        assert d.cmd("Arm", armed=1) is NackCode.ACK
        d.stand()
    assert d.fw.phase is Phase.STANCE
    nearly_empty(d, 1.0)  # one second of standing left above the reserve
    lowest_v = d.fw.battery.voltage_v
    states = []
    for _ in range(80):
        d.advance(100_000)
        lowest_v = min(lowest_v, d.fw.battery.voltage_v)
        states.append(d.fw.state)
        if d.fw.state is DeviceState.FALLBACK_HOLD and not local:
            assert d.cmd("Arm", armed=1) is NackCode.BATTERY, "no take-over of this sit-down"
    events = [e.event for e in d.fw.log]
    assert "battery_sit_down" in events and "brown_out" not in events
    assert DeviceState.FALLBACK_RAMP in states
    assert d.fw.state is DeviceState.DISARMED and d.fw.phase is Phase.STANDBY
    assert d.fw.battery_level is BatteryLevel.CRITICAL and lowest_v > d.fw.battery.spec.cut_off_v
    assert d.fw.error_flags() & ErrorFlag.BATTERY_CRITICAL
    assert d.fw.powered
    if local:
        assert d.fw.executor is not None and d.fw.executor.core.state.value == "STANDBY"


def test_the_sit_down_reserve_alone_covers_the_sit_down(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without the 3 % floor the critical level is twice the sit-down's charge
    at the standing load: the device's own sit-down ends with charge left."""
    monkeypatch.setattr(battery_rules, "CRITICAL_FLOOR_PCT", 0.0)
    d = stored_driver()
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    d.stand()
    nearly_empty(d, 0.5)
    critical = d.fw.critical_mas()
    assert critical < 0.01 * d.fw.battery.spec.capacity_mas
    d.advance(6_000_000)
    assert "battery_sit_down" in [e.event for e in d.fw.log]
    assert d.fw.state is DeviceState.DISARMED and d.fw.powered
    assert d.fw.battery.usable_mas() > critical / 3


def test_an_empty_pack_browns_out_and_the_restart_says_so() -> None:
    d = stored_driver()
    d.fw.battery.soc = 0.0
    d.advance(10_000)
    assert "brown_out" in [e.event for e in d.fw.log]
    assert not d.fw.powered and d.advance(500_000) == [], "a dead device sends nothing"
    d.fw.battery.soc = 0.5  # charged again
    fw = Firmware(HARDWARE, d.fw.store, reset_reason=ResetReason.BROWN_OUT, battery=d.fw.battery)
    safety = [t.signals for t in fw.tick(0) + fw.tick(60_000) if t.name == "SafetyStatus"]
    assert safety[0]["reset_reason"] == ResetReason.BROWN_OUT
    assert fw.state is DeviceState.DISARMED


def test_the_docs_state_the_thresholds() -> None:
    assert f"{battery_rules.CRITICAL_FLOOR_PCT:g} %" in DOC
    assert f"{battery_rules.STAND_UP_BUDGET_S:g} s" in DOC
    assert re.search(rf"\b{PackSpec().electronics_ma:g} mA\b", DOC)
