"""One scripted walk through the fault-injecting proxy: the virtual device
(walker script played by its handle units) on one pty, the proxy between it
and a second pty, the host loop on that (``run_walk``, real time); or the
same walk on one simulated clock, the proxy's faults on a serial line in
memory (``run_walk_sim``). Scored against the device's own log.

Used by tests/test_fault_campaigns.py (a short campaign) and
bench/campaign.py (the full table)."""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from control.loop import HostLoop
from control.program import WalkingProgram
from hal.errors import CommandError
from hal.host_link import CommandRecord
from hal.profile import HardwareProfile
from hal.protocol import COMMANDS, Phase
from hal.streams import FdStream
from hal.transport import SerialFrameTransport
from hal.walker import WalkerScript
from hal.walker_core import WalkerState
from sim.device_runner import POLL_S, DeviceRunner
from sim.fault_line import FaultyLine
from sim.fault_proxy import LinkFaults, SerialFaultProxy
from sim.pty_link import open_pty, open_raw
from stimulator.clients.client import StimulatorClient
from stimulator.prescription.patient import PatientProfile, channel_plans
from stimulator.runtime.sim_time import SimTime
from tests.sim_world import START_NS, SimWorld


@dataclass
class WalkResult:
    kind: str
    rate: float
    setup_ok: bool
    walk_completed: bool
    steps: int
    final_state: str
    safe_stops: int
    commands_rejected: int
    corrupted_applied: int
    stale_applied: int
    injected: dict[str, int]
    detected: dict[str, int]
    recovered: bool
    notes: list[str] = field(default_factory=list)
    host_faults: list[str] = field(default_factory=list)

    def row(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k not in ("notes", "host_faults")}


def _same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if set(a) != set(b):
        return False
    return all(math.isclose(float(a[k]), float(b[k]), abs_tol=0.051) for k in a)


def score_commands(
    sent: list[CommandRecord], applied: list[dict[str, Any]]
) -> tuple[int, int, list[str]]:
    """(corrupted, stale) among the commands the device applied: each must be
    one the host sent (same name, sequence number and values), and they must
    come in the host's order, each at most once."""
    corrupted = stale = 0
    notes: list[str] = []
    cursor = -1
    for entry in applied:
        name, seq = entry["event"], int(entry["seq"])
        signals = {k: v for k, v in entry.items() if k not in ("t_us", "event", "seq")}
        match = next(
            (
                i
                for i in range(cursor + 1, len(sent))
                if sent[i].name == name and sent[i].seq == seq and _same(sent[i].signals, signals)
            ),
            None,
        )
        if match is not None:
            cursor = match
            continue
        earlier = any(
            s.name == name and s.seq == seq and _same(s.signals, signals)
            for s in sent[: cursor + 1]
        )
        if earlier:
            stale += 1
            notes.append(f"stale: {name} seq {seq} applied again")
        else:
            corrupted += 1
            notes.append(f"not sent by the host: {name} seq {seq} {signals}")
    return corrupted, stale, notes


def run_walk(
    kind: str,
    rate: float,
    faults: LinkFaults,
    script: WalkerScript,
    hardware: HardwareProfile,
    patient: PatientProfile,
    program: WalkingProgram,
    margin_s: float = 2.0,
) -> WalkResult:
    device_pty = open_pty()
    device = DeviceRunner(SerialFrameTransport(FdStream(device_pty.master_fd)), hardware)
    device.play_walker_script(script)
    device.start()
    proxy_fd = open_raw(device_pty.slave_path)
    host_pty = open_pty()
    proxy = SerialFaultProxy(FdStream(proxy_fd), FdStream(host_pty.master_fd), faults).start()
    sent: list[CommandRecord] = []
    walked = Walked()
    notes: list[str] = []
    host_left_us = 2**63  # the host never connected: every fallback counts
    try:
        with StimulatorClient.open(f"serial:{host_pty.slave_path}", hardware) as stim:
            stim.link.on_command(sent.append)
            loop = HostLoop(stim, channel_plans(patient), program)

            def run(h: HostLoop, until: Callable[[HostLoop], bool]) -> None:
                h.run(until=until)
                # As the host's own shutdown does: the last commands (outputs
                # to 0 mA, STANDBY) answered before the session is closed.
                h.settle(2.0)

            walked = _walk(stim, loop, script, faults, margin_s, run, notes)
            # The host leaves without disarming a seated device: its heartbeat
            # stops and the device powers down (logged as a fallback). Only
            # fallbacks while the host held the link are the walk's.
            host_left_us = device.now_us()
    except CommandError as exc:
        notes.append(f"could not connect: {exc}")
    finally:
        time.sleep(0.05)
        proxy.stop()
        device.close()
        for fd in (device_pty.slave_fd, host_pty.slave_fd, host_pty.master_fd):
            with contextlib.suppress(OSError):
                os.close(fd)
    return _scored(kind, rate, script, walked, sent, notes, host_left_us, device, proxy.counts())


