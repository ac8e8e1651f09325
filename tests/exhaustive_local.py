"""Exhaustive check of the device's local-mode executor with its safety kernel
(issue 18): breadth-first over every state reachable from "seated, local mode
selected", de-duplicated, under every event, to closure or a depth bound.

The model is the real firmware (``sim.device.firmware.Firmware`` with its
own pack stage, ``ModelPack``: every rule runs, no frame is packed and no
status is reported, nothing leaves a model), ticked every 10 ms of
device time. Events, each followed by one tick:

* press of each walker control on each handle (lateral, medial, forward,
  backward, swing, run on either handle: the left run is refused) and release
  of what a handle holds. A thumb works one control of its handle at a time,
  so each handle holds at most one; a stuck control is a held one whose stuck
  timer runs out (below);
* time: ``wait_short`` (100 ms, so presses land mid-ramp and mid-swing) and
  ``wait_next`` (until the next timer changes something: a ramp or a swing
  ends, a joystick repeat or the stuck-input timer fires, a fallback moves
  on, outputs settle; none in a state where nothing is pending);
* a host: its link returning (a session opens, heartbeats kept) and lost;
  its e-stop, its e-stop reset, its attempt to switch to remote (and back to
  local) and a command that would drive the outputs (refused in local mode);
* the device's own e-stop button and a watchdog reset;
* battery thresholds: the pack dropping to low, and to critical.

Invariants checked at every 10 ms tick: outputs within ceilings and the
hardware range; nothing out while disarmed or latched; each upright
quadriceps at or above its stance minimum but the swing leg's; never two
peroneal outputs on, a peroneal demand only in its own swing; no swing
longer than the stored maximum; outputs within the stored rise and fall
rates (standing channels no faster than hold / min_sit_down while
standing); no brown-out while standing; in local mode every driving host
command refused; a mode switch accepted only seated. And from every reached
state the patient can be brought to "seated" (phase STANDBY, no fallback
running, standing outputs 0) without a fall by releasing the controls,
waiting and pressing run: checked for each state, memoised by state.

States are told apart by everything that decides what happens next: modes,
states and phases, levels and selections, demands and outputs (0.1 mA),
conditioner and chord memory, and the age of every running timer, capped at
the longest duration it can matter for (an age past it behaves the same)."""

from __future__ import annotations

import copy
import io
import pickle
import time
from collections import deque
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from hal.catalog import Decoded, load_catalog
from hal.e2e import Freshness
from hal.profile import HardwareProfile, default_hardware_profile
from hal.program_image import ProgramImage
from hal.protocol import (
    RESET_CONFIRM,
    BatteryLevel,
    Control,
    DeviceState,
    EStopSource,
    Handle,
    Mode,
    NackCode,
    Phase,
    ResetReason,
    Role,
)
from hal.safety_config import SafetyConfig
from hal.walker_core import ESTOP_CHORD_S, ProgramKind, WalkerState
from sim.device import kernel
from sim.device.data import Signals, Tx
from sim.device.firmware import Firmware
from sim.device.kernel import Nack
from sim.device.pack import PackStage
from sim.device.session import DeviceSession
from sim.device.status import StatusReporter
from sim.nv_store import MemoryStore

TICK_US = 20_000  # the host loop's 50 Hz
# Every event takes one quantum of device time (a press lasts a tick, then
# the rest of the quantum passes) and every timer of the checked programme is
# a multiple of it, so timer ages take few values and the search can close.
QUANTUM_US = 100_000
NEXT_WAIT_MAX_US = 5_000_000
STUCK_AFTER_S = 0.5  # the model's stuck-input timer (8 s on the device)
SLOT = 1
CONTROLS = (
    Control.LATERAL,
    Control.MEDIAL,
    Control.FORWARD,
    Control.BACKWARD,
    Control.SWING,
    Control.RUN,
)
# Held (pressed now, released by a later event): the controls whose holding
# changes what happens (forward/backward repeat; any held control times out as
# stuck, and a held swing is half of the e-stop chord). Every control is also
# clicked (pressed, one tick, released) as one event.
HELD_CONTROLS = (Control.FORWARD, Control.BACKWARD, Control.SWING, Control.RUN)
TOLERANCE_MA = 0.06
# What a host sends that would drive or reconfigure the outputs.
DRIVING_COMMANDS = (
    (
        "SetChannel",
        {"channel": 1, "current_ma": 200.0, "pulse_width_us": 300, "frequency_hz": 20.0},
    ),
    ("SetPhase", {"phase": int(Phase.STAND_UP)}),
    ("Arm", {"armed": 0}),
    ("SetCeiling", {"channel": 1, "ceiling_ma": 100.0}),
    ("StoreBegin", {"region": 0, "length_bytes": 108}),
)


