"""The host trusts the device's reports, not its own picture, and its loop never
waits (issue: host robustness). End to end where it matters: the device in one
process, the host loop in another, over a pty (tests/walker_session.py).

What stays here are the real-time smoke tests: real processes on a pty and
the protocol's real timeouts (parts 1-4), and the loop's own thread (an
e-stop from another thread, the IPC writer). The device supervision in one
process (parts 5, 6, 8) runs in simulated time: tests/test_host_truth_sim.py."""

from __future__ import annotations

import io
import itertools
import json
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from control.device_watch import DeviceView, DeviceWatch, Finding
from control.ipc import StdioIpc
from control.loop import HostLoop
from hal.config_loader import load_model
from hal.events import EventKind
from hal.ipc_messages import Event
from hal.profile import HardwareProfile
from hal.protocol import Control, DeviceState, EStopSource, Handle, Phase, ResetReason
from hal.walker import RawInput
from hal.walker_core import WalkerState
from stimulator.clients.client import StimulatorClient
from stimulator.prescription.patient import PatientProfile, channel_plans
from stimulator.runtime.demo import DEFAULT_HARDWARE, DEFAULT_PATIENT
from tests.ipc_samples import telemetry
from tests.waiting import eventually
from tests.walker_fixtures import FAST
from tests.walker_session import Session

RISE_MA_PER_S = 1200  # the program's limit, and the device's stored one


def stand(session: Session) -> None:
    session.send(cmd="press", handle="right", control="run")
    session.transition("STANCE")


def events(session: Session, kind: str, since: int = 0) -> list[dict[str, Any]]:
    return [m for m in session.seen[since:] if m.get("kind") == kind]


# ------------------------------------ 1. a stop that does not come from the loop
def test_a_device_side_estop_reaches_the_loop_and_a_reset_starts_from_standby(
    session: Session,
) -> None:
    stand(session)
    os.kill(session.device.pid, signal.SIGUSR1)  # the device's own stop button
    stop = session.wait(lambda m: m.get("kind") == "estop", 2.0, since=session.cursor)
    assert "emergency stop on the device (device_button)" in stop["detail"]
    status = session.status()
    assert status["state"] == "STANDBY" and status["latched"]
    session.send(cmd="reset")
    session.wait(lambda m: m.get("kind") == "reset", 2.0, since=session.cursor)
    time.sleep(0.3)
    log = session.device_log()
    t_stop = next(r["t_us"] for r in log if r["event"] == "estop")
    assert not [
        r for r in log if r["t_us"] > t_stop and r["event"] == "SetChannel" and r["current_ma"] > 0
    ], "nothing resumed: standby, every output 0"
    assert [r for r in log if r["event"] == "ResetEmergencyStop"]
    # Disarmed after the reset: the run button is refused until an explicit Arm.
    n = len(session.seen)
    session.send(cmd="press", handle="right", control="run")
    refused = session.wait(lambda m: m.get("kind") == "refused", 2.0, since=n)
    assert "not armed" in refused["detail"]
    session.wait(lambda m: m.get("detail") == "right run release", 2.0, since=n)
    session.send(cmd="arm")
    session.wait(lambda m: m.get("detail") == "armed", 2.0, since=n)
    session.send(cmd="press", handle="right", control="run")
    session.transition("STAND_UP")


# ------------------------------- 2. take-over rises from the device's output
def test_the_take_over_after_a_stalled_loop_rises_within_the_limit(session: Session) -> None:
    stand(session)
    session.send(cmd="press", handle="left", control="lateral")
    session.send(cmd="press", handle="left", control="forward", hold_s=2.0)
    session.wait(lambda m: m.get("detail") == "left forward release", 5.0)
    time.sleep(0.3)
    level = session.status()["commanded_ma"]["1"]
    assert level > 180, "the patient raised his left quadriceps above its hold level"
    start = len(session.seen)
    os.kill(session.host.pid, signal.SIGSTOP)  # the loop process stalls
    time.sleep(0.5)  # longer than the device's 250 ms timeout: fallback at 160 mA
    os.kill(session.host.pid, signal.SIGCONT)
    session.wait(lambda m: "taking over" in m.get("detail", ""), 5.0, since=start)
    session.drain(settle_s=1.0)
    log = session.device_log()
    t_lost = next(r["t_us"] for r in log if r["event"] == "host_link_lost")
    after = [
        r for r in log if r["t_us"] > t_lost and r["event"] == "SetChannel" and r["channel"] == 1
    ]
    assert after, "the host took over channel 1"
    # Commands after the take-over start from the device's 160 mA, not the
    # patient's level, and rise within the limit on the device's clock.
    assert after[0]["current_ma"] <= 160 + RISE_MA_PER_S * 0.05
    for a, b in itertools.pairwise(after):
        dt_s = max((b["t_us"] - a["t_us"]) / 1e6, 0.02)
        assert b["current_ma"] - a["current_ma"] <= RISE_MA_PER_S * dt_s + 1.0, (a, b)
    pulses = [
        (m["t_device_us"], m["current_ma"])
        for m in session.seen[start:]
        if m["type"] == "pulse" and m["channel"] == 1 and m["t_device_us"] > t_lost
    ]
    for (t0, a0), (t1, a1) in itertools.pairwise(pulses):
        assert a1 - a0 <= RISE_MA_PER_S * (t1 - t0) / 1e6 + 1.0
    assert max(a for _, a in pulses) == level, "and back at the patient's own level"


