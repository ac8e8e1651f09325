"""The real-time host loop: read walker input and the device's reports, run the
walker state machine, pass its demand through the safety supervisor, hand
what changed to the command pipeline, record everything and its own timing.

One thread owns the loop's state. Other threads (the IPC reader, the console)
``post`` work that runs at the start of the next tick, and an emergency stop
from any thread goes to the device at once from that thread and wakes the
loop. A tick never waits for the link: commands go through
``control.pipeline`` and their outcomes are read on later ticks. The device's
reports are the truth (``control.device_watch``): a stop, a fallback, a reset
or a swing the device ended reach the state machine and the supervisor within
one status period; rate limits after a take-over start from the device's
reported output. What the host knows beyond the reports (who has the patient,
a reset or a take-over under way, an Arm acked but not yet reported) is one
state of ``control.device_supervision``: its pure step says what to do, and
the loop's device half (``control.device_keeper``) does it. The heartbeat
is withheld when the loop stops proving it is alive, so a stalled loop gets
the device's fallback, not its last outputs.

Time: one clock, ``clock_ns`` (``time.perf_counter_ns`` unless injected;
on Linux the same CLOCK_MONOTONIC as the link's ``time.monotonic_ns``),
for the tick times, the input ages and the command pipeline it hands on to.
``tick`` is one step at the clock's now: ``run`` calls it on real time, a
single-threaded simulated-time driver (``stimulator/runtime/sim_time.py``) calls it
instead, with ``sender_thread=False`` so that it also makes the pipeline's
calls (``CommandPipeline.run_next``).

Timing (blueprint, "Real time in CPython"): absolute clock deadlines,
sleep until shortly before the deadline then spin, the collector
frozen and run only in idle time (``control.realtime``); SCHED_FIFO and
mlockall tried when permitted and never required. Run it in a process of its
own (``python -m stimulator.runtime.loop_main`` or ``fes bench``); other processes talk
to it through ``control.ipc``.

Walker emergency stop: both swing buttons pressed within 0.3 s of each other
(the seed's handles have no stop button; a stuck swing button plus a press
of the other one therefore also stops, which is the safe side).
"""

from __future__ import annotations

import logging
import queue
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

from control.ceiling_rule import ceiling_refusal
from control.channel_plan import ChannelPlan, device_safety_config
from control.device_keeper import AWAITED, DeviceKeeper
from control.device_supervision import (
    ArmAcked,
    DisarmRequested,
    ResetRequested,
    Supervision,
)
from control.device_watch import DeviceView, DeviceWatch
from control.emg_monitor import EmgMonitor, MWaveFeature
from control.input_age import MAX_INPUT_AGE_S, DeviceClockFloor
from control.loop_stats import LoopStats, TimelineRow
from control.pipeline import CommandPipeline
from control.program import WalkingProgram
from control.pulse_ledger import PulseLedger
from control.realtime import GcPolicy
from control.stance_control import StanceControl, StanceReading
from control.supervisor import Approved, SafetySupervisor
from control.walker_fsm import WalkerState, WalkerStateMachine
from hal.emg_source import EmgBlock
from hal.errors import CommandError, CommandTimeout
from hal.events import EventKind
from hal.guard_log import GuardLog
from hal.latency_trace import mark
from hal.link_clock import NsClock
from hal.profile import HardwareProfile
from hal.protocol import Control, DeviceState, EStopSource, Handle, Phase
from hal.safety_config import SafetyConfig
from hal.walker import (
    ConditionerSettings,
    InputConditioner,
    InputEvent,
    InputEventKind,
    RawInput,
    RawQueue,
    ScriptedSource,
    from_link,
)
from hal.walker_core import EstopChord

__all__ = ["ChannelPlan", "HostLoop", "LoopStats", "Stimulator", "TimelineRow"]

log = logging.getLogger(__name__)
SPIN_S = 0.0005
SETUP_TRIES = 3
EVENTS_KEPT = 5_000
TIMELINE_KEPT = 30_000  # 10 min at 50 Hz
# The heartbeat stops when the loop has not ticked for this long: well
# inside the device's 250 ms timeout, well above a loaded machine's jitter.
LIVENESS_S = 0.1


class LinkWalker(Protocol):
    handle: int
    control: int
    pressed: bool