class Violation(AssertionError):
    pass


class ModelPack(PackStage):
    """The model's output stage: every rule still runs, but no frame is
    packed and no status reported (nothing leaves a model, and reports
    change nothing the device does)."""

    def seal(self, name: str, signals: Signals, freshness: Freshness) -> Tx:
        return Tx(name, signals, (0, b""))

    def status(self, reporter: StatusReporter, now_us: int) -> list[Tx]:
        return []


@dataclass
class World:
    fw: Firmware
    now_us: int = 0
    held: dict[Handle, Control | None] = field(
        default_factory=lambda: {Handle.LEFT: None, Handle.RIGHT: None}
    )
    host: bool = False


Event = tuple[Hashable, ...]


def _quiet(fw: Firmware) -> Firmware:
    fw.log = deque(maxlen=1)
    fw.log_sink = None
    return fw


def make_world(
    image: ProgramImage, config: SafetyConfig, profile: HardwareProfile | None = None
) -> World:
    fw = _quiet(Firmware(profile or default_hardware_profile(), MemoryStore(), pack=ModelPack))
    fw.slots.store_config(config, 0)
    fw.store.write(SLOT, image.to_bytes())
    fw.commands.select_program({"slot": SLOT, "mode": 1}, 0)
    assert fw.mode is Mode.LOCAL and fw.state is DeviceState.ARMED, fw.mode
    _model_conditioner(fw)
    world = World(fw)
    _to_quantum(world)
    return world


def _model_conditioner(fw: Firmware) -> None:
    if fw.executor is not None:
        settings = fw.executor.conditioner.settings
        fw.executor.conditioner.settings = replace(settings, stuck_after_s=STUCK_AFTER_S)


def _constants(fw: Firmware) -> list[object]:
    """What never changes in a model and every copy shares: the catalog, the
    profile, the stored configuration and image."""
    out: list[object] = [fw.catalog, fw.profile]
    if fw.config is not None:
        out.append(fw.config)
        out.extend(fw.config.channels)
    if fw.executor is not None:
        out += [fw.executor.image, fw.executor.core.spec]
    return out


def clone(world: World) -> World:
    """A deep copy sharing what never changes (``_constants``)."""
    fw = world.fw
    memo: dict[int, object] = {id(c): c for c in _constants(fw)}
    return World(copy.deepcopy(fw, memo), world.now_us, dict(world.held), world.host)


# The constants frozen worlds refer to, by id; each stays here (alive, so its
# id is never reused) for the life of the process: a few objects per model.
_SHARED: dict[int, object] = {}


def _shared(key: int) -> object:
    return _SHARED[key]


class _Freezer(pickle.Pickler):
    def reducer_override(self, obj: object) -> Any:
        # Called only for objects pickle has no fast path for (instances, not
        # ints, strings or containers), so it costs little. NotImplemented:
        # pickled as usual.
        if id(obj) in _SHARED:
            return (_shared, (id(obj),))
        return NotImplemented


