"""The host loop as a process of its own (the blueprint's real-time rule:
no CPU-bound thread beside it). Talks JSON lines on stdio (control.ipc).

SIGINT and SIGTERM end the session safely (stimulator.runtime.session_end): a
standing patient is sat down by the program first, then the seated device is
disarmed; the ``done`` line says why and how (``reason``, ``ended``). The
console starts this process with a parent-death SIGTERM
(stimulator.runtime.lifetime), so a console that dies ends it the same way."""

from __future__ import annotations

import argparse
import functools
import io
import logging
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from control.channel_plan import ChannelPlan
from control.emg_monitor import MWaveFeature
from control.ipc import StdioIpc
from control.ipc_commands import (
    Arm,
    Command,
    Disarm,
    Estop,
    OwnerGone,
    Press,
    Reset,
    SetCeiling,
    Status,
    Stop,
)
from control.loop import HostLoop
from control.program import WalkingProgram
from control.realtime import real_time_session
from control.stance_control import ForceReading, InsoleReading, KneeReading, StanceReading
from control.walker_fsm import WalkerState
from hal import ipc_messages as wire
from hal.config_loader import ConfigError, load_model
from hal.configs import CONFIGS_DIR
from hal.deadline import wait_until
from hal.emg_source import EmgBlock
from hal.errors import CommandRejected, LinkError, Refused
from hal.events import EventKind
from hal.guard_log import GuardLog
from hal.process_exit import exit_with
from hal.profile import HardwareProfile
from hal.protocol import EStopSource
from hal.walker import RawInput
from stimulator.clients.backends import ProfileMismatch
from stimulator.clients.open_stimulator import AnyStimulator, open_stimulator
from stimulator.prescription.patient import PatientProfile, channel_plans, load_patient
from stimulator.record.session_feed import bench_forces
from stimulator.runtime.handle_input import handle_load_n, handle_reading
from stimulator.runtime.session_emg import attach_emg
from stimulator.runtime.session_end import (
    EndRequest,
    end_on_signals,
    says_seated,
)
from stimulator.runtime.setup_refusal import emg_refusal_words, refusal_words
from stimulator.runtime.stance_setup import stance_control_for

log = logging.getLogger(__name__)
SENSOR_FRESH_S = 0.3  # an LSL reading older than this is no reading


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stimulator.runtime.loop_main", description=__doc__
    )
    parser.add_argument("--link", required=True)
    parser.add_argument(
        "--hardware", type=Path, default=CONFIGS_DIR / "hardware" / "mizrahi-6ch.yaml"
    )
    parser.add_argument(
        "--patient", type=Path, default=CONFIGS_DIR / "patients" / "demo-patient.yaml"
    )
    parser.add_argument(
        "--program", type=Path, default=CONFIGS_DIR / "programs" / "standard-walk.yaml"
    )
    parser.add_argument("--rate-hz", type=float, default=50.0)
    parser.add_argument(
        "--emg",
        metavar="CH[,CH]",
        help="stream these channels' EMG from the device and publish M-wave features",
    )
    parser.add_argument("--emg-rate-hz", type=int, default=2500)
    parser.add_argument(
        "--emg-lsl",
        metavar="STREAM",
        help="with --emg: the EMG from this LSL amplifier stream, not from the device",
    )
    parser.add_argument(
        "--sensors",
        metavar="lsl:PREFIX",
        help="bench sensors on LSL: force transducers PREFIX-force, goniometers PREFIX-knee",
    )
    parser.add_argument("--lsl", action="store_true", help="publish the session on LSL")
    parser.add_argument(
        "--controller",
        choices=("off", "feedforward", "feedback", "feedforward_feedback"),
        help="the standing controller in STANCE (default: the patient profile's standing:)",
    )
    parser.add_argument(
        "--controller-force",
        action="store_true",
        help="bench only: feed the bench's force transducers to the standing controller",
    )
    parser.add_argument(
        "--allow-no-fallback",
        action="store_true",
        help="allow standing on a stimulator with no staged fallback (RehaStim 2)",
    )
    args = parser.parse_args(argv)
    end = EndRequest()
    # Before any thread starts: the link's receiver and heartbeat, the
    # command pipeline and the loop inherit it; the IPC threads drop it.
    # Undone at the end (control.realtime.real_time_session): nothing for
    # the loop process, which ends then, but a caller running this in its
    # own process (a test checking the address) gets its thread back.
    with end_on_signals(end), real_time_session() as realtime:
        return _run(args, end, realtime)


