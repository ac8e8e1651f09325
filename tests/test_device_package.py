"""The firmware package's structure (issue 27, item 1): one table of state
changes that every change goes through, a restart that is a new firmware on
the same hardware, and no class past 40 methods."""

from __future__ import annotations

import ast
import uuid
from pathlib import Path

import can

from hal.can_transport import CanFrameTransport
from hal.protocol import COMMANDS, RESET_CONFIRM, DeviceState, NackCode, Phase, ResetReason
from sim.device.commands import HANDLERS
from sim.device.transitions import TRANSITIONS, allowed, transition
from sim.device_runner import DeviceRunner
from tests.firmware_driver import Driver

PACKAGE = Path(__file__).resolve().parent.parent / "sim" / "device"


def _state_writes(path: Path) -> list[int]:
    """Lines that assign an attribute named ``state`` (``x.state = ...``,
    also inside a tuple)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Assign | ast.AugAssign | ast.AnnAssign):
            continue
        targets = list(node.targets) if isinstance(node, ast.Assign) else [node.target]
        for target in targets:
            parts = target.elts if isinstance(target, ast.Tuple) else [target]
            for part in parts:
                if isinstance(part, ast.Attribute) and part.attr == "state":
                    found.append(part.lineno)
    return found


def test_only_transition_writes_the_device_state() -> None:
    writes = {p.name: _state_writes(p) for p in PACKAGE.glob("*.py") if p.name != "transitions.py"}
    assert not {name: lines for name, lines in writes.items() if lines}
    assert _state_writes(PACKAGE / "transitions.py"), "transition() itself writes it"


def test_a_change_not_in_the_table_is_refused_and_logged() -> None:
    d = Driver()
    d.connect_and_arm()
    d.fw.press_device_estop(d.now_us)
    assert d.fw.state is DeviceState.ESTOP
    assert not allowed(DeviceState.ESTOP, DeviceState.ARMED, d.fw.phase)
    assert not transition(d.fw, DeviceState.ARMED, d.now_us, "test")
    assert d.fw.state is DeviceState.ESTOP
    assert d.fw.counts["refused_transitions"] == 1
    assert [e.detail["new"] for e in d.fw.log if e.event == "transition_refused"] == ["ARMED"]
    # A fallback never starts seated, nor from a disarmed device.
    assert not allowed(DeviceState.ARMED, DeviceState.FALLBACK_HOLD, Phase.STANDBY)
    assert not allowed(DeviceState.DISARMED, DeviceState.FALLBACK_HOLD, Phase.STANCE)
    # Staying is no change; stopping is allowed from every state.
    assert all(allowed(s, s, p) for s in DeviceState for p in Phase)
    assert all(allowed(s, DeviceState.ESTOP, p) for s in DeviceState for p in Phase)


def test_every_change_a_session_makes_is_in_the_table() -> None:
    """Arm, stand, lose the host (hold, ramp, disarmed), e-stop, reset: no
    change refused on the way."""
    d = Driver()
    d.connect_and_arm()
    d.stand()
    seen = [d.fw.state]
    for _ in range(3000):
        d.advance(10_000, heartbeat_every_us=None)
        if d.fw.state is not seen[-1]:
            seen.append(d.fw.state)
        if d.fw.state is DeviceState.DISARMED:
            break
    assert seen == [
        DeviceState.ARMED,
        DeviceState.FALLBACK_HOLD,
        DeviceState.FALLBACK_RAMP,
        DeviceState.DISARMED,
    ]
    d.open_session(nonce=2)
    d.fw.press_device_estop(d.now_us)
    assert d.cmd("ResetEmergencyStop", confirm=RESET_CONFIRM) is NackCode.ACK
    assert d.fw.state is DeviceState.DISARMED
    assert "refused_transitions" not in d.fw.counts
    assert all(allowed(old, new, p) for (old, new), phases in TRANSITIONS.items() for p in phases)


def test_a_restart_keeps_the_hardware_and_starts_the_rest_afresh() -> None:
    d = Driver()
    d.connect_and_arm()
    d.fw.faults.output_scale[2] = 1.5
    d.stand()
    d.fw.press_device_estop(d.now_us)  # a fault latch, kept in the store
    fw = d.fw
    charge_mas = fw.battery.usable_mas()
    counts = dict(fw.counts)
    assert counts and fw.log
    again = fw.restart(ResetReason.WATCHDOG)
    # The same hardware: store, pack (its charge), fault settings, counters.
    assert again.context is fw.context
    assert again.store is fw.store and again.battery is fw.battery
    assert again.battery.usable_mas() == charge_mas
    assert again.faults.output_scale == {2: 1.5}
    assert again.state is DeviceState.ESTOP, "the latch outlives the restart"
    assert again.counts == counts
    # Everything else from power-on.
    assert again.reset_reason is ResetReason.WATCHDOG
    assert again.session is None and again.phase is Phase.STANDBY
    assert all(ch.output_ma == 0 and ch.target_ma == 0 for ch in again.channels.values())
    assert [e.event for e in again.log] == ["estop_latch_kept"]
    assert again.clock.last_tick_us is None


def test_the_runner_restarts_on_the_same_context() -> None:
    bus = can.Bus(interface="virtual", channel=f"ctx-{uuid.uuid4().hex[:6]}")
    runner = DeviceRunner(CanFrameTransport(bus))
    try:
        before = runner.firmware
        before.count("bench_marker")
        runner.restart(ResetReason.WATCHDOG)
        after = runner.firmware
        assert after is not before and after.context is runner.context
        assert after.link_kind == "can" and after.counts["bench_marker"] == 1
        assert after.reset_reason is ResetReason.WATCHDOG
        assert [e.event for e in after.log] == ["device_reset"]
    finally:
        runner.close()


def test_no_class_in_the_package_has_more_than_40_methods() -> None:
    sizes = {}
    for path in PACKAGE.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                methods = [n for n in node.body if isinstance(n, ast.FunctionDef)]
                sizes[f"{path.name}:{node.name}"] = len(methods)
    assert sizes and max(sizes.values()) <= 40, sizes
    assert len((PACKAGE / "firmware.py").read_text().splitlines()) <= 400


def test_one_command_table_for_every_command_but_the_session_ones() -> None:
    """Built once at import (not per command), it names every command the
    protocol has but those the session layer answers itself."""
    sessions_own = {"EmergencyStop", "Connect", "SessionOpen", "Pair"}
    assert set(HANDLERS) == set(COMMANDS) - sessions_own
    before = dict(HANDLERS)
    d = Driver()
    d.connect_and_arm()
    assert before == HANDLERS
