"""The walker programme's state machine, one definition for both ends: the
host's walker state machine (``control.walker_fsm``) is this class with a
pydantic programme compiled into a ``CoreProgram``; the device's local-mode
executor (``sim.program_executor``) is this class with the ``CoreProgram``
decoded from a stored program image (``hal.program_image``). So the host and
the device cannot drift apart: they run the same code on the same numbers.

Pure over time and inputs: nothing reads a clock; every call takes the time
``t_s`` (seconds on the caller's clock) and conditioned walker events
(``hal.walker.InputEvent``). It demands per-channel currents and says why for
every transition and every refused input; it is not the safety mechanism (the
host supervisor and the device kernel check everything it demands).

Three kinds of programme (seed 2.1: "training programmes for the activation
of paraplegics in the sitting, standing and walking positions"):

* WALK: standby <-> STAND via the run button; from STANCE a swing button steps
  that leg (seed Fig 2.6: its quadriceps off, its peroneal channel on for the
  swing time, then the quadriceps back on); sit-down from STAND;
* STAND: the same stand-up and sit-down, no stepping; each standing bout ends
  with a sit-down by itself after ``stand_s``, then a seated rest of
  ``rest_s`` during which the run button is refused; ``bouts`` bouts;
* SIT: seated knee-extension cycles (phase STANDBY throughout): the run
  button starts them, each repetition ramps the quadriceps up, holds, ramps
  down and rests, ``repetitions`` times or until ``total_s``; the run button
  stops early (ramped down, never cut).

Joystick lateral/medial selects that side's quadriceps or peroneal channel,
forward/backward raises/lowers it in fixed steps (every kind)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import Enum, IntEnum

from hal.events import EventKind
from hal.protocol import Control, Handle, Phase
from hal.swing_ledger import SwingBounds, SwingLedger
from hal.walker import ConditionerSettings, InputEvent, InputEventKind

SIDE = {Handle.LEFT: "l", Handle.RIGHT: "r"}
EPS_S = 1e-9  # timed transitions: 3.0 + 0.8 - 3.0 is 0.7999999999999998
STAND_ROLES = ("quad_l", "quad_r", "gluteal_l", "gluteal_r")
QUADS = ("quad_l", "quad_r")
# Both swing buttons within this long: the walker's emergency stop (docs/safety.md).
ESTOP_CHORD_S = 0.3


PRELOAD_MAX_S = 1.5  # a pending swing waits this long for its carrier


class ProgramKind(IntEnum):
    WALK = 1
    STAND = 2
    SIT = 3

    @property
    def label(self) -> str:
        return self.name.lower()


class WalkerState(Enum):
    STANDBY = "STANDBY"
    STAND_UP = "STAND_UP"
    STANCE = "STANCE"
    SWING_LEFT = "SWING_LEFT"
    SWING_RIGHT = "SWING_RIGHT"
    SIT_DOWN = "SIT_DOWN"

    @property
    def phase(self) -> Phase:
        return Phase[self.value]


class Activity(IntEnum):
    """What the programme is doing, beside its phase (ProgramStatus.activity)."""

    READY = 0  # seated, waiting for the run button
    ACTIVE = 1  # standing, stepping or exercising
    RESTING = 2  # seated rest between standing bouts
    COMPLETE = 3  # every bout or repetition done
    WAITING_ARM = 4  # the device is disarmed (after a restart or an e-stop reset)


@dataclass(frozen=True)
class CoreProgram:
    """A programme's numbers, in the units and resolution both ends hold
    (``hal.program_image`` stores exactly these: seconds in whole ms, currents
    in 0.1 mA). ``levels_ma`` by role: the stance level of a standing role,
    the swing level of a peroneal role, the contraction level of an exercised
    quadriceps."""

    kind: ProgramKind
    name: str
    levels_ma: Mapping[str, float]
    stand_up_ramp_s: float = 2.0
    stand_up_roles: tuple[str, ...] = ()
    swing_s: float = 0.8
    quad_return_ramp_s: float = 0.15
    sit_down_ramp_s: float = 3.0
    adjust_step_ma: float = 5.0
    repeat_delay_s: float = 0.5
    repeat_every_s: float = 0.25
    min_stance_ma: float = 60.0
    max_rise_ma_per_s: float = 1200.0
    # Swings over time (hal.swing_ledger), as the device stores them.
    min_double_stance_s: float = 0.2
    swing_window_s: float = 10.0
    max_swing_share_pct: int = 60
    # STAND: timed standing bouts and seated rests
    stand_s: float = 0.0
    rest_s: float = 0.0
    bouts: int = 0
    # SIT: knee-extension cycles
    exercise_roles: tuple[str, ...] = ()
    ramp_up_s: float = 0.0
    on_s: float = 0.0
    ramp_down_s: float = 0.0
    off_s: float = 0.0
    repetitions: int = 0
    alternate: bool = False
    total_s: float = 0.0

    @property
    def swing_bounds(self) -> SwingBounds:
        return SwingBounds(
            round(self.min_double_stance_s * 1e6),
            round(self.swing_window_s * 1e6),
            self.max_swing_share_pct,
        )

    @property
    def cycle_s(self) -> float:
        return self.ramp_up_s + self.on_s + self.ramp_down_s + self.off_s

    def with_levels(self, levels_ma: Mapping[str, float]) -> CoreProgram:
        return replace(self, levels_ma=dict(levels_ma))


def conditioner_settings(program: CoreProgram) -> ConditionerSettings:
    """Walker input conditioning for a programme: the handle units debounce
    in hardware (no second debounce), the programme sets the repeat timing."""
    return ConditionerSettings(
        debounce_s=0.0,
        repeat_delay_s=program.repeat_delay_s,
        repeat_every_s=program.repeat_every_s,
    )


@dataclass(frozen=True)
class FsmEvent:
    t_s: float
    kind: EventKind
    detail: str


@dataclass
class Demand:
    t_s: float
    state: WalkerState
    currents_ma: dict[int, float]
    events: list[FsmEvent] = field(default_factory=list)

    @property
    def phase(self) -> Phase:
        return self.state.phase


class EstopChord:
    """Both swing buttons pressed within ESTOP_CHORD_S: the walker's stop."""

    def __init__(self) -> None:
        self._pressed: dict[Handle, float] = {}

    def is_chord(self, ev: InputEvent) -> bool:
        if ev.control is not Control.SWING or ev.kind is not InputEventKind.PRESS:
            return False
        self._pressed[ev.handle] = ev.t_s
        other = Handle.RIGHT if ev.handle is Handle.LEFT else Handle.LEFT
        return ev.t_s - self._pressed.get(other, -1e9) <= ESTOP_CHORD_S