def freeze(world: World) -> bytes:
    """The world as bytes, its constants by reference: ``thaw`` makes a deep
    copy of it, like ``clone``, each time it is called. Why not ``clone``
    per event: a state in the frontier is copied once per event applied to
    it, and unpickling is C while ``copy.deepcopy`` is Python (about half
    the search's time went to deep copies)."""
    for c in _constants(world.fw):
        _SHARED[id(c)] = c
    buf = io.BytesIO()
    _Freezer(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(world)
    return buf.getvalue()


def thaw(frozen: bytes) -> World:
    world = pickle.loads(frozen)
    assert isinstance(world, World)
    return world


# ---------------------------------------------------------------- invariants
@dataclass
class Tracker:
    """What the per-tick invariants compare against: the last tick."""

    outputs: dict[int, float]
    phase: Phase
    state: DeviceState
    # Quadriceps that have stood since they last sat: only these may go back
    # to the stance floor at once (issue 25, item 1).
    stood: dict[int, bool]


def snapshot(world: World) -> Tracker:
    fw = world.fw
    return Tracker(
        {c: ch.output_ma for c, ch in fw.channels.items()},
        fw.phase,
        fw.state,
        {c: ch.stood for c, ch in fw.channels.items()},
    )


def check_tick(world: World, before: Tracker) -> None:
    fw = world.fw
    config = fw.config
    phase = fw.phase
    if fw.brown_out and before.phase.is_standing:
        raise Violation(f"brown-out while {before.phase.name}: a fall")
    was_on = before.state is DeviceState.ARMED or before.state.in_fallback
    carried = any(
        before.outputs.get(c, 0.0) > TOLERANCE_MA
        for c, ch in fw.channels.items()
        if ch.role.is_standing
    )
    if was_on and carried and before.phase.is_standing and fw.state is DeviceState.DISARMED:
        # Only the e-stop (someone's choice) may cut a standing patient's outputs.
        raise Violation(f"outputs cut in {before.phase.name} without an e-stop: a fall")
    peroneal_on = []
    for c, ch in fw.channels.items():
        out = ch.output_ma
        cfg = ch.safety
        if not 0 <= out <= ch.ceiling_ma + 1e-6 or out > fw.profile.ranges.current.max_ma:
            raise Violation(f"channel {c}: output {out} outside 0–{ch.ceiling_ma}")
        if fw.state in (DeviceState.DISARMED, DeviceState.ESTOP) and (
            out != 0 or phase is not Phase.STANDBY
        ):
            raise Violation(f"channel {c}: {out} mA while {fw.state.name} in {phase.name}")
        if cfg is None or config is None:
            continue
        if cfg.role.is_peroneal and out > 0:
            peroneal_on.append(c)
        outside_swing = phase.swing_side != cfg.role.side
        if phase.is_standing and cfg.role.is_peroneal and ch.target_ma > 0 and outside_swing:
            raise Violation(f"peroneal channel {c} asked for {ch.target_ma} mA in {phase.name}")
        outputs_on = fw.state is DeviceState.ARMED or fw.state.in_fallback
        if not outputs_on:
            continue
        prev = before.outputs.get(c, 0.0)
        dt_s = TICK_US / 1e6
        if phase.is_upright and fw.state is DeviceState.ARMED:
            floor = kernel.stance_floor_ma(cfg, phase)
            climbing = not before.stood.get(c, False) and out >= min(
                ch.target_ma, prev + cfg.max_rise_ma_per_s * dt_s - 0.01
            )
            if out < floor - TOLERANCE_MA and not climbing:
                raise Violation(
                    f"{cfg.role.label} at {out} mA below its floor {floor} in {phase.name}"
                )
        floor_now = kernel.stance_floor_ma(cfg, phase) if before.stood.get(c, False) else 0.0
        rise = max(prev, floor_now) + cfg.max_rise_ma_per_s * dt_s
        if out > rise + 0.01:
            raise Violation(f"channel {c}: rose {prev} -> {out} mA in one tick")
        fall = max(
            kernel.fall_rate_ma_per_s(cfg, before.phase, config.min_sit_down_ms),
            kernel.fall_rate_ma_per_s(cfg, phase, config.min_sit_down_ms),
        )
        if out < prev - fall * dt_s - 0.01 and ch.ceiling_ma >= prev:
            raise Violation(f"channel {c}: fell {prev} -> {out} mA in one tick")
    if len(peroneal_on) > 1:
        raise Violation(f"two peroneal outputs on: {peroneal_on}")
    swing_us = fw.now_in_phase_us(world.now_us)
    if config is not None and phase.swing_side and swing_us > config.max_swing_ms * 1000 + TICK_US:
        raise Violation("a swing longer than the stored maximum")


def tick(world: World, n: int = 1) -> None:
    for _ in range(n):
        before = snapshot(world)
        world.now_us += TICK_US
        fw = world.fw
        if world.host and fw.session is not None:
            fw.session.heard(world.now_us)
        fw.tick(world.now_us)
        check_tick(world, before)


# ----------------------------------------------------------------------- keys
def _age(now_us: int, since_s: float | None, cap_s: float) -> int | None:
    """Age in ms of a timer started at ``since_s``, capped where it stops mattering."""
    if since_s is None:
        return None
    return min(round((now_us / 1e6 - since_s) * 1000), round(cap_s * 1000))


def discrete_key(world: World) -> tuple[Hashable, ...]:
    """Everything but timer ages and analogue levels in motion."""
    fw = world.fw
    ex = fw.executor
    core = ex.core if ex is not None else None
    core_part: tuple[Hashable, ...] = ()
    if core is not None:
        spec = core.spec
        segment: tuple[int, int] | None = None
        if core._exercise_from_s is not None and core._stopping_from_s is None:
            age = world.now_us / 1e6 - core._exercise_from_s
            rep = int((age + 1e-9) // spec.cycle_s)
            tau = age - rep * spec.cycle_s
            bounds = (spec.ramp_up_s, spec.ramp_up_s + spec.on_s, spec.cycle_s - spec.off_s)
            segment = (rep, sum(tau >= b - 1e-9 for b in bounds))
        core_part = (
            core.state,
            tuple(sorted(core.levels.items())),
            tuple(sorted((h.name, r) for h, r in core.selected.items() if r is not None)),
            core._return_role,
            core.armed,
            core.start_block is not None,
            core.bouts_done,
            core.repetitions_done,
            core._rest_until_s is not None,
            segment,
            core._stopping_from_s is not None,
        )
        assert ex is not None  # core is ex.core
        keys = tuple(
            (h.name, c.name, k.raw, k.confirmed, k.stuck)
            for (h, c), k in sorted(ex.conditioner._keys.items(), key=lambda i: (i[0][0], i[0][1]))
            if k.raw or k.confirmed or k.stuck
        )
        core_part += (keys,)
    settled = all(abs(ch.output_ma - ch.target_ma) < 0.05 for ch in fw.channels.values())
    return (
        fw.mode,
        fw.state,
        fw.phase,
        fw.sit_down_pending,
        fw.battery_sit_down,
        fw.battery_level,
        fw.session is not None,
        world.host,
        fw.powered,
        tuple(sorted((h.name, c.name if c else None) for h, c in world.held.items())),
        settled,
        core_part,
    )


def state_key(world: World) -> tuple[Hashable, ...]:
    fw = world.fw
    now = world.now_us
    ages: tuple[Hashable, ...] = ()
    ex = fw.executor
    if ex is not None:
        core, spec = ex.core, ex.core.spec
        state_cap = {
            WalkerState.STAND_UP: spec.stand_up_ramp_s,
            WalkerState.SWING_LEFT: spec.swing_s,
            WalkerState.SWING_RIGHT: spec.swing_s,
            WalkerState.SIT_DOWN: spec.sit_down_ramp_s,
            WalkerState.STANCE: spec.stand_s if spec.kind is ProgramKind.STAND else 0.0,
        }.get(core.state, 0.0)
        onset_cap = max((v for r, v in core.levels.items() if r.startswith("peroneal")), default=0)
        stuck = ex.conditioner.settings.stuck_after_s
        cond_ages = tuple(
            (
                h.name,
                c.name,
                _age(now, k.confirmed_since_s, stuck) if k.confirmed and not k.stuck else None,
                round((k.next_repeat_s - now / 1e6) * 1000)
                if k.confirmed and not k.stuck and c in (Control.FORWARD, Control.BACKWARD)
                else None,
            )
            for (h, c), k in sorted(ex.conditioner._keys.items(), key=lambda i: (i[0][0], i[0][1]))
            if k.confirmed
        )
        chord = tuple(
            _age(now, t, ESTOP_CHORD_S + 0.01) for _, t in sorted(ex.chord._pressed.items())
        )
        ages = (
            _age(now, core.state_since_s, state_cap),
            _age(now, core._return_since_s if core._return_role else None, spec.quad_return_ramp_s),
            _age(now, core._onset_from_s, onset_cap / max(spec.max_rise_ma_per_s, 1)),
            tuple(sorted((r, round(v, 1)) for r, v in core._sit_from.items()))
            if core.state is WalkerState.SIT_DOWN
            else None,
            _age(
                now, core._rest_until_s - spec.rest_s if core._rest_until_s else None, spec.rest_s
            ),
            _age(now, core._exercise_from_s, spec.total_s),
            _age(now, core._stopping_from_s, spec.ramp_down_s),
            tuple(sorted((r, round(v, 1)) for r, v in core._stop_levels.items())),
            cond_ages,
            chord,
        )
    config = fw.config
    swing_cap = config.max_swing_ms / 1000 if config else 0.0
    fallback_cap = (fw.fallback_grace_ms + fw.fallback_ramp_ms) / 1000
    device_ages = (
        _age(now, fw.phase_since_us / 1e6, swing_cap) if fw.phase.swing_side else None,
        _age(now, fw.fallback_started_us / 1e6, fallback_cap) if fw.state.in_fallback else None,
        fw.fallback_grace_ms if fw.state.in_fallback else None,
        tuple(round(ch.target_ma, 1) for ch in fw.channels.values()),
        tuple(round(ch.output_ma, 1) for ch in fw.channels.values()),
        tuple(round(ch.pre_swing_ma, 1) for ch in fw.channels.values()),
    )
    return discrete_key(world) + ages + device_ages


def quiescent(world: World) -> bool:
    """Nothing is pending on any timer: waiting changes nothing."""
    fw = world.fw
    if fw.state.in_fallback or fw.sit_down_pending:
        return False
    if any(abs(ch.output_ma - ch.target_ma) >= 0.05 for ch in fw.channels.values()):
        return False
    ex = fw.executor
    if ex is None:
        return True
    core = ex.core
    if core.state in (
        WalkerState.STAND_UP,
        WalkerState.SWING_LEFT,
        WalkerState.SWING_RIGHT,
        WalkerState.SIT_DOWN,
    ):
        return False
    if core.state is WalkerState.STANCE and core.spec.kind is ProgramKind.STAND:
        return False
    if core._return_role is not None or core.exercising or core._rest_until_s is not None:
        return False
    keys = ex.conditioner._keys.values()
    return not any(k.raw != k.confirmed or (k.confirmed and not k.stuck) for k in keys)


# --------------------------------------------------------------------- events
def seated(world: World) -> bool:
    fw = world.fw
    return (
        fw.phase is Phase.STANDBY
        and not fw.state.in_fallback
        and not fw.sit_down_pending
        and all(ch.output_ma == 0 for ch in fw.channels.values() if ch.role.is_standing)
    )


@dataclass(frozen=True)
class Alphabet:
    """Which events the search applies."""

    clicks: tuple[Control, ...] = CONTROLS
    holds: tuple[Control, ...] = HELD_CONTROLS
    faults: bool = True
    battery: bool = True


FULL = Alphabet()
# Every control but the joystick (its selections and levels change what is
# delivered, never which phase rules apply: tests/test_local_exhaustive.py
# covers it in the full alphabet to a bounded depth).
NO_JOYSTICK = Alphabet(clicks=(Control.SWING, Control.RUN), holds=(Control.SWING, Control.RUN))


def events(world: World, alphabet: Alphabet = FULL) -> list[Event]:
    out: list[Event] = []
    holding = [h for h, c in world.held.items() if c is not None]
    for handle in Handle:
        if world.held[handle] is not None:
            out.append(("release", handle))
            continue
        out.extend(("click", handle, control) for control in alphabet.clicks)
        if not holding:
            out.extend(("press", handle, control) for control in alphabet.holds)
    out += [("wait_short",), ("wait_next",)]
    if alphabet.faults:
        out += [("host_lost",)] if world.host else [("host_back",)]
        out += [("host_estop",), ("device_estop",), ("host_reset",), ("device_reset",)]
        out += [("host_remote",), ("host_local",), ("host_command",)]
    if alphabet.battery:
        out += [("battery_low",), ("battery_critical",)]
    return out


def applies(world: World, event: Event) -> bool:
    """Whether ``event`` does anything here (``apply`` is a no-op where it
    does not): decided before anything changes, so the search copies a
    state only for the events that apply to it."""
    fw = world.fw
    kind = event[0]
    if kind in ("wait_short", "wait_next"):
        return not quiescent(world)
    if kind in ("host_estop", "device_estop"):
        return fw.powered
    if kind == "host_reset":
        return world.host and fw.state is DeviceState.ESTOP
    if kind in ("host_remote", "host_local"):
        if not world.host or fw.session is None:
            return False
        return not (kind == "host_local" and fw.mode is Mode.LOCAL)
    if kind == "host_command":
        return world.host and fw.session is not None and fw.mode is Mode.LOCAL
    if kind == "battery_low":
        return fw.battery.pct >= 15.0 and fw.powered
    if kind == "battery_critical":
        return fw.battery_level < BatteryLevel.CRITICAL and fw.powered
    return True


def apply(world: World, event: Event, stats: dict[str, int]) -> bool:
    """Apply ``event`` in place; False if it does not apply here (a no-op,
    ``applies``)."""
    if not applies(world, event):
        return False
    fw = world.fw
    kind = event[0]
    now = world.now_us
    if kind == "click":
        handle, control = event[1], event[2]
        assert isinstance(handle, Handle) and isinstance(control, Control)
        fw.walker_event(handle, control, True, now)
        tick(world)
        fw.walker_event(handle, control, False, world.now_us)
    elif kind == "press":
        handle, control = event[1], event[2]
        assert isinstance(handle, Handle) and isinstance(control, Control)
        fw.walker_event(handle, control, True, now)
        world.held[handle] = control
    elif kind == "release":
        handle = event[1]
        assert isinstance(handle, Handle)
        control = world.held[handle]
        assert control is not None
        fw.walker_event(handle, control, False, now)
        world.held[handle] = None
    elif kind == "wait_short":
        _to_quantum(world)
        return True
    elif kind == "wait_next":
        start = discrete_key(world)
        for _ in range(NEXT_WAIT_MAX_US // TICK_US):
            tick(world)
            if discrete_key(world) != start:
                break
        _to_quantum(world)
        return True
    elif kind == "host_back":
        world.host = True
        if fw.powered and fw.session is None:
            fw.session = DeviceSession(0xC0FFEE42, now, now)
    elif kind == "host_lost":
        world.host = False
        if fw.session is not None:
            before = (fw.state, fw.phase, tuple(ch.target_ma for ch in fw.channels.values()))
            fw.stops.end_session(now, "host_link_lost")
            after = (fw.state, fw.phase, tuple(ch.target_ma for ch in fw.channels.values()))
            if fw.mode is Mode.LOCAL and after != before:
                raise Violation(f"a lost host changed a local-mode device: {before} -> {after}")
    elif kind == "host_estop":
        fw.stops.estop(EStopSource.CONSOLE, now, by_owner=fw.session is not None)
    elif kind == "device_estop":
        fw.press_device_estop(now)
    elif kind == "host_reset":
        fw.commands.reset_estop({"confirm": RESET_CONFIRM}, now)
    elif kind == "device_reset":
        world.fw = _quiet(
            Firmware(
                fw.profile,
                fw.store,
                reset_reason=ResetReason.WATCHDOG,
                battery=fw.battery,
                pack=ModelPack,
            )
        )
        _model_conditioner(world.fw)
        world.host = False
        stats["resets"] = stats.get("resets", 0) + 1
    elif kind in ("host_remote", "host_local"):
        local = kind == "host_local"
        was_seated = seated(world) and fw.state is not DeviceState.ESTOP
        try:
            fw.commands.apply(
                _decoded("SelectProgram", {"slot": SLOT if local else 0, "mode": int(local)}), now
            )
        except Nack as nack:
            stats[f"refused_select_{nack.code.name}"] = (
                stats.get(f"refused_select_{nack.code.name}", 0) + 1
            )
        else:
            if not was_seated:
                raise Violation(f"mode switch accepted while not seated ({fw.phase.name})")
            _model_conditioner(fw)
            stats["mode_switches"] = stats.get("mode_switches", 0) + 1
    elif kind == "host_command":
        for name, signals in DRIVING_COMMANDS:
            try:
                fw.commands.apply(_decoded(name, signals), now)
            except Nack as nack:
                if nack.code is not NackCode.LOCAL_MODE:
                    raise Violation(f"{name} in local mode refused with {nack.code.name}") from None
            else:
                raise Violation(f"{name} accepted in local mode")
    elif kind == "battery_low":
        fw.battery.soc = min(fw.battery.soc, 0.14)
    elif kind == "battery_critical":
        fw.battery.set_usable_mas(0.9 * fw.critical_mas(), fw.standing_load_ma())
    else:
        raise ValueError(event)
    _to_quantum(world)
    return True


def _to_quantum(world: World) -> None:
    """Tick at least once, then on to the next quantum boundary."""
    tick(world)
    while world.now_us % QUANTUM_US:
        tick(world)


_catalog = load_catalog()


def _decoded(name: str, signals: Mapping[str, float | int]) -> Decoded:
    return Decoded(name, _catalog.frame_id(name), 0, signals, True)


# ------------------------------------------------------------- reach seated
def reaches_seated(
    world: World,
    memo: dict[tuple[Hashable, ...], bool],
    limit: int = 40,
    frozen: bytes | None = None,
) -> bool:
    """Release everything, wait, and press run when standing still: the
    patient sits without a fall (the per-tick invariants hold on the way).
    ``world`` is left as it is: the walk is on a copy (``thaw(frozen)`` if
    the caller has ``world`` frozen already)."""
    first = state_key(world)
    if first in memo:
        return memo[first]
    path: list[tuple[Hashable, ...]] = []
    w = thaw(frozen) if frozen is not None else clone(world)
    result = False
    for _ in range(limit):
        key = state_key(w)
        if key in memo:
            result = memo[key]
            break
        path.append(key)
        if seated(w):
            result = True
            break
        held = [h for h, c in w.held.items() if c is not None]
        if held:
            apply(w, ("release", held[0]), {})
            continue
        ex = w.fw.executor
        standing_still = w.fw.state is DeviceState.ARMED and w.fw.phase in (
            Phase.STANCE,
            Phase.STAND_UP,
        )
        if (
            standing_still
            and ex is not None
            and ex.core.state
            in (
                WalkerState.STANCE,
                WalkerState.STAND_UP,
            )
            and ex.core._return_role is None
        ):
            apply(w, ("press", ex.core.run_handle, Control.RUN), {})
            apply(w, ("release", ex.core.run_handle), {})
            continue
        if not apply(w, ("wait_next",), {}):
            apply(w, ("wait_short",), {})
    for key in path:
        memo[key] = result
    return result


# ----------------------------------------------------------------------- BFS
@dataclass
class Report:
    states: int = 0
    transitions: int = 0
    depth: int = 0
    closed: bool = False
    max_frontier: int = 0
    local_refusals: int = 0
    seconds: float = 0.0
    by_phase: dict[str, int] = field(default_factory=dict)
    stats: dict[str, int] = field(default_factory=dict)


def explore(
    world0: World,
    max_depth: int,
    alphabet: Alphabet = FULL,
    progress: Callable[[int, int, int], None] | None = None,
) -> Report:
    started = time.perf_counter()
    report = Report()
    seen: set[tuple[Hashable, ...]] = {state_key(world0)}
    seated_memo: dict[tuple[Hashable, ...], bool] = {}
    # The frontier is frozen (``freeze``): each event applies to a fresh
    # copy, thawed from the bytes, and only the events that do something
    # here (``applies``) get one. The last event's copy is the one the
    # events were read from (nothing else changes it).
    frozen0 = freeze(world0)
    frontier: list[tuple[bytes, tuple[Event, ...]]] = [(frozen0, ())]
    _visit(world0, (), report, seated_memo, frozen0)
    for depth in range(1, max_depth + 1):
        nxt: list[tuple[bytes, tuple[Event, ...]]] = []
        found = 0  # new states at this depth (nxt holds them but after the last)
        last_depth = depth == max_depth
        for frozen, path in frontier:
            base = thaw(frozen)
            todo = [e for e in events(base, alphabet) if applies(base, e)]
            for i, event in enumerate(todo):
                w = base if i == len(todo) - 1 else thaw(frozen)
                try:
                    applied = apply(w, event, report.stats)
                except Violation as exc:
                    raise Violation(f"{exc}\n  after {[*path, event]}") from None
                assert applied, event  # applies() said so
                report.transitions += 1
                key = state_key(w)
                if key in seen:
                    continue
                seen.add(key)
                found += 1
                # Not expanded after the last depth: no need to freeze it.
                frozen_w = None if last_depth else freeze(w)
                _visit(w, (*path, event), report, seated_memo, frozen_w)
                if frozen_w is not None:
                    nxt.append((frozen_w, (*path, event)))
        report.depth = depth
        report.max_frontier = max(report.max_frontier, found)
        if progress is not None:
            progress(depth, len(seen), report.transitions)
        frontier = nxt
        if not found:
            report.closed = True
            break
    report.states = len(seen)
    report.seconds = time.perf_counter() - started
    return report


def _visit(
    world: World,
    path: tuple[Event, ...],
    report: Report,
    memo: dict[tuple[Hashable, ...], bool],
    frozen: bytes | None = None,
) -> None:
    name = world.fw.phase.name
    report.by_phase[name] = report.by_phase.get(name, 0) + 1
    report.local_refusals = max(report.local_refusals, world.fw.local_refusals)
    try:
        ok = reaches_seated(world, memo, frozen=frozen)
    except Violation as exc:
        raise Violation(f"on the way to seated: {exc}\n  from {list(path)}") from None
    if not ok:
        raise Violation(f"cannot reach seated from {world.fw.phase.name} after {list(path)}")


# --------------------------------------------------------------- programmes
def model_program(image: ProgramImage) -> ProgramImage:
    """The programme with every timer a small multiple of the quantum (the
    structure of its state machine is unchanged; only durations shrink)."""
    core = replace(
        image.core,
        stand_up_ramp_s=0.3,
        swing_s=0.3,
        quad_return_ramp_s=0.1,
        sit_down_ramp_s=0.5,
        repeat_delay_s=0.2,
        repeat_every_s=0.1,
    )
    if core.kind is ProgramKind.STAND:
        core = replace(core, stand_s=0.5, rest_s=0.3, bouts=2)
    elif core.kind is ProgramKind.SIT:
        core = replace(
            core, ramp_up_s=0.2, on_s=0.2, ramp_down_s=0.2, off_s=0.2, repetitions=2, total_s=1.0
        )
    return replace(image, core=core)


def model_config(config: SafetyConfig) -> SafetyConfig:
    """The configuration with its device timers on the quantum too."""
    return replace(config, grace_ms=200, ramp_down_ms=500, max_swing_ms=500, min_sit_down_ms=500)


def standing_roles(config: SafetyConfig) -> list[int]:
    return [ch.channel for ch in config.channels if ch.role is not Role.NONE]
