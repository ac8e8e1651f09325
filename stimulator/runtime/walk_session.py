"""Run a scripted walker session through the host loop and report it.

The device plays the walker script (as its handle units would), the loop
runs in this process, and the report is assembled from the loop's record
and the device's own log (JSON lines): states, per-channel commanded and
device-reported current, refused inputs, faults and supervisor corrections,
simulated muscle force, loop lateness, and walker-input-to-device latency
measured on the device clock (input event -> first command applied after it).
"""

from __future__ import annotations

import functools
import json
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from control.loop import HostLoop
from control.program import WalkingProgram
from control.realtime import real_time_session
from hal.errors import CommandError
from hal.guard_log import GuardLog
from hal.profile import HardwareProfile
from stimulator.clients.client import StimulatorClient
from stimulator.prescription.limits import LimitError
from stimulator.prescription.patient import PatientProfile, StandingStrategy, channel_plans
from stimulator.record.recorder import Recorder
from stimulator.record.session_feed import SessionFeed
from stimulator.runtime.loop_main import _leave as leave
from stimulator.runtime.loop_main import _stance_readings as stance_readings
from stimulator.runtime.session_emg import attach_emg
from stimulator.runtime.session_end import EndRequest
from stimulator.runtime.stance_setup import stance_control_for

logger = logging.getLogger(__name__)
EMG_RATE_HZ = 1000  # both quadriceps on the serial link's EMG budget

ACTING = {"RUN", "SWING", "FORWARD", "BACKWARD"}


def plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


LATENCY_WINDOW_US = 300_000