class WalkerCore:
    """The walker state machine in numbers, shared by the host
    (``control.walker_fsm``) and the device's local-mode executor
    (``sim.program_executor``): conditioned inputs in (``on_event``), per-
    channel demands and the reasons for every transition out (``tick``)."""

    def __init__(
        self,
        spec: CoreProgram,
        channels: dict[str, int],
        ceilings_ma: dict[int, float],
        run_handle: Handle = Handle.RIGHT,
    ) -> None:
        needed = {
            ProgramKind.WALK: ("quad_l", "quad_r", "peroneal_l", "peroneal_r"),
            ProgramKind.STAND: QUADS,
            ProgramKind.SIT: spec.exercise_roles,
        }[spec.kind]
        missing = [r for r in needed if r not in channels]
        if missing:
            raise ValueError(f"channel map lacks {missing}")
        self.spec = spec
        self.channels = dict(channels)
        self.ceilings_ma = dict(ceilings_ma)
        self.run_handle = run_handle
        self.state = WalkerState.STANDBY
        self.state_since_s = 0.0
        self.levels: dict[str, float] = {}
        for name, value in spec.levels_ma.items():
            if name in channels:
                self.levels[name] = min(value, self._ceiling(name))
        self.selected: dict[Handle, str | None] = {Handle.LEFT: None, Handle.RIGHT: None}
        self.swings = SwingLedger()
        self._sit_after_return = False  # a walker stop during a swing
        self._sit_from: dict[str, float] = {}
        self._return_role: str | None = None
        self._return_since_s = 0.0
        self._onset_from_s: float | None = None
        self._pending: list[FsmEvent] = []
        self.steps = 0
        # Set by the owner from the device's own status: no stand-up on a
        # stimulator that is not armed (after a stop, a reset, a fallback).
        self.armed = True
        # Set by the owner (the device's battery): why a stand-up or an
        # exercise may not start now (None: it may).
        self.start_block: str | None = None
        # STAND: bouts finished and the end of the present rest.
        self.bouts_done = 0
        self._rest_until_s: float | None = None
        # SIT: the exercise in progress.
        self.repetitions_done = 0
        self._exercise_from_s: float | None = None
        self._stopping_from_s: float | None = None
        self._stop_levels: dict[str, float] = {}
        self._rep_announced = -1
        # The levels a standing controller has reached, by role (the host's,
        # issue 26): a swing's stance leg, the landing leg's return and the
        # sit-down continue from them. The programme's ``levels`` stay what
        # the next stand-up and the device's fallback use. Empty: none.
        self._held: dict[str, float] = {}
        self._support: dict[str, float] = {}  # support_levels
        self._cannot_carry: dict[str, str] = {}
        # A swing pressed while its carrier was below what it must carry
        # alone (a standing controller's double-stance level): (handle,
        # press time); the swing starts once the owner says the carrier is
        # ready (carrier_ready), or is refused after PRELOAD_MAX_S.
        self._pending_swing: tuple[Handle, float] | None = None
        self._carrier_ready: set[str] = set()

    # ------------------------------------------------ the owner's word
    def set_armed(self, armed: bool) -> None:
        """Whether the stimulator is armed, from the device's own status: no
        stand-up and no exercise starts on one that is not."""
        self.armed = armed

    def block_start(self, why: str) -> None:
        """Refuse a stand-up or an exercise, saying ``why``, until lifted."""
        self.start_block = why

    def unblock_start(self, why: str) -> None:
        """Lift the block ``why``; a block set for another reason stays."""
        if self.start_block == why:
            self.start_block = None

    def set_ceiling(self, channel: int, ceiling_ma: float) -> None:
        """A ceiling the device has stored: demands stay under it."""
        self.ceilings_ma[channel] = ceiling_ma

    # ------------------------------------------------------------ helpers
    def _ceiling(self, role: str) -> float:
        return self.ceilings_ma.get(self.channels.get(role, -1), 0.0)

    def _emit(self, t_s: float, kind: EventKind, detail: str) -> None:
        self._pending.append(FsmEvent(t_s, kind, detail))

    def _go(self, t_s: float, state: WalkerState, why: str) -> None:
        self._emit(t_s, EventKind.TRANSITION, f"{self.state.value} -> {state.value}: {why}")
        now_us = round(t_s * 1e6)
        if self.state.phase.swing_side:
            self.swings.end(now_us)
        if state.phase.swing_side:
            self.swings.start(state.phase.swing_side, now_us)
        if state is WalkerState.STANDBY:
            self.swings.clear()
            self._held.clear()
            self._support.clear()
            self._cannot_carry.clear()
            self._pending_swing = None
        self.state = state
        self.state_since_s = t_s
        self._onset_from_s = None

    @property
    def exercising(self) -> bool:
        return self._exercise_from_s is not None

    def activity(self, t_s: float) -> Activity:
        if not self.armed:
            return Activity.WAITING_ARM
        if self.state is not WalkerState.STANDBY or self.exercising:
            return Activity.ACTIVE
        if self._complete():
            return Activity.COMPLETE
        if self._rest_until_s is not None and t_s < self._rest_until_s - EPS_S:
            return Activity.RESTING
        return Activity.READY

    def _complete(self) -> bool:
        spec = self.spec
        if spec.kind is ProgramKind.STAND:
            return self.bouts_done >= spec.bouts
        if spec.kind is ProgramKind.SIT:
            return self.repetitions_done >= spec.repetitions
        return False

    # -------------------------------------------------------------- input
    def on_event(self, ev: InputEvent) -> None:
        name = f"{ev.handle.name.lower()} {ev.control.name.lower()}"
        if ev.kind is InputEventKind.STUCK:
            self._emit(ev.t_s, EventKind.STUCK, f"{name} held too long: ignored until released")
            return
        if ev.kind not in (InputEventKind.PRESS, InputEventKind.REPEAT):
            return
        control = ev.control
        if ev.kind is InputEventKind.REPEAT and control not in (Control.FORWARD, Control.BACKWARD):
            return
        if control is Control.RUN:
            self._run(ev, name)
        elif control is Control.SWING:
            self._swing(ev, name)
        elif control in (Control.LATERAL, Control.MEDIAL):
            role = ("quad_" if control is Control.LATERAL else "peroneal_") + SIDE[ev.handle]
            self.selected[ev.handle] = role
            self._emit(ev.t_s, EventKind.SELECT, f"{name}: {role} selected")
        elif control in (Control.FORWARD, Control.BACKWARD):
            self._adjust(ev, name, +1 if control is Control.FORWARD else -1)

    def _run(self, ev: InputEvent, name: str) -> None:
        if ev.handle is not self.run_handle:
            self._emit(
                ev.t_s,
                EventKind.REFUSED,
                f"{name}: the run button is on the {self.run_handle.name.lower()} handle",
            )
        elif self.spec.kind is ProgramKind.SIT:
            self._run_exercise(ev, name)
        elif self.state is WalkerState.STANDBY and not self.armed:
            self._emit(
                ev.t_s, EventKind.REFUSED, f"{name}: the stimulator is not armed (arm it first)"
            )
        elif self.state is WalkerState.STANDBY:
            why = self._stand_refusal(ev.t_s)
            if why is not None:
                self._emit(ev.t_s, EventKind.REFUSED, f"{name}: {why}")
            else:
                self._go(ev.t_s, WalkerState.STAND_UP, "run button")
        elif self.state in (WalkerState.STANCE, WalkerState.STAND_UP):
            self._sit_down(ev.t_s, "run button")
        else:
            self._emit(ev.t_s, EventKind.REFUSED, f"{name}: not while {self.state.value}")

    def _stand_refusal(self, t_s: float) -> str | None:
        spec = self.spec
        if spec.kind is ProgramKind.STAND:
            if self.bouts_done >= spec.bouts:
                return f"all {spec.bouts} standing bouts done"
            if self._rest_until_s is not None and t_s < self._rest_until_s - EPS_S:
                return f"resting: {self._rest_until_s - t_s:.0f} s left"
        return self.start_block

    def _sit_down(self, t_s: float, why: str) -> None:
        self._sit_from = self.current_levels(t_s)
        self._go(t_s, WalkerState.SIT_DOWN, why)

    def _run_exercise(self, ev: InputEvent, name: str) -> None:
        if self._stopping_from_s is not None:
            self._emit(ev.t_s, EventKind.REFUSED, f"{name}: the exercise is stopping")
        elif self.exercising:
            self._stop_exercise(ev.t_s, "run button")
        elif not self.armed:
            self._emit(
                ev.t_s, EventKind.REFUSED, f"{name}: the stimulator is not armed (arm it first)"
            )
        elif self._complete():
            self._emit(
                ev.t_s, EventKind.REFUSED, f"{name}: all {self.spec.repetitions} repetitions done"
            )
        elif self.start_block is not None:
            self._emit(ev.t_s, EventKind.REFUSED, f"{name}: {self.start_block}")
        else:
            self._exercise_from_s = ev.t_s
            self._rep_announced = -1
            self._emit(ev.t_s, EventKind.PROGRAMME, "exercise started")

    def stop_exercise(self, t_s: float, why: str) -> None:
        """End a seated exercise early, ramped down (the owner's decision,
        e.g. the device's battery); nothing if none is running."""
        if self.exercising and self._stopping_from_s is None:
            self._stop_exercise(t_s, why)

    def _stop_exercise(self, t_s: float, why: str) -> None:
        self._stop_levels = self._exercise_levels(t_s)
        self._stopping_from_s = t_s
        self._emit(t_s, EventKind.PROGRAMME, f"exercise stopping: {why}")

    def _swing(self, ev: InputEvent, name: str) -> None:
        if self.spec.kind is not ProgramKind.WALK:
            self._emit(
                ev.t_s,
                EventKind.REFUSED,
                f"{name}: this {self.spec.kind.label} programme does not step",
            )
            return
        if self.state is not WalkerState.STANCE:
            why = {
                WalkerState.STANDBY: "not standing",
                WalkerState.SIT_DOWN: "sitting down",
                WalkerState.STAND_UP: "still standing up",
            }.get(self.state, "another swing in progress")
            self._emit(ev.t_s, EventKind.REFUSED, f"{name}: {why}")
            return
        if self._return_role is not None:
            self._emit(
                ev.t_s,
                EventKind.REFUSED,
                f"{name}: the last step's quadriceps is still coming back on",
            )
            return
        side = SIDE[ev.handle]
        carrier = f"quad_{'r' if side == 'l' else 'l'}"
        if carrier in self._cannot_carry:
            self._emit(ev.t_s, EventKind.REFUSED, f"{name}: {self._cannot_carry[carrier]}")
            return
        if self._pending_swing is not None:
            self._emit(ev.t_s, EventKind.REFUSED, f"{name}: a step is being prepared")
            return
        refused = self.swings.refusal(side, round(ev.t_s * 1e6), self.spec.swing_bounds)
        if refused is not None:
            self._emit(ev.t_s, EventKind.REFUSED, f"{name}: {refused[1]}")
            return
        if carrier in self._support and carrier not in self._carrier_ready:
            # The carrier's force must be there before its leg is alone:
            # a swing onto a double-stance level gives the knee (measured,
            # 0.35 s into the swing); the owner raises it, then says so.
            self._pending_swing = (ev.handle, ev.t_s)
            self._emit(ev.t_s, EventKind.PROGRAMME, f"{name}: {carrier} up to carry you first")
            return
        self._start_swing(ev.t_s, side, f"{name} button")

    def _start_swing(self, t_s: float, side: str, why: str) -> None:
        self._go(t_s, WalkerState.SWING_LEFT if side == "l" else WalkerState.SWING_RIGHT, why)
        self.steps += 1

    @property
    def preloading(self) -> str | None:
        """The quadriceps raised now so that it may carry a pending swing."""
        if self._pending_swing is None:
            return None
        return f"quad_{'l' if SIDE[self._pending_swing[0]] == 'r' else 'r'}"

    def _pending_swing_step(self, t_s: float) -> None:
        pending, carrier = self._pending_swing, self.preloading
        if pending is None or carrier is None:
            return
        handle, pressed_s = pending
        name = f"{handle.name.lower()} swing"
        if self.state is not WalkerState.STANCE:
            self._pending_swing = None  # a sit-down, a stop, a take-over came first
            return
        if carrier in self._carrier_ready:
            self._pending_swing = None
            self._start_swing(t_s, SIDE[handle], f"{name} button, {carrier} ready")
        elif t_s - pressed_s > PRELOAD_MAX_S:
            self._pending_swing = None
            self._emit(t_s, EventKind.REFUSED, f"{name}: {carrier} did not get ready in time")

    def carrier_ready(self, roles: set[str]) -> None:
        """The quadriceps that could carry the patient alone now (the owner
        knows their output and its force's settling)."""
        self._carrier_ready = set(roles)

    def _adjust(self, ev: InputEvent, name: str, sign: int) -> None:
        role = self.selected[ev.handle]
        if role is None:
            self._emit(
                ev.t_s, EventKind.REFUSED, f"{name}: select a channel first (lateral/medial)"
            )
            return
        step = self.spec.adjust_step_ma
        old = self.levels.get(role, 0.0)
        new = round(old + sign * step, 1)
        ceiling = self._ceiling(role)
        seated = self.spec.kind is ProgramKind.SIT
        floor = self.spec.min_stance_ma if role.startswith("quad") and not seated else 0.0
        if new > ceiling:
            self._emit(
                ev.t_s, EventKind.REFUSED, f"{name}: {role} at its ceiling of {ceiling:g} mA"
            )
            new = ceiling
        if new < floor:
            self._emit(ev.t_s, EventKind.REFUSED, f"{name}: {role} cannot go below {floor:g} mA")
            new = floor
        if new != old:
            self.levels[role] = new
            self._emit(ev.t_s, EventKind.ADJUST, f"{name}: {role} {old:g} -> {new:g} mA")

    # --------------------------------------------------------------- time
    def current_levels(self, t_s: float) -> dict[str, float]:
        """Demanded current by role at t_s for the current state."""
        p = self.spec
        dt = t_s - self.state_since_s
        out = dict.fromkeys(self.channels, 0.0)
        if self.state is WalkerState.STAND_UP:
            frac = min(1.0, dt / p.stand_up_ramp_s)
            for stand_role in p.stand_up_roles:
                if stand_role in out:
                    out[stand_role] = round(frac * self.levels.get(stand_role, 0.0), 1)
        elif self.state in (WalkerState.STANCE, WalkerState.SWING_LEFT, WalkerState.SWING_RIGHT):
            for name in STAND_ROLES:
                if name in out:
                    out[name] = self._stance_level(name)
            if self._return_role is not None and p.quad_return_ramp_s > 0:
                # The landing leg's quadriceps is back at the stance floor at
                # once (the supervisor insists on it), then ramps to its level.
                frac = min(1.0, (t_s - self._return_since_s) / p.quad_return_ramp_s)
                level = self._stance_level(self._return_role)
                floor = min(p.min_stance_ma, level)
                out[self._return_role] = round(floor + frac * (level - floor), 1)
            if self.state is not WalkerState.STANCE:
                side = "l" if self.state is WalkerState.SWING_LEFT else "r"
                out[f"quad_{side}"] = 0.0
                # One leg carries the load a controller's double-stance
                # level was set for by two: the stance leg gets at least
                # the programme's level, the clinician's for stepping.
                stance_quad = f"quad_{'r' if side == 'l' else 'l'}"
                if stance_quad in out:
                    # From the first tick of the swing at the programme's
                    # rise rate, as the peroneal onset below.
                    if self._onset_from_s is None:
                        self._onset_from_s = t_s
                    held = out[stance_quad]
                    raised = held + p.max_rise_ma_per_s * (t_s - self._onset_from_s)
                    level = max(
                        held,
                        self.levels.get(stance_quad, 0.0),
                        self._support.get(stance_quad, 0.0),
                    )
                    out[stance_quad] = round(min(level, raised), 1)
                # Onset as fast as the program allows, so the supervisor's rise
                # limit is a backstop, not the normal path.
                # From the first tick of the swing, not the press (which may
                # be older): the supervisor measures rises between ticks.
                if self._onset_from_s is None:
                    self._onset_from_s = t_s
                onset = p.max_rise_ma_per_s * (t_s - self._onset_from_s)
                out[f"peroneal_{side}"] = round(
                    min(self.levels.get(f"peroneal_{side}", 0.0), onset), 1
                )
        elif self.state is WalkerState.SIT_DOWN:
            frac = max(0.0, 1.0 - dt / p.sit_down_ramp_s)
            for name, start in self._sit_from.items():
                if name.startswith(("quad", "gluteal")):
                    out[name] = round(frac * start, 1)
        elif self.exercising:
            out.update(self._exercise_levels(t_s))
        return out

    def _exercise_levels(self, t_s: float) -> dict[str, float]:
        p = self.spec
        start = self._exercise_from_s
        if start is None:
            return {}
        if self._stopping_from_s is not None:
            frac = (
                0.0
                if p.ramp_down_s <= 0
                else max(0.0, 1.0 - (t_s - self._stopping_from_s) / p.ramp_down_s)
            )
            return {r: round(frac * v, 1) for r, v in self._stop_levels.items()}
        elapsed = t_s - start
        rep = int((elapsed + EPS_S) // p.cycle_s)
        tau = elapsed - rep * p.cycle_s
        if tau < p.ramp_up_s:
            frac = tau / p.ramp_up_s
        elif tau < p.ramp_up_s + p.on_s:
            frac = 1.0
        elif tau < p.ramp_up_s + p.on_s + p.ramp_down_s:
            frac = 1.0 - (tau - p.ramp_up_s - p.on_s) / p.ramp_down_s
        else:
            frac = 0.0
        roles = p.exercise_roles
        if p.alternate:
            roles = (roles[rep % len(roles)],)
        return {r: round(min(1.0, max(0.0, frac)) * self.levels.get(r, 0.0), 1) for r in roles}

    def tick(self, t_s: float) -> Demand:
        p = self.spec
        dt = t_s - self.state_since_s
        if self.state is WalkerState.STAND_UP and dt >= p.stand_up_ramp_s - EPS_S:
            self._go(t_s, WalkerState.STANCE, "stand-up ramp complete")
        elif self.state in (WalkerState.SWING_LEFT, WalkerState.SWING_RIGHT) and (
            dt >= p.swing_s - EPS_S
        ):
            side = "l" if self.state is WalkerState.SWING_LEFT else "r"
            self._return_role, self._return_since_s = f"quad_{side}", t_s
            self._go(t_s, WalkerState.STANCE, "swing time over, quadriceps back on")
        elif self.state is WalkerState.SIT_DOWN and dt >= p.sit_down_ramp_s - EPS_S:
            self._go(t_s, WalkerState.STANDBY, "sit-down ramp complete")
            if p.kind is ProgramKind.STAND:
                self.bouts_done += 1
                self._rest_until_s = t_s + p.rest_s
                self._emit(
                    t_s,
                    EventKind.PROGRAMME,
                    f"bout {self.bouts_done} of {p.bouts} done"
                    + (f", rest {p.rest_s:g} s" if self.bouts_done < p.bouts else ""),
                )
        elif (
            p.kind is ProgramKind.STAND
            and self.state is WalkerState.STANCE
            and dt >= p.stand_s - EPS_S
        ):
            self._sit_down(t_s, f"bout {self.bouts_done + 1} of {p.bouts}: standing time over")
        self._pending_swing_step(t_s)
        if (
            self._return_role is not None
            and t_s - self._return_since_s >= p.quad_return_ramp_s - EPS_S
        ):
            self._return_role = None
        if self._sit_after_return and self.state is WalkerState.STANCE:
            if self._return_role is None:
                self._sit_after_return = False
                self._sit_down(t_s, "walker stop: the landing leg is back on")
        elif self._sit_after_return:
            self._sit_after_return = False  # an e-stop or a take-over came first
        if self.exercising:
            self._exercise_time(t_s)
        if self._rest_until_s is not None and t_s >= self._rest_until_s - EPS_S:
            self._rest_until_s = None
            if not self._complete():
                self._emit(t_s, EventKind.PROGRAMME, "rest over: press run to stand")
        levels = self.current_levels(t_s)
        events, self._pending = self._pending, []
        return Demand(t_s, self.state, {self.channels[r]: v for r, v in levels.items()}, events)

    def _exercise_time(self, t_s: float) -> None:
        p = self.spec
        start = self._exercise_from_s
        assert start is not None
        if self._stopping_from_s is not None:
            if t_s - self._stopping_from_s >= p.ramp_down_s - EPS_S:
                self._end_exercise(t_s, self._stopping_from_s, "exercise stopped")
            return
        elapsed = t_s - start
        rep = int((elapsed + EPS_S) // p.cycle_s)
        if self.repetitions_done + rep >= p.repetitions:
            # Every repetition's ramp-down and rest is over.
            self._end_exercise(t_s, t_s, f"all {p.repetitions} repetitions done")
            return
        if elapsed >= p.total_s - EPS_S:
            self._stop_levels = self._exercise_levels(t_s)
            self._stopping_from_s = t_s
            self._emit(
                t_s, EventKind.PROGRAMME, f"exercise stopping: total time {p.total_s:g} s reached"
            )
            return
        if rep != self._rep_announced:
            self._rep_announced = rep
            self._emit(
                t_s,
                EventKind.PROGRAMME,
                f"repetition {self.repetitions_done + rep + 1} of {p.repetitions}",
            )

    def _end_exercise(self, t_s: float, ended_s: float, why: str) -> None:
        """Repetitions begun before ``ended_s`` count as done (an interrupted
        one was contracted too): a restart goes on from the next one."""
        start = self._exercise_from_s
        if start is not None:
            elapsed = ended_s - start
            completed = int((elapsed + EPS_S) // self.spec.cycle_s)
            begun = completed + (1 if elapsed - completed * self.spec.cycle_s > EPS_S else 0)
            self.repetitions_done = min(self.spec.repetitions, self.repetitions_done + begun)
        self._exercise_from_s = self._stopping_from_s = None
        self._stop_levels = {}
        self._emit(t_s, EventKind.PROGRAMME, why)

    def walker_stop(self, t_s: float, why: str) -> bool:
        """The walker's two-button chord (docs/safety.md, "Two kinds of
        stop"). A hurried step or a chattering contact makes it, so it must
        not drop a standing patient: standing, it is a controlled sit-down on
        the programme's sit-down ramp (stop category 1 of IEC 60204-1): from
        a swing the swing ends first and the sit-down follows once the
        landing quadriceps is back on; already sitting down, it changes
        nothing. Seated (or in a seated exercise) it is a stop: True, the
        caller cuts every output (category 0)."""
        if self.state is WalkerState.STANDBY:
            return True
        if self.state is WalkerState.SIT_DOWN:
            self._emit(t_s, EventKind.REFUSED, f"{why}: already sitting down")
            return False
        self._emit(t_s, EventKind.PROGRAMME, f"{why}: walker stop, sitting down")
        if self.state in (WalkerState.SWING_LEFT, WalkerState.SWING_RIGHT):
            self.end_swing_now(t_s, f"{why}: swing ended to sit down")
            self._sit_after_return = True
            return False
        self._sit_down(t_s, why)
        return False

    def hold_levels(self, levels: Mapping[str, float]) -> None:
        """Take the standing controller's levels (by role) as this stance's:
        what comes after STANCE starts from them, without a step. Bounded
        by the ceilings; roles that do not stand are ignored."""
        for role, value in levels.items():
            if role in STAND_ROLES and role in self.channels:
                self._held[role] = min(max(value, 0.0), self._ceiling(role))

    def support_levels(
        self, levels: Mapping[str, float], cannot_carry: Mapping[str, str] | None = None
    ) -> None:
        """What each quadriceps needs to carry the patient alone (the
        standing controller's estimate for a doubled load): a swing's
        stance leg gets at least this, besides the programme's level.
        ``cannot_carry``: quadriceps that could not carry him alone even at
        the ceiling, and why: no swing is started onto them."""
        for role, value in levels.items():
            if role in STAND_ROLES and role in self.channels:
                self._support[role] = min(max(value, 0.0), self._ceiling(role))
        self._cannot_carry = dict(cannot_carry or {})

    def _stance_level(self, role: str) -> float:
        return self._held.get(role, self.levels.get(role, 0.0))

    def end_swing_now(self, t_s: float, why: str) -> None:
        """Called when the supervisor cut a swing short."""
        if self.state in (WalkerState.SWING_LEFT, WalkerState.SWING_RIGHT):
            side = "l" if self.state is WalkerState.SWING_LEFT else "r"
            self._return_role, self._return_since_s = f"quad_{side}", t_s
            self._go(t_s, WalkerState.STANCE, why)

    def resume(self, t_s: float, phase: Phase, levels: dict[str, float]) -> None:
        """Take over from the device's fallback in the phase it is in: its
        hold is double stance (any swing ended); its ramp is a sit-down,
        continued from the levels it has reached."""
        self._return_role = None
        if phase is Phase.SIT_DOWN:
            self._sit_from = {r: v for r, v in levels.items() if r in STAND_ROLES}
            self._go(t_s, WalkerState.SIT_DOWN, "taking over the device's sit-down")
        elif phase.is_standing:
            self._go(t_s, WalkerState.STANCE, "taking over the device's stance")
        elif self.state is not WalkerState.STANDBY:
            self._go(t_s, WalkerState.STANDBY, "the device is seated")

    def emergency_stop(self, t_s: float, why: str) -> None:
        """Outputs are off: whatever the patient did since, the program starts
        again from standby, never by resuming where it was."""
        self._return_role = None
        if self.exercising:
            self._end_exercise(t_s, self._stopping_from_s or t_s, f"exercise ended: {why}")
        if self.state is not WalkerState.STANDBY:
            self._go(t_s, WalkerState.STANDBY, f"emergency stop ({why})")
