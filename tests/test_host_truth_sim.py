"""The host trusts the device's reports, not its own picture: the loop's
device supervision (take-over after a stall, a device reset, a latch kept
across it, a battery sit-down, an Arm ack's word) end to end, the host loop,
its link and the virtual device on one simulated clock driven by the test
(``tests/sim_world.py``, ``stimulator/runtime/sim_time.py``).

Moved from tests/test_host_truth.py (where they ran the loop in a thread on
the wall clock, and waited on real time) with every assertion; no test here
reads the wall clock, so a busy machine cannot change a result."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest

from control.device_watch import FAULT_S, FOLLOW_S, DeviceView
from control.loop import HostLoop
from hal.config_loader import load_model
from hal.profile import HardwareProfile
from hal.protocol import Control, DeviceState, EStopSource, Handle, Phase, ResetReason
from hal.walker import RawInput
from hal.walker_core import WalkerState
from stimulator.clients.client import StimulatorClient
from stimulator.prescription.patient import PatientProfile, channel_plans
from stimulator.runtime.demo import DEFAULT_HARDWARE, DEFAULT_PATIENT
from tests.sim_world import SimWorld
from tests.walker_fixtures import FAST

pytestmark = pytest.mark.sim_time


@dataclass(frozen=True)
class Running:
    world: SimWorld
    loop: HostLoop
    stim: StimulatorClient

    def until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        return self.world.clock.run_until(predicate, timeout_s)

    def said(self, text: str) -> bool:
        return any(text in e["detail"] for e in list(self.loop.events))


def programmed() -> tuple[SimWorld, HostLoop, StimulatorClient]:
    hardware = load_model(HardwareProfile, DEFAULT_HARDWARE)
    patient = load_model(PatientProfile, DEFAULT_PATIENT)
    world = SimWorld(hardware)
    stim = world.open_client()
    loop = world.host_loop(stim, channel_plans(patient), FAST)
    loop.program_device()
    return world, loop, stim


@pytest.fixture
def running() -> Iterator[Running]:
    world, loop, stim = programmed()
    world.clock.attach_loop(loop)
    try:
        yield Running(world, loop, stim)
    finally:
        world.clock.detach_loop()
        stim.close()


def press_run(r: Running, taken: Callable[[], bool] | None = None) -> None:
    """Held until the loop has taken it (by default: it stands up), then released."""
    loop = r.loop
    loop.press(RawInput(loop.now_s(), Handle.RIGHT, Control.RUN, True))
    ok = r.until(taken or (lambda: loop.state is not WalkerState.STANDBY), 10.0)
    loop.press(RawInput(loop.now_s(), Handle.RIGHT, Control.RUN, False))
    assert ok, "the run press was never taken"


def test_a_raising_subscriber_is_counted_and_the_link_lives(
    running: Running, caplog: pytest.LogCaptureFixture
) -> None:
    loop, stim = running.loop, running.stim
    got: list[object] = []

    def broken(_event: object) -> None:
        raise RuntimeError("a subscriber's bug")

    def broken_listener(_msg: object, _t_ns: int) -> None:
        raise ZeroDivisionError("a link listener's bug")

    stim.on_pulse(broken)
    stim.on_pulse(got.append)
    stim.link.subscribe(broken_listener)
    loop.event_listeners.append(broken)
    press_run(running)
    assert running.until(lambda: len(got) > 10, 10.0), "the other subscriber still gets every pulse"
    assert running.until(lambda: stim.link.counters["listener_errors"] > 10, 5.0)
    assert running.until(lambda: loop.listener_errors > 0, 5.0)
    # Logged, not only counted: the first with its traceback.
    failed = [r for r in caplog.records if "listener failed" in r.getMessage()]
    assert failed and failed[0].exc_info is not None
    link_logged = [
        r.exc_info[0] for r in caplog.records if r.name == "hal.host_link" and r.exc_info
    ]
    assert ZeroDivisionError in link_logged, "the link's guard logs its listener's failure"
    loop_logged = [r for r in caplog.records if r.name == "control.loop" and r.exc_info]
    assert loop_logged, "the loop's event guard logs its listener's failure"
    assert stim.device_alive and not any("DEVICE LOST" in w for w in stim.warnings)


def test_a_stalled_loop_withholds_its_heartbeat_and_the_device_falls_back(running: Running) -> None:
    loop, stim = running.loop, running.stim
    press_run(running)
    running.until(lambda: loop.state.value == "STANCE", 3.0)
    running.world.clock.stall_loop(0.5)  # the loop's thread is stuck for 0.5 s
    assert stim.wait_for(lambda s: s.device_state is DeviceState.FALLBACK_HOLD, 2.0)
    assert stim.link.counters["heartbeats_withheld"] > 0
    assert stim.wait_for(lambda s: s.device_state is DeviceState.ARMED, 3.0), "taken over"
    assert any("taking over" in e["detail"] for e in loop.events)


def test_a_device_reset_cuts_the_stand_and_arming_is_asked_for(running: Running) -> None:
    loop, stim = running.loop, running.stim
    press_run(running)
    running.until(lambda: loop.state.value == "STANCE", 3.0)
    # The device's watchdog fires (the test reaches the device model; a host cannot).
    running.world.device.restart(ResetReason.WATCHDOG)
    assert running.until(lambda: running.said("device reset (WATCHDOG)"), 2.0), list(loop.events)[
        -5:
    ]
    assert loop.state.value == "STANDBY"
    running.world.run_for(0.3)
    assert stim.device_state is DeviceState.DISARMED, "nobody re-armed it"
    press_run(running, taken=lambda: running.said("not armed"))
    loop.post(loop.arm)
    assert stim.wait_for(lambda s: s.device_state is DeviceState.ARMED, 2.0), "armed when asked"


def test_an_arm_ack_stands_in_for_one_report_only() -> None:
    """The loop believes an Arm's ack before the device's status says ARMED;
    a disarm sent before that status (the console disarms right after the
    set-up's Arm) must not leave the walker believing it is armed, and an ack
    the device's reports never confirm expires. A CI run stood a disarmed
    patient's walker up this way: the run press was taken, not refused.
    (The test ticks the loop itself; the clock moves only when it says.)"""
    world, loop, stim = programmed()
    with stim:
        never_armed = DeviceView(alive=True, state=DeviceState.DISARMED, phase=Phase.STANDBY)
        stim.device_view = lambda: never_armed  # type: ignore[method-assign]
        loop.tick()
        assert loop.fsm.armed, "the ack counts until the device's status comes"
        assert loop.disarm()
        loop.tick()
        assert not loop.fsm.armed, "a disarm ends the ack's word"
        loop.press(RawInput(loop.now_s(), Handle.RIGHT, Control.RUN, True))

        def refused() -> bool:
            world.run_for(loop.period_ns / 1e9)
            loop.tick()
            return any("not armed (arm it first)" in e["detail"] for e in loop.events)

        assert world.clock.run_until(refused, 5.0), loop.events  # past the debounce
        assert loop.state is WalkerState.STANDBY
        loop.press(RawInput(loop.now_s(), Handle.RIGHT, Control.RUN, False))
        # An ack never confirmed by a report expires after three report periods.
        loop._armed()
        loop.tick()
        assert loop.fsm.armed
        world.run_for(0.4)
        loop.tick()
        assert not loop.fsm.armed


def test_a_critical_battery_is_the_devices_sit_down_not_a_link_loss(running: Running) -> None:
    """The device sits a standing patient down before its pack gives out
    (docs/battery.md) and refuses a take-over: the host says why, stops
    commanding instead of retrying a take-over Arm, and refuses the next
    stand-up with the battery's reason."""
    loop, stim = running.loop, running.stim
    said = running.said
    press_run(running)
    assert running.until(lambda: loop.state is WalkerState.STANCE, 10.0)
    # The test drains the device model's pack; no host interface can.
    fw = running.world.device.firmware
    load = fw.standing_load_ma()
    fw.battery.set_usable_mas(fw.critical_mas() + load * 0.5, load)
    assert running.until(lambda: said("the device sits the patient down itself"), 10.0), list(
        loop.events
    )[-8:]
    assert said("battery critical (about")
    assert stim.wait_for(lambda s: s.device_state is DeviceState.DISARMED, 10.0)
    running.world.run_for(0.3)
    assert loop.state is WalkerState.STANDBY
    assert not said("taking over") and not said("re-armed"), list(loop.events)[-8:]
    press_run(running, taken=lambda: said("not armed (arm it first)"))
    loop.post(loop.arm)
    assert stim.wait_for(lambda s: s.device_state is DeviceState.ARMED, 5.0)
    press_run(running, taken=lambda: said("battery critical: charge the stimulator first"))
    assert loop.state is WalkerState.STANDBY


def test_a_device_reset_while_latched_keeps_both_latches(running: Running) -> None:
    """Issue 25, item 7: an e-stop survives a device reset on the device (its
    stored latch) and on the host (the supervisor's latch is the clinician's,
    not the device's); only the explicit reset clears them."""
    loop, stim, world = running.loop, running.stim, running.world
    press_run(running)
    assert running.until(lambda: loop.state.value == "STANCE", 3.0)
    loop.post(loop.emergency_stop, EStopSource.CONSOLE, "test stop")
    assert stim.wait_for(lambda s: s.device_state is DeviceState.ESTOP, 2.0)
    # A device that forgot its latch (no stored copy): the host must not.
    world.device.store.regions.pop(17, None)
    world.device.restart(ResetReason.WATCHDOG)
    assert running.until(lambda: running.said("device reset (WATCHDOG)"), 2.0), list(loop.events)[
        -5:
    ]
    world.run_for(0.3)
    assert loop.supervisor.latched is not None, "the host keeps its own latch"
    assert running.said("still latched")
    loop.press(RawInput(loop.now_s(), Handle.RIGHT, Control.RUN, True))
    world.run_for(0.3)
    loop.press(RawInput(loop.now_s(), Handle.RIGHT, Control.RUN, False))
    world.run_for(0.2)
    assert loop.state is WalkerState.STANDBY, "no stand-up while latched"
    assert all(v == 0 for v in loop.commanded_ma.values()), "nothing while latched"


@pytest.mark.parametrize(
    ("scale", "finding", "device_event"),
    [(0.5, "does not follow", "fallback_hold"), (1.3, "more than commanded", "estop")],
)
def test_a_device_that_does_not_deliver_what_is_commanded_is_caught_in_time(
    running: Running, scale: float, finding: str, device_event: str
) -> None:
    """Channel 1's output stage at ``scale`` of its demand (``fes device
    --output-fault 1:SCALE``): the loop finds it from the device's reports
    within the stand-up ramp, plus FOLLOW_S (a command still counts that
    long) and FAULT_S (off that long is a fault), plus the report period;
    the device acts on the loop's safe action. Moved from the real-time
    bound of tests/test_host_truth.py (4 s of wall clock there)."""
    running.world.device.faults.output_scale[1] = scale
    t0 = running.world.clock.seconds()
    press_run(running)
    assert running.until(lambda: running.said(finding), 6.0), list(running.loop.events)
    found_after_s = running.world.clock.seconds() - t0
    # 2.28 s at half, 1.38 s at 1.3 of the demand; 0.1 s: one report period.
    assert found_after_s <= FAST.stand_up.ramp_s + FOLLOW_S + FAULT_S + 0.1, found_after_s
    fw = running.world.device.firmware
    assert running.until(lambda: any(e.event == device_event for e in fw.log), 3.0)
