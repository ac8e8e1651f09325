"""One stand of ``fes evaluate`` through the product (issue 26, item 2): the
virtual stimulator whose patient is the evaluation's standing rig, the
product's ``HostLoop`` with its ``StanceControl`` set up from the strategy,
the ``HostLink`` and command pipeline, all on one simulated clock
(``stimulator.runtime.sim_time.SimTime``) over an in-memory link.

The harness here does what the clinic and the world do, nothing of the
loop's: it scripts the walker (stand up, then hold), moves the load
(``disturbances``) and loads the knees after ``warmup_s``, hands the
goniometer's (and a bench transducer's) readings to the loop as its sensor
input, and scores the truth the rig reports per pulse period exactly as
``stimulator.evaluate.evaluation.run_stand`` does.

The fixed-level baselines are what they are in the product: programme
levels (``open_loop_max``: the ceiling, ``open_loop_80pct``: 0.8 x it),
no controller. The rig is reached through the bench
(``StandingBench.device``), so nothing here imports sim/."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from control.channel_plan import ChannelPlan
from control.controller_notices import NoticeKind
from control.loop import HostLoop
from control.program import load_program
from control.stance_control import (
    BenchTruth,
    ControlledQuad,
    ForceReading,
    KneeReading,
    StanceControl,
    StanceReading,
)
from control.standing import SensorFrame, StandingController
from hal.auth import VIRTUAL_DEVICE_KEY
from hal.config_loader import load_model
from hal.events import EventKind
from hal.host_link import HostLink
from hal.memory_transport import MemoryBus, MemoryTransport
from hal.profile import HardwareProfile
from hal.protocol import Control, Handle
from hal.walker import RawInput, ScriptedSource
from stimulator.clients.client import StimulatorClient, timing_from_profile
from stimulator.defaults import DEFAULT_HARDWARE, DEFAULT_PROGRAM
from stimulator.evaluate.evaluation import (
    Calibration,
    LoadSchedule,
    StandResult,
    StandScore,
    StandStrategy,
    controllers_for,
    nominal_leg,
    scenario_rig,
    stand_seed,
    strategy_for,
)
from stimulator.evaluate.evaluation_baselines import EvalStrategy, Oracle
from stimulator.evaluate.evaluation_config import EvaluationScenario
from stimulator.evaluate.yardstick_quad import YardstickQuad
from stimulator.runtime.sim_time import MAX_IDLE_STEP_S, STEP_S, SimTime

# Far from 0, as a host's monotonic clock is (tests/sim_world.py).
START_NS = 1_000_000_000_000
# The device's channels of the two quadriceps.
QUAD_CHANNELS = (1, 2)
PERONEAL_CHANNELS = (3, 4)
PERONEAL_CEILING_MA = 120.0
PERONEAL_WIDTH_US = 200
STAND_PRESS_S = 0.1  # the walker's stand-up press
CHUNK_S = 0.5  # simulated time between looks at the knees
TRACE_EVERY = 2  # periods between trace samples (as run_stand)
PROGRAMME_LEVELS: dict[str, float] = {"open_loop_max": 1.0, "open_loop_80pct": 0.8}
PROGRAMME_MIN_MA = 60.0  # the programme's min_stance_ma: no stance level below it
# Yardsticks the stance control runs where a controller would (yardstick_quad).
YARDSTICKS = ("oracle", "clinician")


class PeriodLike(Protocol):
    t_s: float
    currents_ma: tuple[float, float]
    step: Any  # sim.bench_muscle.RigStep


class StandingDeviceLike(Protocol):
    def step(self, wait_s: float = 0.0) -> bool: ...
    def next_pulse_in_s(self) -> float: ...
    def next_due_in_s(self) -> float: ...
    def input_waiting(self) -> bool: ...
    def take_periods(self) -> Sequence[PeriodLike]: ...


class DeviceBench(Protocol):
    def device(
        self,
        rig: Any,
        transport: MemoryTransport,
        hardware: HardwareProfile,
        clock_ns: Callable[[], int],
        channels: tuple[int, int],
        before_period: Callable[[float], None],
    ) -> StandingDeviceLike: ...


@dataclass
class LoopStand:
    """A stand's world: the clock, the device, the product's loop."""

    clock: SimTime
    device: StandingDeviceLike
    loop: HostLoop
    stim: StimulatorClient
    stance: StanceControl | None


def stand_level_ma(ceiling_ma: float, fraction: float) -> float:
    """A programme level on the device's 0.1 mA grid."""
    return round(fraction * ceiling_ma, 1)