def _run(args: argparse.Namespace, end: EndRequest, realtime: list[str]) -> int:
    # A byte that is not UTF-8 arrives as a lone surrogate and its line is
    # refused (control/ipc.py); strict decoding would end the reading there.
    # The stream stays sys.stdin's own text layer: a reader thread blocked in
    # sys.stdin.buffer itself aborts the interpreter's shutdown (it flushes
    # that buffer under its lock: "could not acquire lock ... at interpreter
    # shutdown", a loaded run at stop 45).
    if isinstance(sys.stdin, io.TextIOWrapper):  # not a test's stand-in
        sys.stdin.reconfigure(errors="surrogateescape")
    ipc = StdioIpc(sys.stdin, sys.stdout)
    try:
        hardware = load_model(HardwareProfile, args.hardware)
        program = load_model(WalkingProgram, args.program)
        patient = load_patient(args.patient)
        patient.check_against(hardware, str(args.patient))
        plans = channel_plans(patient)
    except ConfigError as exc:
        ipc.send(wire.Error(str(exc), cause="config"))
        ipc.flush()  # the one line that says why, before the process goes
        return 2
    try:
        stim = open_stimulator(args.link, hardware, allow_no_fallback=args.allow_no_fallback)
    except ProfileMismatch as exc:  # nothing wrong with the address: the profile's the cause
        ipc.send(wire.Error(str(exc), cause="profile"))
        ipc.flush()
        return 2
    except LinkError as exc:
        ipc.send(wire.Error(str(exc)))
        ipc.flush()
        return 3
    loop = HostLoop(stim, plans, program, rate_hz=args.rate_hz)
    clock = _DeviceClock()
    stim.on_pulse(clock.on_pulse)
    stim.link.on_command(
        lambda r: ipc.send(
            wire.CommandOutcome(
                name=r.name,
                signals=r.signals,
                seq=r.seq,
                outcome=r.outcome,
                code=r.code,
                field=r.field,
                t_host_ns=r.done_ns,
                rtt_ms=round((r.done_ns - r.sent_ns) / 1e6, 3),
                t_device_us=clock.estimate_us(r.done_ns),
            )
        )
    )

    def status() -> None:
        ipc.send(
            wire.Status(
                state=loop.state.value,
                steps=loop.fsm.steps,
                latched=loop.supervisor.latched,
                commanded_ma=dict(loop.commanded_ma),
                ceilings_ma=dict(loop.supervisor.ceilings_ma),
                stats={**loop.stats.summary(), **stim.link_summary()},
                worst=loop.stats.worst(),
                ipc_dropped=ipc.dropped,
                inputs_dropped=loop.inputs_dropped,
            )
        )

    def handle(cmd: Command) -> None:
        """On the IPC reader's thread: everything that changes the loop's
        state is posted to the loop's own thread; a stop goes to the device
        from here at once."""
        match cmd:
            case Stop():
                loop.stop_requested = True
            case OwnerGone():
                end.console_gone()  # sat down (if standing) and seated, as on a signal
            case Estop():
                loop.request_emergency_stop(EStopSource.CONSOLE, "console")
            case Reset():
                loop.post(loop.reset_emergency_stop)
            case Arm():
                loop.post(loop.arm)
            case Disarm():
                loop.post(loop.disarm)
            case SetCeiling(channel=channel, ceiling_ma=ceiling_ma):
                loop.post(loop.set_ceiling, channel, ceiling_ma)
            case Status():
                loop.post(status)
            case Press():
                press(cmd)

    def press(cmd: Press) -> None:
        # Stamped with when it was pressed (the sender's clock, the same
        # monotonic clock on one host), not when it was read: a press that
        # waited in the pipe while this process was stopped is old and never
        # acts (control.input_age); its release is due hold_s after the press.
        now = loop.now_s()
        sent_ns = cmd.t_host_ns
        t = now if sent_ns is None else now - max(0, time.monotonic_ns() - sent_ns) / 1e9
        loop.press(RawInput(t, cmd.handle, cmd.control, True))
        released = t + cmd.hold_s
        timer = threading.Timer(
            max(0.0, released - now),
            lambda: loop.press(RawInput(released, cmd.handle, cmd.control, False)),
        )
        timer.daemon = True
        timer.start()

    bench = bench_forces(stim)
    sensors: Any = None  # hal.lsl_sensors.BenchSensors
    stim.on_pulse(
        lambda p: ipc.send(wire.Pulse(
            channel=p.channel, current_ma=p.current_ma,
            t_device_us=p.device_time_us, t_host_ns=p.host_rx_ns,
        ))
    )  # fmt: skip
    try:
        # LSL sources first: resolving them takes seconds, and once the
        # session is open the loop must be ticking (its heartbeat with it).
        try:
            sensors, emg_lsl = _open_lsl_sources(args)
        except RuntimeError as exc:  # an LSL sensor or amplifier not found
            ipc.send(wire.Error(str(exc)))
            return 3
        try:
            loop.program_device()
        except ValueError as exc:  # e.g. standing on a RehaStim 2 without the flag
            ipc.send(wire.Error(str(exc), cause="refused"))
            ipc.flush()
            return 4
        except CommandRejected as exc:  # e.g. a device in local mode
            ipc.send(wire.Error(refusal_words(exc, args.link), cause="refused"))
            ipc.flush()
            return 4
        if args.emg:
            try:
                _start_emg(stim, loop, plans, args.emg, args.emg_rate_hz, ipc, emg_lsl)
            except Refused as exc:  # a device with no suppressor (the RehaStim 2)
                ipc.send(wire.Error(emg_refusal_words(exc, args.emg, args.link), cause="refused"))
                ipc.flush()
                return 4
        controller = _standing_controller(args, patient, loop, sensors, bench, stim)
        lsl = _lsl(stim, loop, patient.patient_id, args.link) if args.lsl else None
        ipc.send(
            wire.Ready(
                realtime=realtime,
                link=args.link,
                patient=patient.patient_id,
                channels={
                    p.channel: {
                        "role": p.role,
                        "ceiling_ma": p.ceiling_ma,
                        "pulse_width_us": p.pulse_width_us,
                        "frequency_hz": p.frequency_hz,
                    }
                    for p in plans
                },
                bench_force=bench is not None,
                allow_no_fallback=args.allow_no_fallback,
                lsl=args.lsl,
                sensors=args.sensors,
                controller=controller,
            )
        )
        ipc.serve(handle)
        loop.event_listeners.append(
            lambda ev: ipc.send(
                wire.Event(
                    ev["t_s"],
                    ev["kind"],
                    ev["detail"],
                    channel=ev.get("channel"),
                    notice=ev.get("notice"),
                )
            )
        )
        end.say = lambda text: ipc.send(wire.Event(round(loop.now_s(), 4), EventKind.SESSION, text))
        next_telemetry_ns = 0

        def each_tick(h: HostLoop) -> bool:
            # Telemetry, LSL and the sensors never stand between a signal
            # and the sit-down: whatever fails is logged, end.step runs.
            try:
                _telemetry(h)
            except Exception:
                telemetry_guard.failed()
            return end.step(h)

        telemetry_guard = GuardLog(log, "telemetry")

        def _telemetry(h: HostLoop) -> None:
            nonlocal next_telemetry_ns
            now = time.monotonic_ns()
            if lsl is not None:
                lsl.tick(h, stim)
            if now >= next_telemetry_ns:
                next_telemetry_ns = now + TELEMETRY_PERIOD_NS
                forces = bench() if bench is not None else None
                extra = sensors.read() if sensors is not None else {}
                ipc.send(
                    wire.Telemetry(
                        t_s=round(h.now_s(), 4),
                        t_host_ns=now,
                        t_device_us=clock.estimate_us(now),
                        state=h.state.value,
                        steps=h.fsm.steps,
                        latched=h.supervisor.latched,
                        commanded_ma=dict(h.commanded_ma),
                        reported_ma={c: r.current_ma for c, r in stim.channel_reports.items()},
                        force_n=extra.pop("force_n", forces),
                        device_alive=stim.device_alive,
                        device_state=(
                            stim.device_state.name if stim.device_state is not None else None
                        ),  # DISARMED is 0: falsy
                        battery=(
                            "critical"
                            if h.view.battery_critical
                            else "low"
                            if h.view.battery_low
                            else "ok"
                        ),
                        battery_time_left_min=h.view.battery_time_left_min,
                        stance=h.stance.status() if h.stance is not None else None,
                        knee_flexion_deg=extra.get("knee_flexion_deg"),
                        sensor_age_s=extra.get("sensor_age_s"),
                        handle_load_n=handle_load_n(stim),
                    )
                )

        stats = loop.run(until=each_tick)
        loop.settle(1.0)
        try:
            ended = _leave(stim, loop)
        except LinkError as exc:  # the account is still given, the link still closed
            ended = f"ending failed on the link ({exc}); check the patient"
        if end.owner_gone:
            # Nobody reads the pipe any more: the account goes to the loop's
            # log (its stderr, the session's loop-*.log file), which outlives
            # the console.
            log.warning("the console is gone: the session ended (%s)", ended)
        ipc.send(
            wire.Done(
                stats=stats.summary(),
                worst=stats.worst(),
                ipc_dropped=ipc.dropped,
                ended=ended,
                reason=end.why,
                sat_down=end.outcome == "sat down",
                inputs_dropped=loop.inputs_dropped,
            )
        )
        ipc.flush()
    finally:
        stim.close()
    return 0