class Stimulator(Protocol):
    """What the loop needs of a stimulator client (stimulator.clients.client and
    stimulator.clients.rehastim2_client satisfy it); the loop never imports the
    application layer."""

    hardware: HardwareProfile

    def write_safety_config(self, config: SafetyConfig) -> None: ...
    def set_ceiling(self, channel: int, ceiling_ma: float) -> None: ...
    def set_sequence(self, channel: int, offset_us: int) -> None: ...
    def set_channel(
        self,
        channel: int,
        *,
        current_ma: float,
        pulse_width_us: int | None = None,
        frequency_hz: float | None = None,
    ) -> Any: ...
    def set_intensity(self, channel: int, current_ma: float) -> Any: ...
    def set_phase(self, phase: Phase) -> None: ...
    def arm(self) -> None: ...
    def disarm(self) -> None: ...
    def connect(self, timeout_s: float = 2.0) -> None: ...
    def hand_over(self) -> None: ...
    def emergency_stop(self, source: EStopSource = EStopSource.CLI) -> None: ...
    def reset_emergency_stop(self) -> None: ...
    def on_walker(self, listener: Callable[[Any], None]) -> None: ...
    def device_view(self) -> DeviceView: ...
    def require_liveness(self, max_age_s: float | None) -> None: ...
    def prove_alive(self) -> None: ...