def build_stand(
    sc: EvaluationScenario,
    bench: DeviceBench,
    rig: Any,
    stance_ma: float,
    quads: list[ControlledQuad] | None,
    strategy: str,
    before_period: Callable[[float], None],
    step_s: float,
    idle_step_s: float | None = MAX_IDLE_STEP_S,
) -> LoopStand:
    """The device with ``rig`` as its patient, a host link to it and the
    product's loop, programmed and seated; ``quads`` None: the programme's
    levels stand the patient."""
    stim_cfg = sc.stimulation
    hardware = load_model(HardwareProfile, DEFAULT_HARDWARE)
    clock = SimTime(START_NS, step_s, idle_step_s)
    bus = MemoryBus()
    device = bench.device(rig, bus.device, hardware, clock, QUAD_CHANNELS, before_period)
    clock.attach_device(device)
    transport = bus.attach_host()
    link = HostLink(
        transport, timing_from_profile(hardware), clock=clock, pairing_key=VIRTUAL_DEVICE_KEY
    )
    link.start(connect=False, heartbeat_thread=False, receiver_thread=False)
    clock.attach_link(link, transport)
    stim = StimulatorClient.over(link, hardware, None, 2.0, "sim-time")
    plans = [
        ChannelPlan(
            ch,
            role,
            stim_cfg.ceiling_ma,
            round(stim_cfg.pulse_width_us),
            stim_cfg.frequency_hz,
            stance_ma,
        )
        for ch, role in zip(QUAD_CHANNELS, ("quad_l", "quad_r"), strict=True)
    ] + [
        # The walker's stepping map needs them; the stand never swings.
        ChannelPlan(ch, role, PERONEAL_CEILING_MA, PERONEAL_WIDTH_US, stim_cfg.frequency_hz)
        for ch, role in zip(PERONEAL_CHANNELS, ("peroneal_l", "peroneal_r"), strict=True)
    ]
    base = load_program(str(DEFAULT_PROGRAM))
    program = base.model_copy(
        update={
            "stand_up": base.stand_up.model_copy(
                update={
                    "ramp_s": min(base.stand_up.ramp_s, sc.standing.warmup_s / 2),
                    "roles": ["quad_l", "quad_r"],
                }
            ),
            "stance": base.stance.model_copy(
                update={"current_ma": {"quad_l": stance_ma, "quad_r": stance_ma}}
            ),
        }
    )
    loop = HostLoop(stim, plans, program, clock_ns=clock, sender_thread=False)
    loop.program_device()
    stance = None if quads is None else StanceControl(quads, strategy)  # type: ignore[arg-type]
    world = LoopStand(clock, device, loop, stim, stance)
    loop.stance = stance
    loop.script = ScriptedSource(
        [
            RawInput(STAND_PRESS_S, Handle.RIGHT, Control.RUN, True),
            RawInput(STAND_PRESS_S + 0.1, Handle.RIGHT, Control.RUN, False),
        ]
    )
    return world


def readings_of(
    readings: Sequence[Mapping[str, float | None]],
) -> list[StanceReading]:
    """The rig's per-leg readings as the loop's sensor input: each knee's
    goniometer, each quadriceps' bench transducer (None: dropped)."""
    out: list[StanceReading] = []
    for side, channel, leg in zip("lr", QUAD_CHANNELS, readings, strict=True):
        knee = leg.get("knee_angle")
        if knee is not None:
            out.append(KneeReading(side, knee))
        force = leg.get("force")
        if force is not None:
            out.append(ForceReading(channel, force))
    return out