def _standing_controller(
    args: argparse.Namespace,
    patient: PatientProfile,
    loop: HostLoop,
    sensors: Any,
    bench: Callable[[], dict[int, float]] | None,
    stim: AnyStimulator,
) -> str:
    """The standing controller on the sensors this session has (issue 26):
    the device's gated M-wave of each quadriceps streamed with ``--emg``,
    the goniometers of ``--sensors``; the bench's transducers only with
    ``--controller-force``; the walker's handle load cells when the device
    has reported them by now (it sends them every 20 ms from the session's
    start, and programming the device took longer). Returns what stands
    the patient, in one line."""
    emg = {int(c) for c in args.emg.split(",")} if args.emg else set()
    kinds: dict[int, list[str]] = {}
    has_handles = stim.handle_loads() is not None
    for side in ("l", "r"):
        ch = patient.by_role(f"quad_{side}").channel
        kinds[ch] = [
            k for k, has in (("emg", ch in emg), ("knee_angle", sensors is not None)) if has
        ]
        if args.controller_force and (sensors is not None or bench is not None):
            kinds[ch].append("force")
        if has_handles:
            kinds[ch].append("handle_load")
        if sensors is not None and getattr(sensors, "has_insoles", False):
            kinds[ch].append("insole_load")
    choice = stance_control_for(patient, kinds, args.controller, loop.program.limits)
    loop.stance = choice.control
    if choice.control is not None and (sensors is not None or bench is not None or has_handles):
        loop.stance_sensors = functools.partial(
            _stance_readings, sensors, bench, stim if has_handles else None
        )
    return choice.summary


