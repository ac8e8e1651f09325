"""``fes bench SCRIPT --link ADDR --pulses SOURCE``: the hardware-in-the-loop
bench against any stimulator. The host loop (its own process) drives the
device at ADDR; a bench plant process (``sim.bench_plant``) turns the pulses
the device *delivered*, as SOURCE says, into muscle forces and knee angles;
the walker script is played as the patient would press it; the report checks
the device from the pulses (``stimulator.benches.bench_checks``).

SOURCE: ``pulsesync`` (the device's own reports: trusting the device),
``lsl:STREAM`` (a pulse marker stream from a capture, on the LSL clock),
``capture:PATH`` (a sampled current signal from a DAQ or sound card, live or
recorded). A bench that checks a device uses a capture."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any, Generic, TypeVar

from control import ipc_commands as ipc
from control.channel_plan import ChannelPlan, device_safety_config
from control.ipc_commands import Arm, Estop, Press, Stop, encode_command
from control.program import WalkingProgram
from hal import bench_messages as bench_msg
from hal import ipc_messages as wire
from hal.deadline import Deadline
from hal.profile import HardwareProfile
from hal.protocol import Control, Handle
from hal.walker import WalkerScript
from stimulator.benches.bench_checks import (
    Alignment,
    Check,
    Command,
    FallbackExpectation,
    Pulse,
    align,
    device_to_host,
    fallback_not_cut,
    run_checks,
)
from stimulator.prescription.patient import PatientProfile, channel_plans

READY_S = 30.0
ARM_S = 5.0
END_MARGIN_S = 3.0
WATCH_AFTER_S = 1.0  # after a cut has ended the walk (seated again)


log = logging.getLogger(__name__)
M = TypeVar("M", bound=wire.Typed)


class _Lines(Generic[M]):
    """A child's stdout as its messages (``vocabulary``), read on a thread;
    a line that is not one is logged, counted and dropped."""

    def __init__(self, stream: IO[str], vocabulary: wire.Vocabulary[M], who: str) -> None:
        self.q: queue.Queue[M] = queue.Queue()
        self.all: list[M] = []
        self.malformed = 0
        self._vocabulary, self._who = vocabulary, who
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream: IO[str]) -> None:
        for line in stream:
            try:
                self.q.put(self._vocabulary.decode(line))
            except wire.IpcMessageError as exc:
                self.malformed += 1
                log.warning("dropped a line from %s: %s", self._who, exc)

    def drain(self) -> list[M]:
        got = []
        while True:
            try:
                msg = self.q.get_nowait()
            except queue.Empty:
                break
            self.all.append(msg)
            got.append(msg)
        return got

    def wait(self, kinds: tuple[type[M], ...], timeout_s: float) -> M | None:
        """The first message of one of ``kinds`` (a ready or an error), or None."""
        deadline = Deadline(timeout_s)
        while not deadline.expired:
            for msg in self.drain():
                if isinstance(msg, kinds):
                    return msg
            time.sleep(0.01)
        return None


def _wait_event(lines: _Lines[wire.Message], detail: str, timeout_s: float) -> bool:
    deadline = Deadline(timeout_s)
    while not deadline.expired:
        for msg in lines.drain():
            if isinstance(msg, wire.Event) and msg.detail == detail:
                return True
        time.sleep(0.01)
    return False


def _send(proc: subprocess.Popen[str], msg: bench_msg.ToPlant) -> None:
    with contextlib.suppress(BrokenPipeError, OSError, ValueError):
        assert proc.stdin is not None
        proc.stdin.write(wire.encode(msg))
        proc.stdin.flush()


def _command(proc: subprocess.Popen[str], cmd: ipc.Command) -> None:
    with contextlib.suppress(BrokenPipeError, OSError, ValueError):
        assert proc.stdin is not None
        proc.stdin.write(encode_command(cmd))
        proc.stdin.flush()


def run(
    script: WalkerScript,
    report_path: Path,
    link: str,
    pulses: str,
    paths: tuple[Path, Path, Path],
    hardware: HardwareProfile,
    patient: PatientProfile,
    program: WalkingProgram,
    png: bool = False,
    cut: tuple[float, float] | None = None,
    estop_at_s: float | None = None,
    insoles: bool = False,
) -> int:
    hw_path, patient_path, program_path = paths
    plans = channel_plans(patient)
    roles = ",".join(f"{p.role}={p.channel}" for p in plans if p.role != "none")
    quads = [str(p.channel) for p in plans if p.role.startswith("quad")]
    # A prefix of our own: two benches on one network do not read each other.
    prefix = f"fes-bench-{os.getpid()}"
    bench = subprocess.Popen(
        [sys.executable, "-m", "sim.bench_plant", "--pulses", pulses, "--roles", roles,
         "--publish", prefix, *(["--insoles"] if insoles else [])],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert bench.stdout is not None
    bench_lines = _Lines(bench.stdout, bench_msg.FROM_PLANT, "the bench plant")
    loop: subprocess.Popen[str] | None = None
    loop_lines: _Lines[wire.Message] | None = None
    try:
        b_ready = bench_lines.wait((bench_msg.PlantReady, bench_msg.PlantError), READY_S)
        if not isinstance(b_ready, bench_msg.PlantReady):
            why = b_ready.detail if isinstance(b_ready, bench_msg.PlantError) else "did not start"
            print(f"fes bench: the bench plant: {why}", file=sys.stderr)
            return 3
        # The host reads the rig's sensors as it would a lab's amplifiers.
        sensors = ["--sensors", f"lsl:{prefix}"]
        if quads:
            sensors += ["--emg", ",".join(quads), "--emg-lsl", f"{prefix}-emg"]
        loop = subprocess.Popen(
            [sys.executable, "-m", "stimulator.runtime.loop_main", "--link", link, "--hardware",
             str(hw_path), "--patient", str(patient_path), "--program", str(program_path),
             *sensors],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert loop.stdout is not None
        loop_lines = _Lines(loop.stdout, wire.LOOP, "the host loop")
        l_ready = loop_lines.wait((wire.Ready, wire.Error), READY_S)
        if not isinstance(l_ready, wire.Ready):
            why = l_ready.detail if isinstance(l_ready, wire.Error) else "did not start"
            print(f"fes bench: the host loop: {why}", file=sys.stderr)
            return 3
        print(f"bench: host loop on {link}, pulses from {pulses} ({b_ready.clock} clock)")
        print(f"bench: {l_ready.controller}")
        # The script's times are from arming, as on the device's walker units.
        _command(loop, Arm())
        if not _wait_event(loop_lines, "armed", ARM_S):
            print(f"fes bench: the stimulator on {link} did not arm", file=sys.stderr)
            return 3
        events = _play(script, loop, bench, loop_lines, bench_lines, pulses, plans, cut, estop_at_s)
        _command(loop, Stop())
        deadline = Deadline(15)
        while not deadline.expired and loop.poll() is None:
            _relay(loop_lines, bench_lines, bench, pulses, plans)
            time.sleep(0.02)
    finally:
        for proc in (loop, bench):
            if proc is not None and proc.poll() is None:
                with contextlib.suppress(OSError):
                    os.kill(proc.pid, signal.SIGCONT)
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
        if loop_lines is not None:
            loop_lines.drain()
        bench_lines.drain()
    assert loop_lines is not None
    report = _report(
        script,
        loop_lines.all,
        bench_lines.all,
        b_ready.clock,
        plans,
        hardware,
        program,
        events,
        b_ready.width_resolution_us,
    )
    report["controller"] = l_ready.controller
    # Lines a reader could not read (logged as they came): a message the
    # report counted nowhere.
    report["lines_dropped"] = {"host": loop_lines.malformed, "rig": bench_lines.malformed}
    report_path.parent.mkdir(parents=True, exist_ok=True)
    report_path.write_text(json.dumps(report, indent=1))
    # Everything both processes said, for whoever checks the report's figures.
    record = report_path.with_suffix(".record.jsonl")
    with record.open("w") as out:
        for source, msgs in (("host", loop_lines.all), ("rig", bench_lines.all)):
            for msg in msgs:
                out.write(json.dumps({"from": source, **wire.fields_of(msg)}) + "\n")
    if not report["independent_capture"]:
        print("  (pulsesync: the device's own reports; a capture is what checks delivery)")
    for check in report["device_checks"]:
        print(f"  {'pass' if check['passed'] else 'FAIL'}  {check['name']}: {check['measured']}")
    walk = report["walk"]
    cap, dev = report["alignment"]["capture_to_device"], report["alignment"]["device_to_host"]
    print(
        f"steps {walk['steps']}/{walk['expected_steps']}, final state {walk['final_state']}, "
        f"max knee flexion {walk['max_knee_flexion_deg']:g} deg, "
        f"{'completed' if walk['completed'] else 'NOT completed'}"
    )
    print(
        f"clocks: capture {cap['rate_ppm']:+g} ppm vs the device, residual {cap['residual_ms']} ms"
        f" ({cap['pairs']} pulse pairs); device {dev['rate_ppm']:+g} ppm vs the host, transit "
        f"spread {dev['transit_spread_ms']} ms"
    )
    print(f"wrote {report_path} and {record.name}")
    if png:
        _plot(report, report_path.with_suffix(".png"))
        print(f"wrote {report_path.with_suffix('.png')}")
    ok = all(c["passed"] for c in report["device_checks"]) and walk["completed"]
    return 0 if ok else 1


def _play(
    script: WalkerScript,
    loop: subprocess.Popen[str],
    bench: subprocess.Popen[str],
    loop_lines: _Lines[wire.Message],
    bench_lines: _Lines[bench_msg.FromPlant],
    pulses: str,
    plans: list[ChannelPlan],
    cut: tuple[float, float] | None,
    estop_at_s: float | None,
) -> dict[str, float]:
    """Press the script's controls on time, relay the loop's state (and, for
    ``pulsesync``, the device's pulses) to the bench plant; return the host
    times of the scenario's own events."""
    t0 = time.monotonic()
    presses = sorted(script.events, key=lambda e: e.t_s)
    done: dict[str, float] = {"start_s": t0}
    stopped = False
    state: str | None = None
    end = t0 + script.duration_s + END_MARGIN_S
    while True:
        now = time.monotonic() - t0
        # The script played and settled, the patient seated: nothing more
        # to see (the margin is for a sit-down still under way).
        if not presses and now >= script.duration_s and state == "STANDBY":
            break
        # Due presses before the end is looked at: a bench held up past its
        # end (a starved process; stop 43's loaded run) still presses what
        # the script had left, late, and the end moves with it, so the host
        # is not stopped with the patient standing for a press never made.
        while presses and presses[0].t_s <= now:
            ev = presses.pop(0)
            # When it was pressed (now, by the bench standing in for the
            # patient): one that then waits in the pipe of a stopped host
            # is old when the host reads it, and never acts.
            _command(loop, Press(Handle[ev.handle.upper()], Control[ev.control.upper()],
                                 ev.hold_s, time.monotonic_ns()))  # fmt: skip
            end = max(end, time.monotonic() + script.duration_s - ev.t_s + END_MARGIN_S)
        if time.monotonic() >= end:
            break
        if cut is not None and not stopped and now >= cut[0]:
            os.kill(loop.pid, signal.SIGSTOP)  # the host stalls: heartbeat and all
            done["cut_s"], stopped = time.monotonic(), True
            # The device's fallback sits him down; the rig does not judge it
            # as standing (the fallback check on the outputs does).
            _send(bench, bench_msg.WalkerPhase("DEVICE_FALLBACK"))
        if cut is not None and stopped and "resumed_s" not in done and now >= cut[0] + cut[1]:
            os.kill(loop.pid, signal.SIGCONT)
            done["resumed_s"] = time.monotonic()
        if estop_at_s is not None and "estop_s" not in done and now >= estop_at_s:
            _command(loop, Estop())
            done["estop_s"] = time.monotonic()
        state = _relay(loop_lines, bench_lines, bench, pulses, plans) or state
        if "resumed_s" in done and "walk_ended_s" not in done and state == "STANDBY":
            # The cut ended the walk: the host is back and he is seated (the
            # device's fallback or the host's take-over of it sat him down).
            # The patient presses no more of the script (its last run press
            # would stand him up again); the bench watches one more second.
            done["walk_ended_s"] = time.monotonic()
            presses.clear()
        if "walk_ended_s" in done and time.monotonic() - done["walk_ended_s"] >= WATCH_AFTER_S:
            break
        time.sleep(0.005)
    return done


def _relay(
    loop_lines: _Lines[wire.Message],
    bench_lines: _Lines[bench_msg.FromPlant],
    bench: subprocess.Popen[str],
    pulses: str,
    plans: list[ChannelPlan],
) -> str | None:
    """Relay what the bench plant needs; return the walker state of the last
    telemetry line (None if there was none)."""
    widths = {p.channel: p.pulse_width_us for p in plans}
    state: str | None = None
    for msg in loop_lines.drain():
        if isinstance(msg, wire.Telemetry) and str(msg.device_state).startswith("FALLBACK"):
            _send(bench, bench_msg.WalkerPhase("DEVICE_FALLBACK"))
            state = "DEVICE_FALLBACK"
        elif isinstance(msg, wire.Telemetry):
            _send(bench, bench_msg.WalkerPhase(msg.state))
            state = msg.state
        elif isinstance(msg, wire.Pulse) and pulses == "pulsesync":
            _send(bench, bench_msg.PulseSync(msg.channel, msg.t_device_us / 1e6, msg.current_ma,
                                             widths.get(msg.channel)))  # fmt: skip
    bench_lines.drain()
    return state


def _report(
    script: WalkerScript,
    loop_msgs: list[wire.Message],
    bench_msgs: list[bench_msg.FromPlant],
    clock: str,
    plans: list[ChannelPlan],
    hardware: HardwareProfile,
    program: WalkingProgram,
    events: dict[str, float],
    resolution_us: float | None = None,
) -> dict[str, Any]:
    reports = [m for m in loop_msgs if isinstance(m, wire.Pulse)]
    # Two steps: the capture onto the device's own pulse times (free of the
    # link's jitter, so the pulses pair tightly and a clock rate shows), then
    # the device clock onto the host's through the transit's lower envelope.
    device_clock = device_to_host(
        [m.t_device_us / 1e6 for m in reports], [m.t_host_ns / 1e9 for m in reports]
    )
    device = [Pulse(m.channel, m.t_device_us / 1e6, m.current_ma, None) for m in reports]
    captured = [
        Pulse(m.channel, m.t_s, m.current_ma, m.width_us)
        for m in bench_msgs
        if isinstance(m, bench_msg.DeliveredPulse)
    ]
    commands = [
        Command(
            int(m.signals["channel"]),
            # When it was sent: the device applies it before its ack comes back.
            m.t_host_ns / 1e9 - m.rtt_ms / 1000,
            float(m.signals["current_ma"]),
            float(m.signals["pulse_width_us"]),
            float(m.signals["frequency_hz"]),
        )
        for m in loop_msgs
        if isinstance(m, wire.CommandOutcome) and m.name == "SetChannel" and m.outcome == "ack"
    ]
    if not captured or not device:
        alignment = Alignment("none (no pulses)")
    elif clock == "device":
        alignment = Alignment("the device's own reports (pulsesync)", 0.0, 1.0, 0.0, len(device))
    else:
        alignment = align(captured, device)
    pulses = [
        Pulse(p.channel, device_clock.to_host(alignment.to_host(p.t_s)), p.amplitude_ma,
              p.width_us)
        for p in captured
    ]  # fmt: skip
    period_us = round(1e6 / max(p.frequency_hz for p in plans))
    offsets = {p.channel: i * period_us // len(plans) for i, p in enumerate(plans)}
    quiet = _device_in_charge(loop_msgs)
    fallback: FallbackExpectation | None = None
    if "cut_s" in events:
        resumed = events.get("resumed_s", events["cut_s"])
        quiet.append((events["cut_s"], resumed + 1.5))
        # What the device was told to do (the configuration the host stored).
        stored = device_safety_config(plans, program, hardware)
        expect = FallbackExpectation(
            events["cut_s"],
            stored.heartbeat_timeout_ms / 1000,
            stored.grace_ms / 1000,
            stored.ramp_down_ms / 1000,
            {c.channel: c.hold_ma for c in stored.channels if c.role.is_standing},
            resumed,
        )
        # The host back before the hold began: no fallback to time.
        if resumed - events["cut_s"] >= expect.hold_starts_s + 0.5:
            fallback = expect
    limits = program.limits
    slowest = min(limits.max_rise_ma_per_s, limits.max_fall_ma_per_s)
    highest = max(p.ceiling_ma for p in plans)
    period_s = 1.0 / min(p.frequency_hz for p in plans)
    slew_window_s = min(1.0, highest / slowest + period_s)
    checks = run_checks(
        pulses, commands, hardware.bench, offsets, quiet, fallback, events.get("estop_s"),
        slew_window_s, width_min_ma=10.0, width_resolution_us=resolution_us or 0.0,
    )  # fmt: skip
    sensors = [m for m in bench_msgs if isinstance(m, bench_msg.RigSensors)]
    telemetry = [m for m in loop_msgs if isinstance(m, wire.Telemetry)]
    if fallback is not None:
        checks.append(_no_cut(pulses, fallback, hardware, plans, telemetry, events))
    done = next((m for m in loop_msgs if isinstance(m, wire.Done)), None)
    steps = max((t.steps for t in telemetry), default=0)
    final = telemetry[-1].state if telemetry else "unknown"
    flexion = max((max(s.knee_flexion_deg.values()) for s in sensors), default=0.0)
    buckled = any(any(s.buckled.values()) for s in sensors)
    expected = sum(1 for e in script.events if e.control == "swing")
    read = [t for t in telemetry if t.knee_flexion_deg]
    ages = [t.sensor_age_s for t in read if t.sensor_age_s is not None]
    mwaves = [m for m in loop_msgs if isinstance(m, wire.Mwave)]
    faulted = "cut_s" in events or "estop_s" in events
    played_until = events.get("walk_ended_s", float("inf")) - events["start_s"]
    return {
        "script": script.name,
        "walk": {
            "steps": steps,
            "expected_steps": expected,
            "final_state": final,
            "max_knee_flexion_deg": flexion,
            "buckled": buckled,
            # A cut or an e-stop ends the walk early by design: it must end
            # seated (the device's fallback or the stop), never buckled.
            "completed": final == "STANDBY" and not buckled and (faulted or steps >= expected),
            "ended": done.ended if done else None,
            # Presses older than the loop's input age (made while it was
            # stopped): dropped by the loop, never acted on.
            "inputs_dropped": done.inputs_dropped if done else None,
            # After a cut that ended the walk, the script's rest is not played.
            "presses_not_played": sum(1 for e in script.events if e.t_s > played_until),
        },
        "host_sensors": {
            "readings": len(read),
            "telemetry": len(telemetry),
            "max_age_s": max(ages, default=None),
            "mwave_features": len(mwaves),
            "mwave_valid": sum(1 for m in mwaves if m.valid),
        },
        "alignment": {
            "capture_to_device": {
                "method": alignment.method,
                "residual_ms": alignment.residual_ms,
                "pairs": alignment.pairs,
                "rate_ppm": round((1 / alignment.ratio - 1) * 1e6, 1),
            },
            "device_to_host": {
                "method": device_clock.method,
                "transit_spread_ms": device_clock.residual_ms,
                "reports": device_clock.pairs,
                "rate_ppm": round((1 / device_clock.ratio - 1) * 1e6, 1),
            },
        },
        # From the device's own reports the checks show it consistent with
        # itself, not what reached the electrodes: only a capture does.
        "independent_capture": clock != "device",
        "device_checks": [c.__dict__ for c in checks],
        "pulses": {"captured": len(captured), "device_reports": len(device)},
        "scenario": {k: round(v - events["start_s"], 3) for k, v in events.items()},
        "events": [
            {"t_s": m.t_s, "kind": m.kind, "detail": m.detail}
            for m in loop_msgs
            if isinstance(m, wire.Event)
        ],
        "sensors": [
            {k: v for k, v in wire.fields_of(s).items() if k != "type"}
            for s in sensors[:: max(1, len(sensors) // 400)]
        ],
        # What the host read of the rig's sensors, on the host clock.
        "host_sensor_trace": [
            {
                "t_s": t.t_host_ns / 1e9,
                "knee_flexion_deg": t.knee_flexion_deg,
                "force_n": t.force_n or {},
            }
            for t in read[:: max(1, len(read) // 600)]
        ],
        "host_stopped": [
            [events[k] for k in ("cut_s", "resumed_s")] if "resumed_s" in events else None
        ][0],
        "estop_s": events.get("estop_s"),
        "commands": [c.__dict__ for c in commands],
        "captured": [p.__dict__ for p in pulses[:: max(1, len(pulses) // 4000)]],
    }


def _no_cut(
    pulses: list[Pulse],
    fallback: FallbackExpectation,
    hardware: HardwareProfile,
    plans: list[ChannelPlan],
    telemetry: list[wire.Telemetry],
    events: dict[str, float],
) -> Check:
    """``fallback_not_cut`` on this run: the device's ESTOP reports (the
    bench's own ``--estop-at`` excepted: that stop is the scenario's), until
    the host's first swing after its return (the walk resumed)."""
    own_stop = events.get("estop_s", float("inf")) - IN_CHARGE_MARGIN_S
    times = [(m.t_host_ns / 1e9, m) for m in telemetry]
    stops = [t for t, m in times if m.device_state == "ESTOP" and t < own_stop]
    back = fallback.host_back_s if fallback.host_back_s is not None else fallback.cut_s
    swings = [t for t, m in times if t >= back and m.state.startswith("SWING")]
    until = min([*swings[:1], own_stop + IN_CHARGE_MARGIN_S], default=None)
    return fallback_not_cut(
        pulses,
        fallback,
        hardware.bench,
        {p.channel: 1.0 / p.frequency_hz for p in plans},
        stops,
        until if until is not None and until != float("inf") else None,
        max((t for t, _ in times), default=None),
    )


IN_CHARGE_MARGIN_S = 0.3


def _device_in_charge(loop_msgs: list[wire.Message]) -> list[tuple[float, float]]:
    """Host-time spans where the device runs its own programme (its fallback,
    an e-stop, a session the host handed over or lost), from the host's
    20 Hz telemetry: the host's commands say nothing of the outputs there."""
    spans: list[tuple[float, float]] = []
    start: float | None = None
    last = 0.0
    for m in loop_msgs:
        if not isinstance(m, wire.Telemetry):
            continue
        t = m.t_host_ns / 1e9
        device_runs = bool(m.latched) or str(m.device_state).startswith(
            ("FALLBACK", "ESTOP")
        )  # FALLBACK_HOLD, FALLBACK_RAMP
        if device_runs and start is None:
            start = t
        elif not device_runs and start is not None:
            spans.append((start - IN_CHARGE_MARGIN_S, t + IN_CHARGE_MARGIN_S))
            start = None
        last = t
    if start is not None:
        spans.append((start - IN_CHARGE_MARGIN_S, last + IN_CHARGE_MARGIN_S))
    return spans


def _plot(report: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    t0 = min((c["t_s"] for c in report["commands"]), default=0.0)
    for ch in sorted({p["channel"] for p in report["captured"]}):
        pts = [p for p in report["captured"] if p["channel"] == ch]
        (dots,) = ax1.plot([p["t_s"] - t0 for p in pts], [p["amplitude_ma"] for p in pts], ".",
                           ms=2, label=f"ch{ch}")  # fmt: skip
        cmd = [c for c in report["commands"] if c["channel"] == ch]
        ax1.step([c["t_s"] - t0 for c in cmd], [c["current_ma"] for c in cmd], where="post",
                 lw=0.8, alpha=0.6, color=dots.get_color())  # fmt: skip
    trace = report["host_sensor_trace"]
    for side, style in (("l", "-"), ("r", "--")):
        pts = [(s["t_s"] - t0, s["knee_flexion_deg"][side]) for s in trace
               if side in s["knee_flexion_deg"]]  # fmt: skip
        ax2.plot([t for t, _ in pts], [v for _, v in pts], style, label=f"knee {side}")
    for ax in (ax1, ax2):
        if report.get("host_stopped"):
            a, b = report["host_stopped"]
            ax.axvspan(a - t0, b - t0, color="0.85", zorder=0)
        if report.get("estop_s"):
            ax.axvline(report["estop_s"] - t0, color="red", lw=1)
    if report.get("host_stopped"):
        ax1.text(report["host_stopped"][0] - t0, ax1.get_ylim()[1] * 0.95, " host stopped",
                 fontsize=8, va="top")  # fmt: skip
    ax1.set_ylabel("mA")
    ax1.legend(fontsize=7, ncol=6, loc="upper right")
    ax1.set_title(
        f"{report['script']}: delivered (dots, the capture) vs commanded (lines)", fontsize=9
    )
    ax2.set_ylabel("knee flexion (deg), as read")
    ax2.set_xlabel("s (host clock)")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