def run_stand_loop(
    sc: EvaluationScenario,
    bench: Any,
    cal: Calibration,
    strategy: EvalStrategy,
    index: int,
    trace: bool = False,
    step_s: float = STEP_S,
    idle_step_s: float | None = MAX_IDLE_STEP_S,
) -> StandResult:
    """``run_stand``'s stand, through the product (module docstring).
    ``idle_step_s``: the clock jumps to the next thing due, at most this far,
    when nothing is in flight (None: fixed ``step_s`` steps throughout;
    ``stimulator.runtime.sim_time``)."""
    stim = sc.stimulation
    geometry = bench.leg_geometry()
    rig = scenario_rig(sc, bench, index, stand_seed(sc, index), "use")
    schedule = LoadSchedule(sc, geometry, index)
    quads: list[ControlledQuad] | None = None
    # What each leg aims at (a controller's target, a yardstick's): the score's.
    aiming: list[StandingController | StandStrategy] = []
    if strategy in PROGRAMME_LEVELS:
        stance_ma = stand_level_ma(stim.ceiling_ma, PROGRAMME_LEVELS[strategy])
    elif strategy in YARDSTICKS:
        nominal = nominal_leg(sc, geometry, {})
        policies = strategy_for(sc, cal, strategy, geometry, index)
        yardsticks = [
            YardstickQuad(p, cal.model, nominal, stim.ceiling_ma)  # type: ignore[arg-type]
            for p in policies
        ]
        quads = [
            ControlledQuad(
                ch, side, y, truth_sink=y.policy.observe if isinstance(y.policy, Oracle) else None
            )
            for ch, side, y in zip(QUAD_CHANNELS, "lr", yardsticks, strict=True)
        ]
        aiming = list(policies)
        # The programme's stance level: where the yardstick starts (the
        # oracle at the ceiling, the clinician at the held level x 1.2).
        first = strategy_for(sc, cal, strategy, geometry, index)[0]
        first.begin(0.0)
        stance_ma = stand_level_ma(max(first.step(0.0, SensorFrame()).current_ma, 0.0), 1.0)
    else:
        ctrls = controllers_for(sc, cal, strategy, geometry, index)  # type: ignore[arg-type]
        session = sc.controller.emg_reference == "session" and cal.emg is not None
        fit = cal.emg.fit if session and cal.emg is not None else None
        quads = [
            ControlledQuad(ch, side, ctrl, fit)
            for ch, side, ctrl in zip(QUAD_CHANNELS, "lr", ctrls, strict=True)
        ]
        aiming = list(ctrls)
        # The programme's stance level: where the controller's own plan
        # starts (it takes over from the level the stand-up ramp reached).
        first = controllers_for(sc, cal, strategy, geometry, index)[0]  # type: ignore[arg-type]
        first.begin(0.0)
        start_ma = first.step(0.0, SensorFrame()).current_ma
        stance_ma = stand_level_ma(max(start_ma, PROGRAMME_MIN_MA), 1.0)

    def before_period(t_s: float) -> None:
        rig.set_load(*schedule.at(t_s))
        if not rig.standing and t_s >= sc.standing.warmup_s:
            rig.standing = True

    world = build_stand(
        sc, bench, rig, stance_ma, quads, strategy, before_period, step_s, idle_step_s
    )
    score = StandScore(sc, trace)
    period_s = 1.0 / stim.frequency_hz
    truth_wanted = quads is not None and any(q.truth_sink is not None for q in quads)
    last_forecast = [-math.inf]

    def drain() -> list[StanceReading]:
        out: list[StanceReading] = []
        stance = world.stance
        for p in world.device.take_periods():
            if p.t_s >= sc.duration_s or score.done:
                continue
            if stance is None:
                aims = (math.nan, math.nan)
            else:
                aims = (aiming[0].target_n, aiming[1].target_n)
                if p.t_s - last_forecast[0] >= 1.0 - 1e-9:
                    last_forecast[0] = p.t_s
                    told = [stance.quads[ch].last_output for ch in QUAD_CHANNELS]
                    score.forecast(p.t_s, [None if o is None else o.seconds_left for o in told])
            score.period(p.t_s, p.currents_ma, p.step, aims, rig.standing)
            out.extend(readings_of(p.step.readings))
            if truth_wanted:
                # A bench-only reading, as the transducer's: the oracle's.
                out.extend(
                    BenchTruth(ch, truth)
                    for ch, truth in zip(QUAD_CHANNELS, p.step.truth, strict=True)
                )
        return out

    world.loop.stance_sensors = drain
    world.clock.attach_loop(world.loop)
    try:
        while not score.done and score.t_end + period_s < sc.duration_s:
            world.clock.run_for(CHUNK_S)
            if world.stance is None:
                drain()
    finally:
        world.clock.detach_loop()
        world.stim.close()
    # The loop's record of the controller (its own events, relayed, and the
    # stance control's: a sensor lost, readings back, the EMG reference),
    # named by leg as run_stand names them.
    names = {
        f"channel {ch}: ": f"{leg}: "
        for ch, leg in zip(QUAD_CHANNELS, ("left", "right"), strict=True)
    }
    events: list[tuple[float, str]] = []
    notices: list[tuple[float, NoticeKind]] = []
    for e in world.loop.events:
        if e["kind"] is EventKind.CONTROLLER:
            detail = str(e["detail"])
            for prefix, leg in names.items():
                if detail.startswith(prefix):
                    detail = leg + detail[len(prefix) :]
            events.append((float(e["t_s"]), detail))
            if e.get("notice") is not None:
                notices.append((float(e["t_s"]), NoticeKind(e["notice"])))
    if world.stance is not None:
        # A yardstick's own record (it is no controller: it gives no notices).
        for ch, leg in zip(QUAD_CHANNELS, ("left", "right"), strict=True):
            ctrl = world.stance.quads[ch].controller
            if isinstance(ctrl, YardstickQuad):
                events.extend((t, f"{leg}: {text}") for t, text in ctrl.policy.events)
    return score.result(index, strategy, period_s, sorted(events), sorted(notices))