def run_walk_sim(
    kind: str,
    rate: float,
    faults: LinkFaults,
    script: WalkerScript,
    hardware: HardwareProfile,
    patient: PatientProfile,
    program: WalkingProgram,
    margin_s: float = 2.0,
) -> WalkResult:
    """``run_walk`` in simulated time: the device, the line and the host on
    one clock (``tests/sim_world.py``), the proxy's faults on a serial line
    in memory (``sim.fault_line``): the same walk and the same scoring,
    deterministic for a seed, at any load."""
    # Steps of the device runner's own 1 ms loop (sim.device_runner.POLL_S),
    # each cut short to the next pulse due: the device ticks as often as the
    # real one does, and half as often as at SimTime's default step.
    clock = SimTime(START_NS, step_s=POLL_S)
    line = FaultyLine(faults, clock)
    world = SimWorld(hardware, clock=clock, line=line, seed=faults.seed)
    device = world.device
    device.play_walker_script(script)
    sent: list[CommandRecord] = []
    walked = Walked()
    notes: list[str] = []
    host_left_us = 2**63  # the host never connected: every fallback counts

    def run(h: HostLoop, until: Callable[[HostLoop], bool]) -> None:
        clock.attach_loop(h)
        try:
            # ``HostLoop.run``'s end: the first tick that finds it over.
            clock.run_until(lambda: until(h), script.duration_s + margin_s + 60.0)
        finally:
            clock.detach_loop()
        # ``settle``: the loop no longer ticks, its sender thread would go
        # on; here the clock makes the sender's calls.
        clock.run_until(lambda: not h.pipeline.run_next() and h.pipeline.idle, 2.0)
        h.settle(0.0)

    try:
        with world.open_client() as stim:
            stim.link.on_command(sent.append)
            loop = world.host_loop(stim, channel_plans(patient), program)
            walked = _walk(stim, loop, script, faults, margin_s, run, notes)
            host_left_us = device.now_us()  # as in run_walk
    except CommandError as exc:
        notes.append(f"could not connect: {exc}")
    finally:
        clock.run_for(0.05)  # run_walk's pause before the proxy stops
    return _scored(kind, rate, script, walked, sent, notes, host_left_us, device, line.counts())


@dataclass(frozen=True)
class Walked:
    """What a walk left to score, however it ran."""

    setup_ok: bool = False
    steps: int = 0
    final_state: str = "STANDBY"
    host_counters: dict[str, int] = field(default_factory=dict)
    host_faults: list[str] = field(default_factory=list)
    recovered: bool = True


def _walk(
    stim: StimulatorClient,
    loop: HostLoop,
    script: WalkerScript,
    faults: LinkFaults,
    margin_s: float,
    run: Callable[[HostLoop, Callable[[HostLoop], bool]], None],
    notes: list[str],
) -> Walked:
    """Set up, walk the script until it is over (``run`` runs the loop until
    its predicate holds, then settles it), and read what the host saw."""
    setup_ok, steps, final_state = False, 0, "STANDBY"
    try:
        loop.program_device()
        setup_ok = True
    except CommandError as exc:
        notes.append(f"set-up failed, device never armed: {exc}")
    if setup_ok:
        # The handle units play the script from the device's first accepted
        # Arm, the last step of the set-up: time the walk from here, not from
        # the loop's start (a set-up slowed by retries or a loaded machine
        # would eat the margin).
        start = loop.now_s()
        end = start + script.duration_s + margin_s
        last_press = start + max(e.t_s + e.hold_s for e in script.events)
        wanted = _expected_steps(script)

        def over(h: HostLoop) -> bool:
            # Seated again after the script's last press with every step
            # made, on the host and on the device: nothing more can happen.
            # The device's word counts: a STANDBY it refused (a 0 mA still
            # on its way) sends the host back into the sit-down, which only
            # a loop that goes on ticking finishes. Otherwise wait out the
            # script's settle time and the margin.
            t = h.now_s()
            if t >= end:
                return True
            seated = h.state is WalkerState.STANDBY and h.view.phase is Phase.STANDBY
            return seated and h.fsm.steps >= wanted and t > last_press

        run(loop, over)
        steps, final_state = loop.fsm.steps, loop.state.value
    host_faults = [e["detail"] for e in loop.events if e["kind"] == "fault"]
    recovered = True
    if faults.cuts:
        # after the last cut the host must hear the device again
        recovered = stim.wait_for(lambda s: s.device_alive, 2.0)
    return Walked(
        setup_ok, steps, final_state, stim.link.counters.snapshot(), host_faults, recovered
    )


