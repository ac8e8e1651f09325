"""A USB gamepad or joystick as the walker handles, mapped by a config file
(``configs/input/*.yaml``, kind ``gamepad_map``).

The mapping is pure and tested with synthetic events; reading a real device
uses evdev on Linux (``pip install evdev``; not a dependency, imported only
when a device is opened). Analogue axes get a dead-band with hysteresis, so a
stick resting near the threshold does not chatter; unlike the walker units,
a gamepad has no hardware debounce, so its RawInputs should go through an
InputConditioner with a non-zero debounce."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Self

from pydantic import Field, model_validator

from hal.config_loader import FrozenModel, load_model
from hal.protocol import Control, Handle
from hal.walker import RawInput

ControlName = Literal["lateral", "medial", "forward", "backward", "swing", "run"]


class AxisMap(FrozenModel):
    code: str = Field(pattern=r"^ABS_[A-Z0-9_]+$")
    handle: Literal["left", "right"]
    negative: ControlName
    positive: ControlName


class ButtonMap(FrozenModel):
    code: str = Field(pattern=r"^(BTN|KEY)_[A-Z0-9_]+$")
    handle: Literal["left", "right"]
    control: ControlName


class GamepadMap(FrozenModel):
    schema_version: Literal[1]
    kind: Literal["gamepad_map"]
    name: str = Field(min_length=1, max_length=64)
    axes: list[AxisMap] = Field(default_factory=list)
    buttons: list[ButtonMap] = Field(default_factory=list)
    deadband: float = Field(0.35, gt=0, lt=1)
    hysteresis: float = Field(0.1, ge=0, lt=0.5)

    @model_validator(mode="after")
    def _sane(self) -> Self:
        if self.hysteresis >= self.deadband:
            raise ValueError(
                f"hysteresis {self.hysteresis:g} must be below deadband {self.deadband:g}"
            )
        codes = [a.code for a in self.axes] + [b.code for b in self.buttons]
        dupes = {c for c in codes if codes.count(c) > 1}
        if dupes:
            raise ValueError(f"codes mapped twice: {sorted(dupes)}")
        return self


def load_gamepad_map(path: str) -> GamepadMap:
    return load_model(GamepadMap, path)


@dataclass
class _AxisState:
    negative: bool = False
    positive: bool = False


class GamepadMapper:
    def __init__(self, mapping: GamepadMap) -> None:
        self.mapping = mapping
        self._axes = {a.code: a for a in mapping.axes}
        self._buttons = {b.code: b for b in mapping.buttons}
        self._state: dict[str, _AxisState] = {}
        self.ignored = 0

    def axis(self, code: str, value: float, t_s: float) -> list[RawInput]:
        """``value`` normalised to -1..1."""
        axis = self._axes.get(code)
        if axis is None or not -1.5 <= value <= 1.5:
            self.ignored += 1
            return []
        st = self._state.setdefault(code, _AxisState())
        on, off = self.mapping.deadband, self.mapping.deadband - self.mapping.hysteresis
        handle = Handle[axis.handle.upper()]
        out = []
        for side, active, name in (
            ("negative", st.negative, axis.negative),
            ("positive", st.positive, axis.positive),
        ):
            v = -value if side == "negative" else value
            now = v > on if not active else v > off
            if now != active:
                setattr(st, side, now)
                out.append(RawInput(t_s, handle, Control[name.upper()], now))
        return out

    def button(self, code: str, pressed: bool, t_s: float) -> list[RawInput]:
        b = self._buttons.get(code)
        if b is None:
            self.ignored += 1
            return []
        return [RawInput(t_s, Handle[b.handle.upper()], Control[b.control.upper()], pressed)]


def open_evdev(
    path: str, mapper: GamepadMapper, sink: Callable[[RawInput], None], clock: Callable[[], float]
) -> threading.Thread:
    """Read a Linux input device in a thread and feed mapped inputs to sink."""
    try:
        import evdev  # type: ignore[import-not-found]
    except ImportError as exc:  # pragma: no cover - depends on the machine
        raise RuntimeError("reading a gamepad needs evdev: pip install evdev") from exc
    device: Any = evdev.InputDevice(path)
    ranges = {
        evdev.ecodes.ABS[code]: info
        for code, info in device.capabilities().get(evdev.ecodes.EV_ABS, [])
    }

    def normalise(code: str, raw: int) -> float:
        info = ranges.get(code)
        if info is None or info.max == info.min:
            return 0.0
        return float(2 * (raw - info.min) / (info.max - info.min) - 1)

    def run() -> None:  # pragma: no cover - needs hardware
        for ev in device.read_loop():
            if ev.type == evdev.ecodes.EV_ABS:
                code = evdev.ecodes.ABS[ev.code]
                for raw in mapper.axis(code, normalise(code, ev.value), clock()):
                    sink(raw)
            elif ev.type == evdev.ecodes.EV_KEY:
                names = evdev.ecodes.BTN.get(ev.code) or evdev.ecodes.KEY.get(ev.code)
                name = names[0] if isinstance(names, list) else names
                for raw in mapper.button(str(name), ev.value != 0, clock()):
                    sink(raw)

    thread = threading.Thread(target=run, name="gamepad", daemon=True)
    thread.start()
    return thread