class HostLoop:
    """Ticks the walker state machine, the supervisor and the device watch at
    a fixed rate and keeps the device in step through the command pipeline."""

    def __init__(
        self,
        stim: Stimulator,
        plans: list[ChannelPlan],
        program: WalkingProgram,
        rate_hz: float = 50.0,
        run_handle: Handle = Handle.RIGHT,
        clock_ns: NsClock = time.perf_counter_ns,
        sender_thread: bool = True,
    ) -> None:
        self.stim = stim
        self._clock_ns = clock_ns
        self.plans = sorted(plans, key=lambda c: c.channel)
        self.program = program
        self.period_ns = int(1e9 / rate_hz)
        self.channels = {ch.role: ch.channel for ch in self.plans if ch.role != "none"}
        ceilings = {ch.channel: ch.ceiling_ma for ch in self.plans}
        self.fsm = WalkerStateMachine(program, self.channels, ceilings, run_handle)
        self.supervisor = SafetySupervisor(
            stim.hardware,
            self.channels,
            ceilings,
            {ch.channel: ch.pulse_width_us for ch in self.plans},
            {ch.channel: ch.frequency_hz for ch in self.plans},
            program.limits,
        )
        # Handle units debounce in hardware, so inputs from the link are not
        # debounced again here (30 ms more latency); repeats and stuck-input
        # detection still apply. Sources without hardware debounce
        # (gamepads) condition their own inputs.
        self.conditioner = InputConditioner(ConditionerSettings(debounce_s=0.0))
        self.inbox = RawQueue()
        # Presses older than MAX_INPUT_AGE_S when a tick first sees them
        # (made while the host stalled): dropped, counted, logged (issue 29).
        self.inputs_dropped = 0
        self._walker_clock = DeviceClockFloor()
        self.stats = LoopStats()
        self.pipeline = CommandPipeline(clock_ns=clock_ns, sender_thread=sender_thread)
        self.watch = DeviceWatch()
        self.gc = GcPolicy()
        # Bounded: the session record is the durable log; these serve reports
        # and tests, and must not grow through a day-long session.
        self.events: deque[dict[str, Any]] = deque(maxlen=EVENTS_KEPT)
        self.timeline: deque[TimelineRow] = deque(maxlen=TIMELINE_KEPT)
        self.event_listeners: list[Callable[[dict[str, Any]], None]] = []
        self.listener_errors = 0
        self._listener_guard = GuardLog(log, "a loop event listener")
        # What the host has handed to the pipeline (None: unknown, send again).
        self.sent_ma: dict[int, float | None] = dict.fromkeys(ceilings, 0.0)
        self.sent_phase: Phase | None = None
        self.commanded_ma: dict[int, float] = dict.fromkeys(ceilings, 0.0)
        # Both swing buttons within 0.3 s: the walker's stop (one definition
        # with the device's local mode).
        self._chord = EstopChord()
        self._t0_ns = clock_ns()
        self.stop_requested = False
        self.script: ScriptedSource | None = None
        self.emg: EmgMonitor | None = None
        self._emg_blocks: Callable[[], list[EmgBlock]] | None = None
        self._pulses = PulseLedger()
        self.features: deque[MWaveFeature] = deque(maxlen=20_000)
        # The fatigue controller of the quadriceps in STANCE (issue 26);
        # None: the programme's levels stand the patient.
        self.stance: StanceControl | None = None
        # The session's other sensors (goniometers, a bench transducer):
        # whatever arrived since the last tick.
        self.stance_sensors: Callable[[], list[StanceReading]] | None = None
        self._stance_in_charge = True
        self._posted: queue.SimpleQueue[tuple[Callable[..., Any], tuple[Any, ...]]] = (
            queue.SimpleQueue()
        )
        # The device's reports, the commands' outcomes, and what the host
        # knows of the device beyond them (control.device_keeper).
        self.keeper = DeviceKeeper(self)
        self.running = False
        stim.on_walker(self._on_link_walker)

    def attach_emg(
        self,
        monitor: EmgMonitor,
        drain_blocks: Callable[[], list[EmgBlock]],
        subscribe_pulses: Callable[[Callable[[Any], None]], None],
    ) -> None:
        """Gate the EMG on the device's pulse reports inside the loop; each
        tick's M-wave features go to the monitor's subscribers."""
        self.emg, self._emg_blocks = monitor, drain_blocks
        subscribe_pulses(self._pulses.on_pulse)

    # ------------------------------------------------------------- set-up
    def program_device(self) -> None:
        """The patient's safety configuration (ceilings, roles, hold levels,
        stance minimum, rates, swing and sit-down times) stored on the
        device, which enforces it on its own; then the channel sequence and
        settings, seated, then Arm. Blocking: before the loop runs. Each step
        is idempotent and nothing is armed until all have been acknowledged,
        so on a lossy link each gets ``SETUP_TRIES`` timed-out exchanges
        before the set-up gives up (a NACK is never retried)."""
        period_us = round(1e6 / max(ch.frequency_hz for ch in self.plans))
        setup = self._setup_call
        setup(
            self.stim.write_safety_config,
            device_safety_config(self.plans, self.program, self.stim.hardware),
        )
        for i, ch in enumerate(self.plans):
            setup(self.stim.set_sequence, ch.channel, i * period_us // len(self.plans))
            setup(
                lambda c=ch: self.stim.set_channel(
                    c.channel,
                    current_ma=0.0,
                    pulse_width_us=c.pulse_width_us,
                    frequency_hz=c.frequency_hz,
                )
            )
        setup(self.stim.set_phase, Phase.STANDBY)
        self.sent_phase = Phase.STANDBY
        setup(self.stim.arm)
        self.keeper.supervise(self.now_s(), ArmAcked())
        self.watch.start(self.stim.device_view())

    def _setup_call(self, call: Callable[..., Any], *args: Any) -> None:
        for attempt in range(SETUP_TRIES):
            try:
                call(*args)
                return
            except CommandTimeout:
                if attempt == SETUP_TRIES - 1:
                    raise
                self.stats.command_errors += 1

    # --------------------------------------------- entry points, any thread
    def now_s(self) -> float:
        return (self._clock_ns() - self._t0_ns) / 1e9

    def post(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` on the loop's thread at the start of its next
        tick (at once when the loop is not running)."""
        if not self.running:
            fn(*args)
            return
        self._posted.put((fn, args))
        self.inbox.wake.set()

    def request_emergency_stop(self, source: EStopSource, why: str) -> None:
        """From any thread: the device stops at once (from this thread: a stop
        never waits for a tick or a queue), the loop's state follows."""
        try:
            self.stim.emergency_stop(source)
            sent: str | None = None
        except CommandError as exc:
            sent = str(exc)
        self.post(self._stopped, why, sent)

    def _on_link_walker(self, ev: LinkWalker) -> None:
        mark("h_walker")
        raw = from_link(ev.handle, ev.control, ev.pressed, 0)
        if raw is None:
            return
        # Stamped with when it was pressed, on the loop's clock: a host that
        # was stopped whole reads the link's backlog at once, so the arrival
        # says nothing; the device's own stamp does (control.input_age).
        t = self.now_s()
        device_us, rx_ns = getattr(ev, "device_time_us", None), getattr(ev, "host_rx_ns", None)
        if isinstance(device_us, int) and isinstance(rx_ns, int):
            happened_ns = self._walker_clock.happened_ns(device_us, rx_ns)
            t -= max(0, self._clock_ns() - happened_ns) / 1e9
        self.inbox.put(RawInput(t, raw.handle, raw.control, raw.pressed))

    def press(self, raw: RawInput) -> None:
        """Inputs from other sources (console keyboard, scripts); any thread."""
        self.inbox.put(raw)

    # ------------------------------------------------- loop-thread actions
    def emergency_stop(self, source: EStopSource, why: str) -> None:
        try:
            self.stim.emergency_stop(source)
            error: str | None = None
        except CommandError as exc:
            error = str(exc)
        self._stopped(why, error)

    def _stopped(self, why: str, error: str | None) -> None:
        t = self.now_s()
        if self.supervisor.latched is None:
            self._event(t, EventKind.ESTOP, why)
        self.supervisor.emergency_stop(why)
        self.fsm.emergency_stop(t, why)
        if error is not None:
            self._event(t, EventKind.FAULT, f"e-stop not acknowledged: {error}")
        self.pipeline.clear(answer=AWAITED)
        # The device has zeroed every output on its own; the host demands
        # nothing until a reset, and the rate limits start from 0.
        self.sent_ma = dict.fromkeys(self.sent_ma, 0.0)
        self.sent_phase = Phase.STANDBY
        self.supervisor.sync_outputs(dict.fromkeys(self.sent_ma, 0.0))
        self.watch.clear_channels()

    def reset_emergency_stop(self) -> None:
        """The latch off on both ends; the device stays disarmed (the patient
        may have sat or fallen meanwhile): Arm is a separate, explicit step."""
        t = self.now_s()
        # Until the device says it is reset, its latch is ours, not news.
        in_estop = self.stim.device_view().state is DeviceState.ESTOP
        self.keeper.supervise(t, ResetRequested(device_in_estop=in_estop))
        self.supervisor.reset()
        self._event(t, EventKind.RESET, "e-stop reset: standby, disarmed (arm to continue)")

    def set_ceiling(self, channel: int, ceiling_ma: float) -> bool:
        """A clinician's new ceiling. Refused while standing when it would
        take a standing channel below its stance minimum, and any raise
        while armed (the device refuses both on its own too); otherwise the
        device stores it first, then the supervisor and the state machine
        use it: a lowered ceiling brings the channel down with it."""
        t = self.now_s()
        why = self._ceiling_refusal(channel, ceiling_ma)
        if why is not None:
            self._event(
                t, EventKind.REFUSED, f"ceiling channel {channel} = {ceiling_ma:g} mA: {why}"
            )
            return False

        def apply() -> None:
            self.stim.set_ceiling(channel, ceiling_ma)
            self.post(self._ceiling_stored, channel, ceiling_ma)

        self._submit(("ceiling", channel), f"ceiling channel {channel}", apply)
        return True

    def _ceiling_refusal(self, channel: int, ceiling_ma: float) -> str | None:
        return ceiling_refusal(
            channel,
            ceiling_ma,
            ceilings_ma=self.supervisor.ceilings_ma,
            role_of=self.supervisor.role_of,
            standing=self.fsm.state is not WalkerState.STANDBY,
            device_state=self.stim.device_view().state,
            min_stance_ma=self.program.limits.min_stance_ma,
            commanded_ma=self.commanded_ma,
            reported_ma=self.keeper.view.reported_ma,
        )

    def _ceiling_stored(self, channel: int, ceiling_ma: float) -> None:
        self.supervisor.ceilings_ma[channel] = ceiling_ma
        self.fsm.set_ceiling(channel, ceiling_ma)
        if self.stance is not None:
            self.stance.set_ceiling(channel, ceiling_ma)
        self._event(
            self.now_s(), EventKind.SETTING, f"ceiling channel {channel} = {ceiling_ma:g} mA"
        )

    def arm(self) -> None:
        def arm_now() -> None:
            if not self.stim.device_view().session_open:
                self.stim.connect(timeout_s=0.5)  # after a reset or a link loss
            self.stim.arm()
            self.post(self._armed)

        self._submit(("arm",), "arm", arm_now)

    def _armed(self) -> None:
        self.keeper.supervise(self.now_s(), ArmAcked())
        self._event(self.now_s(), EventKind.SETTING, "armed")

    def disarm(self) -> bool:
        """Refused unless seated: disarming a standing patient drops him."""
        t = self.now_s()
        if self.fsm.state is not WalkerState.STANDBY:
            self._event(
                t, EventKind.REFUSED, f"disarm while {self.fsm.state.value}: sit down first"
            )
            return False
        self.keeper.supervise(t, DisarmRequested())
        self._submit(("arm",), "disarm", self.stim.disarm)
        self._event(t, EventKind.SETTING, "disarmed")
        return True

    def settle(self, timeout_s: float = 2.0) -> bool:
        """Wait until every submitted command is answered (tests, shutdown)."""
        done = self.pipeline.wait_idle(timeout_s)
        if not self.running:
            self.keeper.outcomes(self.now_s())
            self._run_posted()
        return done

    def _event(self, t_s: float, kind: EventKind, detail: str, **fields: object) -> None:
        # ``fields``: what the event is about, for code and reports to read
        # instead of the sentence (a controller notice's channel and kind).
        event = {"t_s": round(t_s, 4), "kind": kind, "detail": detail, **fields}
        self.events.append(event)
        for listener in list(self.event_listeners):
            try:
                listener(event)
            except Exception:
                self.listener_errors += 1  # a consumer's bug never costs a tick
                self._listener_guard.failed(str(kind))

    def _submit(self, key: Any, label: str, fn: Callable[..., Any], *args: Any) -> None:
        mark("h_submit")
        self.pipeline.submit(key, label, fn, *args)
        self.stats.commands += 1

    # ----------------------------------------------------------------- tick
    def tick(self) -> Approved:
        mark("h_tick")
        started = self._clock_ns()
        t = self.now_s()
        self.stim.prove_alive()
        self._run_posted()
        self.keeper.outcomes(t)
        self.keeper.watch(t)
        for raw in self.inbox.drain():
            if not self._fresh(t, raw):
                continue
            self.conditioner.feed(raw)
        if self.script is not None:
            for raw in self.script.due(t):
                self.conditioner.feed(raw)
        not_in_charge = self._input_refusal()
        for ev in self.conditioner.tick(t):
            self._event(
                t,
                EventKind.INPUT,
                f"{ev.handle.name.lower()} {ev.control.name.lower()} {ev.kind.value}",
            )
            if self._chord.is_chord(ev):
                # Standing: a controlled sit-down (category 1); seated: a stop.
                if self.fsm.walker_stop(t, "both swing buttons"):
                    self.emergency_stop(EStopSource.WALKER, "both swing buttons")
                continue
            if not_in_charge is not None and ev.kind in (
                InputEventKind.PRESS,
                InputEventKind.REPEAT,
            ):
                name = f"{ev.handle.name.lower()} {ev.control.name.lower()}"
                self._event(t, EventKind.REFUSED, f"{name}: {not_in_charge}")
                continue
            if self._stance_adjust(t, ev):
                continue
            self.fsm.on_event(ev)
        demand = self.fsm.tick(t)
        for fe in demand.events:
            self._event(fe.t_s, fe.kind, fe.detail)
        currents = self._intensity_control(
            t, demand.phase, demand.currents_ma, not_in_charge is None
        )
        # The supervisor stands between every demand, the controller's too, and the link.
        approved = self.supervisor.check(t, demand.phase, currents)
        for v in approved.violations:
            if not approved.latched:
                self._event(t, EventKind.SUPERVISOR, v)
        if approved.swing_cut:
            self.fsm.end_swing_now(t, "supervisor: swing too long")
        self.commanded_ma = dict(approved.currents_ma)
        self._controller_applied(t, demand.phase, approved)
        self._send(approved)
        self._feed_stance(t, self._poll_emg())
        view = self.keeper.view
        self.timeline.append(
            TimelineRow(
                round(t, 4),
                self.fsm.state.value,
                dict(approved.currents_ma),
                dict(view.reported_ma),
            )
        )
        took = self._clock_ns() - started
        self.stats.tick_ns.append(took)
        if took > LoopStats.NOTE_NS:
            self.stats.note(self.stats.worst_ticks, took)
        return approved

    def _fresh(self, t: float, raw: RawInput) -> bool:
        """False for a press older than MAX_INPUT_AGE_S (dropped, counted,
        logged: it was made while the host could not act on it). A release
        always passes: it starts nothing and says the control is up."""
        age = t - raw.t_s
        if not raw.pressed or age <= MAX_INPUT_AGE_S:
            return True
        self.inputs_dropped += 1
        what = f"{raw.handle.name.lower()} {raw.control.name.lower()}"
        self._event(
            t,
            EventKind.INPUT,
            f"input dropped: {what} press {age:.1f} s old "
            f"(older than {MAX_INPUT_AGE_S:g} s never acts)",
        )
        return False

    def _input_refusal(self) -> str | None:
        """Why a press may not act now (None: it may): the device, not the
        host, has the patient, so the state machine's state is not his until
        the take-over has resumed it from the device's phase (issue 29)."""
        view = self.keeper.view
        if not view.alive:
            return "the device is not answering"
        if self.keeper.supervision.takeover_pending:
            return "taking over from the device's fallback"
        if view.state is not None and view.state.in_fallback:
            return "the device's fallback has the patient"
        return None

    def _run_posted(self) -> None:
        while True:
            try:
                fn, args = self._posted.get_nowait()
            except queue.Empty:
                return
            try:
                fn(*args)
            except Exception as exc:
                self._event(
                    self.now_s(), EventKind.FAULT, f"{getattr(fn, '__name__', fn)}: {exc!r}"
                )

    # ------------------------------------------------------------- control
    def _intensity_control(
        self, t: float, phase: Phase, currents: dict[int, float], in_charge: bool
    ) -> dict[int, float]:
        """In STANCE the standing controller sets its quadriceps' intensity;
        in every other phase the state machine does and the controller
        follows (control.stance_control)."""
        if self.stance is None:
            return currents
        programme = {
            ch: self.fsm.levels.get(role, 0.0)
            for role, ch in self.channels.items()
            if role.startswith("quad")
        }
        # What the muscles get now: the last command if it was ours to send,
        # else (the device's fallback had them) what the device reports.
        output = self.commanded_ma if self._stance_in_charge else self.keeper.view.reported_ma
        self._stance_in_charge = in_charge
        out = self.stance.step(
            t, phase if in_charge else None, currents, programme, output, self.fsm.preloading
        )
        self.fsm.carrier_ready(self.stance.ready_to_carry(t))
        for ev in self.stance.drain():
            self._event(t, EventKind.CONTROLLER, ev.text, **ev.fields())
        return out

    def _controller_applied(self, t: float, phase: Phase, approved: Approved) -> None:
        if self.stance is None or phase is not Phase.STANCE:
            return
        self.stance.applied(t, approved.currents_ma)
        self.fsm.hold_levels(self.stance.levels_by_role(approved.currents_ma))
        self.fsm.support_levels(self.stance.support_by_role(), self.stance.cannot_carry())

    def _feed_stance(self, t: float, features: list[MWaveFeature]) -> None:
        if self.stance is None:
            return
        for f in features:
            pulse_ma = self._pulses.current_ma(f.channel, f.t_s)
            if f.valid and pulse_ma is not None:
                self.stance.on_mwave(f.channel, t, f.ptp_mv, pulse_ma)
        if self.stance_sensors is not None:
            for reading in self.stance_sensors():
                reading.deliver(self.stance, t)

    def _poll_emg(self) -> list[MWaveFeature]:
        if self.emg is None or self._emg_blocks is None:
            return []
        # Pulses first: a block's windows are cut at the next pulse's onset.
        for channel, t_s in self._pulses.drain():
            self.emg.add_pulse(channel, t_s)
        for block in self._emg_blocks():
            self.emg.add_block(block)
        new = self.emg.poll()
        self.features.extend(new)
        return new

    def _stance_adjust(self, t: float, ev: InputEvent) -> bool:
        """Forward/backward on a quadriceps the controller stands: a margin
        step (control.stance_control), not a current step."""
        if (
            self.stance is None
            or ev.control not in (Control.FORWARD, Control.BACKWARD)
            or ev.kind not in (InputEventKind.PRESS, InputEventKind.REPEAT)
            or self.fsm.state is not WalkerState.STANCE
        ):
            return False
        sign = 1 if ev.control is Control.FORWARD else -1
        text = self.stance.adjust(self.fsm.selected[ev.handle], sign)
        if text is None:
            return False
        self._event(t, EventKind.ADJUST, text)
        return True

    def _send(self, approved: Approved) -> None:
        """Hand what changed to the pipeline (it never waits). Any phase but
        STANDBY goes before the currents (on the way up, and during the
        sit-down ramp): the device's fallback must never think the patient
        sits while he stands. STANDBY goes after them: the device refuses
        "seated" until every standing channel has been asked for 0."""
        if approved.latched or not self.keeper.supervision.may_command:
            return
        if not self.keeper.view.alive or not self.keeper.view.session_open:
            return  # the device is on its own (fallback or seated): nothing would apply
        seated = approved.phase is Phase.STANDBY
        if not seated:
            self._send_phase(approved.phase)
        for ch, value in approved.currents_ma.items():
            if value != self.sent_ma.get(ch):
                self._submit(("channel", ch), f"channel {ch} {value:g} mA", self._set, ch, value)
                self.sent_ma[ch] = value
        if seated:
            self._send_phase(approved.phase)

    def _set(self, channel: int, value: float) -> None:
        self.stim.set_intensity(channel, value)

    def _send_phase(self, phase: Phase) -> None:
        if phase is not self.sent_phase:
            self._submit(("phase",), f"phase {phase.name}", self.stim.set_phase, phase)
            self.sent_phase = phase

    # ----------------------------------------------------------------- run
    def start_stepping(self) -> None:
        """From now on something calls ``tick`` each period (``run``, or a
        simulated-time driver): posted work waits for the next tick, and the
        heartbeat goes out only while the ticks prove the loop alive."""
        self.running = True
        self.stim.require_liveness(LIVENESS_S)

    def stop_stepping(self) -> None:
        self.running = False
        self.stim.require_liveness(None)
        self._run_posted()

    def run(
        self, duration_s: float | None = None, until: Callable[[HostLoop], bool] | None = None
    ) -> LoopStats:
        self.gc.start()
        self.start_stepping()
        try:
            clock = self._clock_ns
            deadline = clock() + self.period_ns
            end = None if duration_s is None else clock() + int(duration_s * 1e9)
            while not self.stop_requested:
                remaining = deadline - clock()
                # Sleep until just before the deadline, but wake for walker
                # input, posted work or a stop and act on it at once (an
                # extra, unscheduled tick).
                if remaining > SPIN_S * 1e9 and self.inbox.wake.wait(
                    (remaining - SPIN_S * 1e9) / 1e9
                ):
                    self.inbox.wake.clear()
                    self.tick()
                    continue
                while clock() < deadline:
                    pass
                late = clock() - deadline
                self.stats.lateness_ns.append(late)
                if late > LoopStats.NOTE_NS:
                    # Only on a wake-up already 1 ms late: the snapshot of the
                    # other threads (tens of µs) is taken before the tick so it
                    # shows what they were doing while the loop waited.
                    self.stats.note(self.stats.worst_late, late)
                self.tick()
                self.stats.ticks += 1
                deadline += self.period_ns
                now = clock()
                if now > deadline:  # overran a whole period: skip, never burst
                    self.stats.overruns += 1
                    deadline = now + self.period_ns - (now - deadline) % self.period_ns
                if end is not None and now >= end:
                    break
                if until is not None and until(self):
                    break
                self.gc.idle(deadline - clock())
                self.stats.gc_max_ns = self.gc.max_ns
        finally:
            self.running = False
            self.stim.require_liveness(None)
            self.stats.gc_collections = self.gc.collections
            self.gc.stop()
            self._run_posted()
        return self.stats

    @property
    def supervision(self) -> Supervision:
        """What the host knows of the device beyond its reports."""
        return self.keeper.supervision

    @property
    def view(self) -> DeviceView:
        """What the device reported at the last tick."""
        return self.keeper.view

    @property
    def state(self) -> WalkerState:
        return self.fsm.state