def _stance_readings(
    sensors: Any, bench: Callable[[], dict[int, float]] | None, stim: AnyStimulator | None = None
) -> list[StanceReading]:
    """The goniometers', transducers' and handle load cells' latest
    readings, if fresh: a stream that stopped delivers nothing (the
    controller's dropout)."""
    out: list[StanceReading] = []
    if stim is not None:
        handles = handle_reading(stim)
        if handles is not None:
            out.append(handles)
    if sensors is not None:
        reading = sensors.read()
        age = reading.get("sensor_age_s")
        if age is not None and age <= SENSOR_FRESH_S:
            for side, deg in reading.get("knee_flexion_deg", {}).items():
                out.append(KneeReading(side, float(deg)))
            for ch, force in reading.get("force_n", {}).items():
                out.append(ForceReading(int(ch), float(force)))
            for side, load in reading.get("insole_load_n", {}).items():
                out.append(InsoleReading(side, float(load)))
    elif bench is not None:
        out.extend(ForceReading(ch, force) for ch, force in bench().items())
    return out


def _leave(stim: AnyStimulator, loop: HostLoop) -> str:
    """How the session ends, said in the record: seated, the device finishes
    its sit-down and is disarmed; standing (a stop asked for while he
    stands), the device's own fallback takes him (hold, then a controlled
    sit-down): the host never just goes quiet."""
    # The record never claims what the device did not confirm: a device that
    # stopped answering may still be stimulating a standing patient.
    lost = "device lost: no sit-down or disarm confirmed by the device; check the patient"
    if loop.state is not WalkerState.STANDBY:
        alive = stim.device_view().alive
        stim.hand_over()
        return "handed over to the device's fallback while standing" if alive else lost

    # The device finishes a sit-down at its own rate before it is seated; a
    # device silent for a moment (a loaded machine) may still answer in time.
    def seated() -> bool:
        view = stim.device_view()
        return view.alive and says_seated(view)

    if not wait_until(seated, loop.program.limits.min_sit_down_s + 1.0, 0.02):
        view = stim.device_view()
        if not view.alive:
            return lost
        return f"sit-down not confirmed (device phase {view.phase}); check the patient"
    try:
        stim.disarm()
    except LinkError as exc:
        return f"seated; disarm not acknowledged ({exc})"
    return "seated and disarmed"