# ----------------------------------------- 3. ceilings while standing
def test_ceilings_are_not_lowered_below_the_stance_minimum_or_raised_while_armed(
    session: Session,
) -> None:
    stand(session)
    n = len(session.seen)
    session.send(cmd="set_ceiling", channel=1, ceiling_ma=0)
    refused = session.wait(lambda m: m.get("kind") == "refused", 2.0, since=n)
    assert "below the stance minimum" in refused["detail"]
    n2 = len(session.seen)
    session.send(cmd="set_ceiling", channel=2, ceiling_ma=400)
    refused = session.wait(lambda m: m.get("kind") == "refused", 2.0, since=n2)
    assert "only while disarmed" in refused["detail"]
    n3 = len(session.seen)
    session.send(cmd="set_ceiling", channel=1, ceiling_ma=100)  # under its 160 mA output
    refused = session.wait(lambda m: m.get("kind") == "refused", 2.0, since=n3)
    assert "lower its intensity first" in refused["detail"]
    session.send(cmd="set_ceiling", channel=1, ceiling_ma=180)  # above the minimum: applied
    session.wait(lambda m: m.get("detail") == "ceiling channel 1 = 180 mA", 2.0, since=n)
    time.sleep(0.3)
    ceilings = [r["ceiling_ma"] for r in session.device_log() if r["event"] == "SetCeiling"]
    assert ceilings == [180]
    assert session.status()["commanded_ma"]["1"] == 160


# --------------------------- 4. reported against commanded, with its bound
@pytest.mark.parametrize(
    ("fault", "finding", "device_event"),
    [("1:0.5", "does not follow", "fallback_hold"), ("1:1.3", "more than commanded", "estop")],
)
def test_a_device_that_does_not_deliver_what_is_commanded_is_caught(
    tmp_path: Path, fault: str, finding: str, device_event: str
) -> None:
    s = Session(tmp_path, device_args=("--output-fault", fault))
    try:
        s.send(cmd="press", handle="right", control="run")
        # Found, and acted on, through two processes. How soon (the stand-up
        # ramp + FOLLOW_S + FAULT_S + a report) is exact in simulated time
        # (tests/test_host_truth_sim.py): here the wait is only a load
        # allowance, as a starved loop or device stretches it.
        s.wait(lambda m: finding in m.get("detail", ""), 10.0)
        # The device's log catches up (the event, not a time, is the claim).
        assert eventually(lambda: device_event in [r["event"] for r in s.device_log()], 3.0)
    finally:
        s.close()


# ----------------------------------- 5, 6, 8: in one process, sim backend
# (the device supervision tests of this part run in simulated time:
# tests/test_host_truth_sim.py; what stays here is about threads)
def press_run(loop: HostLoop, taken: Callable[[], bool] | None = None) -> None:
    """Held until the loop has taken it (by default: it stands up), then
    released. A fixed hold was lost on a loaded machine: a press and its
    release drained in one tick are shorter than the debounce, as they
    should be."""
    loop.press(RawInput(loop.now_s(), Handle.RIGHT, Control.RUN, True))
    ok = eventually(taken or (lambda: loop.state is not WalkerState.STANDBY), 10.0)
    loop.press(RawInput(loop.now_s(), Handle.RIGHT, Control.RUN, False))
    assert ok, "the run press was never taken"


Running = tuple[HostLoop, StimulatorClient]


@pytest.fixture
def running() -> Iterator[Running]:
    hardware = load_model(HardwareProfile, DEFAULT_HARDWARE)
    patient = load_model(PatientProfile, DEFAULT_PATIENT)
    with StimulatorClient.open("sim:can", hardware) as stim:
        loop = HostLoop(stim, channel_plans(patient), FAST)
        loop.program_device()
        thread = threading.Thread(target=loop.run, name="host-loop", daemon=True)
        thread.start()
        try:
            yield loop, stim
        finally:
            loop.stop_requested = True
            thread.join(5)