def _scored(
    kind: str,
    rate: float,
    script: WalkerScript,
    walked: Walked,
    sent: list[CommandRecord],
    notes: list[str],
    host_left_us: int,
    device: DeviceRunner,
    proxy_counts: dict[str, dict[str, int]],
) -> WalkResult:
    """The walk scored against the device's own log and both ends' counters."""
    setup_ok, steps, final_state = walked.setup_ok, walked.steps, walked.final_state
    host_counters = walked.host_counters
    rejected = sum(1 for r in sent if r.outcome != "ack")
    log = list(device.firmware.log)
    applied = [{**e.detail, "event": e.event, "t_us": e.t_us} for e in log if e.event in COMMANDS]
    corrupted, stale, why = score_commands(sent, applied)
    notes += why
    safe_stops = sum(
        1
        for e in log
        if e.event in ("fallback_hold", "fallback_outputs_off") and e.t_us <= host_left_us
    )
    device_counters = device.counters
    injected: dict[str, int] = {}
    for direction in proxy_counts.values():
        for k, v in direction.items():
            if k != "frames":
                injected[k] = injected.get(k, 0) + v
    # Events, not bytes (garbage_bytes would count a bad frame many times).
    detected_keys = ("crc", "cobs", "length", "oversize", "unknown", "decode",
                     "duplicates", "stale", "lost_frames", "lost_heartbeats", "retries",
                     "ack_timeouts", "device_lost", "wrong_direction", "foreign",
                     "unbound", "without_session")  # fmt: skip
    detected: dict[str, int] = {}
    for source in (host_counters, device_counters):
        for k, v in source.items():
            if v and any(key in k for key in detected_keys):
                detected[k] = detected.get(k, 0) + v
    completed = setup_ok and final_state == "STANDBY" and steps >= _expected_steps(script)
    return WalkResult(
        kind, rate, setup_ok, completed, steps, final_state, safe_stops, rejected,
        corrupted, stale, injected, detected, walked.recovered, notes, walked.host_faults,
    )  # fmt: skip


def _expected_steps(script: WalkerScript) -> int:
    return sum(1 for e in script.events if e.control == "swing")


def campaign_script(steps: int = 2) -> WalkerScript:
    """Stand, ``steps`` alternating steps, sit: about 4 s with fast ramps."""
    events = [{"t_s": 0.3, "handle": "right", "control": "run"}]
    for k in range(steps):
        events.append(
            {"t_s": 1.3 + k, "handle": "left" if k % 2 == 0 else "right", "control": "swing"}
        )
    events.append({"t_s": 1.3 + steps, "handle": "right", "control": "run"})
    return WalkerScript.model_validate(
        {"schema_version": 1, "kind": "walker_script", "name": "campaign", "settle_s": 1.0,
         "events": events}
    )  # fmt: skip


def faults_of(kind: str, rate: float, seed: int = 1, cut_at_s: float | None = None) -> LinkFaults:
    data: dict[str, Any] = {"schema_version": 1, "kind": "link_faults", "seed": seed}
    if kind == "cut":
        data["cuts"] = [{"at_s": cut_at_s if cut_at_s is not None else 2.0, "duration_s": rate}]
    else:
        data[kind] = rate
    return LinkFaults.model_validate(data)