def _open_lsl_sources(args: argparse.Namespace) -> tuple[Any, Any]:
    """The bench sensors and the EMG amplifier asked for, opened side by side
    (hal.lsl_sensors.open_side_by_side): (None, None) for those not asked."""
    openers: list[Callable[[], Any]] = []
    if args.sensors:
        openers.append(functools.partial(_open_sensors, args.sensors))
    if args.emg_lsl:
        openers.append(functools.partial(_open_emg_lsl, args.emg, args.emg_lsl))
    if not openers:
        return None, None
    from hal.lsl_sensors import open_side_by_side  # pylsl only when asked

    opened = iter(open_side_by_side(openers, lambda source: source.close()))
    sensors = next(opened) if args.sensors else None
    emg_lsl = next(opened) if args.emg_lsl else None
    return sensors, emg_lsl


def _open_sensors(spec: str) -> Any:
    from hal.lsl_sensors import BenchSensors  # pylsl only when asked

    return BenchSensors.open(spec)


def _open_emg_lsl(channels_arg: str | None, stream: str) -> Any:
    from hal.lsl_emg import LslEmgSource  # pylsl only when asked

    if not channels_arg:
        raise RuntimeError("--emg-lsl needs --emg CH[,CH]: the channel of each stream column")
    return LslEmgSource([int(c) for c in channels_arg.split(",")], name=stream)


def _lsl(stim: AnyStimulator, loop: HostLoop, patient: str, address: str) -> Any:
    from stimulator.runtime.lsl_publisher import attach_lsl  # pylsl only when asked

    return attach_lsl(stim, loop, patient=patient, address=address)


TELEMETRY_PERIOD_NS = 50_000_000  # 20 Hz: the pulse rate of the default programs


class _DeviceClock:
    """Host monotonic time -> device microseconds, from the latest pulse
    report (its device stamp and when it arrived): good to the link latency,
    and marked as an estimate in the record."""

    def __init__(self) -> None:
        self._pair: tuple[int, int] | None = None

    def on_pulse(self, ev: Any) -> None:
        self._pair = (int(ev.device_time_us), int(ev.host_rx_ns))

    def estimate_us(self, host_ns: int) -> int | None:
        if self._pair is None:
            return None
        device_us, rx_ns = self._pair
        return device_us + (host_ns - rx_ns) // 1000


def _start_emg(
    stim: AnyStimulator,
    loop: HostLoop,
    plans: list[ChannelPlan],
    channels_arg: str,
    rate_hz: int,
    ipc: StdioIpc,
    lsl_source: Any = None,
) -> None:
    def record(b: EmgBlock) -> None:
        ipc.send(
            wire.Emg(
                channel=b.channel,
                t0_s=b.t0_s,
                sample_rate_hz=b.sample_rate_hz,
                samples_mv=b.samples_mv,  # listed by the IPC writer, not here
            )
        )

    attach_emg(
        stim,
        loop,
        plans,
        [int(c) for c in channels_arg.split(",")],
        rate_hz,
        lsl_source,
        on_feature=lambda f: ipc.send(_mwave(f)),
        on_block=record,
    )


def _mwave(f: MWaveFeature) -> wire.Mwave:
    num = wire.finite_or_none
    return wire.Mwave(
        channel=f.channel,
        t_s=f.t_s,
        valid=f.valid,
        reason=f.reason,
        ptp_mv=num(f.ptp_mv),
        latency_ms=num(f.latency_ms),
        duration_ms=num(f.duration_ms),
        area_mv_ms=num(f.area_mv_ms),
        ptp_norm=None if f.ptp_norm is None else num(f.ptp_norm),
        fatigue_index=None if f.fatigue_index is None else num(f.fatigue_index),
        force_ratio=None if f.force_ratio is None else num(f.force_ratio),
        force_ratio_sd=None if f.force_ratio_sd is None else num(f.force_ratio_sd),
    )


if __name__ == "__main__":
    # A process of its own: its warnings reach whoever reads its stderr (the
    # bench engineer's terminal under ``fes bench --link``) one line each, as
    # the ``fes`` command's do; a guard's traceback there was a loaded HIL
    # run's failure (stop 37). The console, which keeps the stderr in a log
    # file, asks for the tracebacks (stimulator/console/loop_process.py).
    from stimulator.safe_output import log_to_terminal

    log_to_terminal()
    exit_with(main())