def test_an_estop_from_another_thread_lands_on_the_loops_thread(running: Running) -> None:
    loop, stim = running
    where: list[int] = []
    loop.event_listeners.append(
        lambda ev: where.append(threading.get_ident()) if ev["kind"] == "estop" else None
    )
    assert eventually(lambda: any(t.name == "host-loop" for t in threading.enumerate()), 2.0)
    loop_thread = next(t for t in threading.enumerate() if t.name == "host-loop")
    loop.request_emergency_stop(EStopSource.CONSOLE, "console")
    assert stim.wait_for(lambda s: s.device_state is DeviceState.ESTOP, 1.0)
    assert eventually(lambda: bool(where), 1.0, poll_s=0.01)
    assert where == [loop_thread.ident], "the state change ran on the loop's thread"
    assert loop.supervisor.latched


# ------------------------------------------------------- 9. the IPC writer
class _Stalled(io.StringIO):
    """An output whose reader has stopped: every write waits until released."""

    def __init__(self) -> None:
        super().__init__()
        self.release = threading.Event()

    def write(self, s: str) -> int:
        self.release.wait()
        return super().write(s)


def test_record_lines_are_never_dropped_stream_lines_are(tmp_path: Path) -> None:
    out = _Stalled()
    ipc = StdioIpc(io.StringIO(), out, max_backlog=100)
    for k in range(1000):
        ipc.send(telemetry(k, state="x" * 200))
        if k % 100 == 0:
            ipc.send(Event(None, EventKind.TRANSITION, f"#{k}"))
    assert ipc.dropped >= 800, "telemetry dropped while the reader is stuck"
    out.release.set()
    ipc.flush()
    lines = [json.loads(line) for line in out.getvalue().splitlines()]
    assert [m["detail"] for m in lines if m["type"] == "event"] == [
        f"#{k}" for k in range(0, 1000, 100)
    ]


def test_the_pipeline_keeps_the_latest_commands_in_submission_order() -> None:
    from control.pipeline import CommandPipeline

    gate = threading.Event()
    sent: list[str] = []
    busy = threading.Event()

    def block() -> None:
        busy.set()
        gate.wait()

    pipeline = CommandPipeline()
    pipeline.submit(("block",), "block", block)
    assert busy.wait(2.0)  # the sender is busy: what follows queues
    pipeline.submit(("channel", 1), "ch1 160", sent.append, "ch1 160")
    pipeline.submit(("phase",), "swing", sent.append, "phase SWING_LEFT")
    pipeline.submit(("channel", 1), "ch1 0", sent.append, "ch1 0")
    gate.set()
    assert pipeline.wait_idle(2.0)
    pipeline.close()
    # The swing leg's 0 mA after the swing's phase, never before it.
    assert sent == ["phase SWING_LEFT", "ch1 0"]


def test_a_disarmed_device_without_our_session_is_judged_only_on_its_safety_word() -> None:
    """The device ended our session and reports DISARMED: a reset (outputs
    cut, arm only when asked) or a link loss (take over, re-arm)? Only the
    device's next SafetyStatus (its reset_reason) can say; until it has come
    the watch decides nothing. (Once the host saw a session end within two
    status periods, it re-armed a device that had just reset, before the
    SafetyStatus saying so arrived.)"""
    start = DeviceView(True, DeviceState.ARMED, Phase.STANCE, reset_reason=ResetReason.POWER_ON)
    watch = DeviceWatch()
    watch.start(start)
    lost = DeviceView(True, DeviceState.DISARMED, None, session_open=False, safety_current=False)

    def findings(view: DeviceView, standing: bool) -> list[Finding]:
        return [
            o.finding
            for o in watch.check(0.0, view, {}, standing, None, False, disarmed_by_host=False)
        ]

    for standing in (True, False):
        assert findings(lost, standing) == []
    told_reset = DeviceView(
        True, DeviceState.DISARMED, None, session_open=False, reset_reason=ResetReason.WATCHDOG
    )
    assert findings(told_reset, True) == [Finding.DEVICE_RESET]
    told_loss = DeviceView(
        True, DeviceState.DISARMED, None, session_open=False, reset_reason=ResetReason.WATCHDOG
    )
    assert findings(told_loss, False) == [Finding.SESSION_LOST]
    assert findings(told_loss, True) == [Finding.DEVICE_DISARMED]