def read_device_log(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a line cut by a kill: everything before it is intact
    return rows


def input_latencies_ms(log: list[dict[str, Any]]) -> list[float]:
    out = []
    applied = [r["t_us"] for r in log if r["event"] in ("SetChannel", "SetPhase")]
    j = 0
    for r in log:
        if r["event"] != "walker_input" or not r.get("pressed") or r.get("control") not in ACTING:
            continue
        while j < len(applied) and applied[j] < r["t_us"]:
            j += 1
        if j < len(applied) and applied[j] - r["t_us"] <= LATENCY_WINDOW_US:
            out.append((applied[j] - r["t_us"]) / 1000)
    return out


def percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    v = sorted(values)
    return {
        "n": len(v),
        "p50": v[len(v) // 2],
        "p99": v[min(len(v) - 1, int(0.99 * len(v)))],
        "max": v[-1],
    }


def run_session(
    address: str,
    hardware: HardwareProfile,
    patient: PatientProfile,
    program: WalkingProgram,
    duration_s: float,
    device_log: Path | None,
    progress: Callable[[str], None] = lambda s: None,
    recorder: Recorder | None = None,
    lsl: bool = False,
    end: EndRequest | None = None,
    controller: StandingStrategy | None = None,
) -> dict[str, Any]:
    """``end``: set by Ctrl-C or SIGTERM (stimulator.runtime.session_end): a standing
    patient is sat down before the session ends early. ``controller``: the
    standing controller's strategy (None: the profile's); its sensor is the
    device's gated M-wave of each quadriceps."""
    # Before the link's threads start, so they inherit it (docs/realtime.md);
    # undone when the link is closed: the caller's plots, or its next test,
    # are not real-time work.
    with (
        real_time_session() as realtime,
        StimulatorClient.open(
            address, hardware, {c.channel: c.electrode_area_cm2 for c in patient.channels}
        ) as stim,
    ):
        progress(f"real time: {', '.join(realtime)}")
        plans = channel_plans(patient)
        loop = HostLoop(stim, plans, program)
        feed = SessionFeed(recorder, stim, loop) if recorder is not None else None
        loop.program_device()
        standing = _standing_controller(stim, loop, patient, controller)
        progress(standing)
        publisher = _lsl(stim, loop, patient.patient_id, address) if lsl else None

        def show(ev: dict[str, Any]) -> None:
            if ev["kind"] in ("transition", "refused", "estop", "fault"):
                progress(f"{ev['t_s']:7.2f} s  {ev['kind']:<10} {ev['detail']}")

        loop.event_listeners.append(show)

        def until(h: HostLoop) -> bool:
            # The record (a file) and the LSL outlet never stand between a
            # Ctrl-C and the sit-down: a failure is logged, the loop goes on.
            try:
                if feed is not None:
                    feed.tick()
                if publisher is not None:
                    publisher.tick(h, stim)
            except Exception:
                record_guard.failed()
            if end is not None and end.step(h):
                return True
            return h.now_s() >= duration_s

        record_guard = GuardLog(logger, "the session record or LSL")

        stats = loop.run(until=until)
        loop.settle(1.0)
        ended = leave(stim, loop)
        counters = stim.link.counters.snapshot()
    log = read_device_log(device_log) if device_log else []
    states: list[list[Any]] = []
    for row in loop.timeline:
        if not states or states[-1][1] != row.state:
            states.append([row.t_s, row.state])
    return {
        "schema_version": 1,
        "link": address,
        "duration_s": duration_s,
        "ended": ended,
        "interrupted": end.why if end is not None else None,
        "sat_down_first": end is not None and end.outcome == "sat down",
        "steps": loop.fsm.steps,
        "final_state": loop.state.value,
        "controller": standing,
        "stance_control": loop.stance.status() if loop.stance is not None else None,
        "states": states,
        "timeline": [
            {
                "t_s": r.t_s,
                "state": r.state,
                "commanded_ma": r.commanded_ma,
                "reported_ma": r.reported_ma,
            }
            for r in loop.timeline
        ],
        "refused": [e for e in loop.events if e["kind"] == "refused"],
        "faults": [e for e in loop.events if e["kind"] in ("fault", "estop", "stuck")],
        "supervisor": [e for e in loop.events if e["kind"] == "supervisor"],
        "events": list(loop.events),
        "device": {
            "fallbacks": [r for r in log if r["event"].startswith(("fallback", "host_link"))],
            "plant_force_n": [r for r in log if r["event"] == "plant_force_n"],
            "nacks": [r for r in log if r["event"] == "nack"],
        },
        "timing": {
            "loop": stats.summary(),
            "input_to_device_ms": percentiles(input_latencies_ms(log)),
        },
        "link_counters": counters,
    }


def _standing_controller(
    stim: StimulatorClient,
    loop: HostLoop,
    patient: PatientProfile,
    strategy: StandingStrategy | None,
) -> str:
    """The standing controller on the device's gated M-waves of both
    quadriceps, if the device streams EMG at a rate the link carries, and on
    the walker's handle load cells if the device has reported them by now (it
    sends them every 20 ms from the session's start, and programming the
    device took longer); what stands the patient, in one line."""
    quads = [patient.by_role(f"quad_{side}").channel for side in ("l", "r")]
    kinds: dict[int, list[str]] = {ch: [] for ch in quads}
    if strategy != "off":
        try:
            attach_emg(stim, loop, channel_plans(patient), quads, EMG_RATE_HZ)
            kinds = {ch: ["emg"] for ch in quads}
        except (LimitError, CommandError) as exc:
            logger.warning("no EMG for the standing controller: %s", exc)
    has_handles = stim.handle_loads() is not None
    if has_handles:
        kinds = {ch: [*k, "handle_load"] for ch, k in kinds.items()}
    choice = stance_control_for(patient, kinds, strategy, loop.program.limits)
    loop.stance = choice.control
    if choice.control is not None and has_handles:
        # The console loop's reading of the sensors, with the handles alone.
        loop.stance_sensors = functools.partial(stance_readings, None, None, stim)
    return choice.summary


def _lsl(stim: StimulatorClient, loop: HostLoop, patient: str, address: str) -> Any:
    from stimulator.runtime.lsl_publisher import attach_lsl  # pylsl only when asked

    return attach_lsl(stim, loop, patient=patient, address=address)


def plot_session(report: dict[str, Any], path: Path, roles: dict[int, str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = report["timeline"]
    t = [r["t_s"] for r in rows]
    forces = report["device"]["plant_force_n"]
    fig, axes = plt.subplots(3 if forces else 2, 1, figsize=(10, 8), sharex=False, squeeze=False)
    ax = axes[0, 0]
    names = ["STANDBY", "STAND_UP", "STANCE", "SWING_LEFT", "SWING_RIGHT", "SIT_DOWN"]
    ax.step(t, [names.index(r["state"]) for r in rows], where="post")
    ax.set_yticks(range(len(names)), names)
    ax.set_title(f"walker session: {plural(report['steps'], 'step')}")
    ax = axes[1, 0]
    for ch, role in sorted(roles.items()):
        (line,) = ax.plot(t, [r["commanded_ma"].get(ch, 0) for r in rows], label=f"{role} cmd")
        ax.plot(t, [r["reported_ma"].get(ch, 0) for r in rows], ":", color=line.get_color())
    ax.set(ylabel="current (mA)", xlabel="host time (s)")
    ax.legend(ncol=3, fontsize=8, loc="upper right")
    if forces:
        ax = axes[2, 0]
        t0 = forces[0]["t_us"]
        for ch, role in sorted(roles.items()):
            if role.startswith("quad"):
                ax.plot(
                    [(f["t_us"] - t0) / 1e6 for f in forces],
                    [f.get(f"ch{ch}", 0) for f in forces],
                    label=f"{role} force",
                )
        ax.set(ylabel="simulated force (N)", xlabel="device time from first report (s)")
        ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
