"""The commands a console (or the bench, or a test) sends the host loop
process, one JSON line each on its stdin: typed, versioned, checked once.

A line is ``{"v": 1, "cmd": NAME, ...fields}``; ``v`` may be left out and
means 1 (every sender before the version existed spoke 1). A line of another
version is refused with both versions named, never guessed at. The same
types are what the sender builds (``encode_command``), so a field added on
one side and not the other is a type error, not a silent ``KeyError`` in the
loop."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, ClassVar, TypeGuard

from control.errors import ControlError
from hal import hardware_limits as hw
from hal.protocol import Control, Handle

IPC_VERSION = 1
CONTROLS = {"run", "swing", "lateral", "medial", "forward", "backward"}
HANDLES = {"left", "right"}
DEFAULT_HOLD_S = 0.1
MAX_HOLD_S = 60.0


class IpcError(ControlError, ValueError):
    pass


@dataclass(frozen=True)
class Estop:
    """All outputs 0, latched."""

    name: ClassVar[str] = "estop"


@dataclass(frozen=True)
class Reset:
    """Reset the emergency stop (standby, disarmed: arm next)."""

    name: ClassVar[str] = "reset"


@dataclass(frozen=True)
class Status:
    """Answer with one status line."""

    name: ClassVar[str] = "status"


@dataclass(frozen=True)
class Stop:
    """Leave the loop (outputs off, disarmed)."""

    name: ClassVar[str] = "stop"


@dataclass(frozen=True)
class Arm:
    name: ClassVar[str] = "arm"


@dataclass(frozen=True)
class Disarm:
    """Refused by the loop unless seated (STANDBY)."""

    name: ClassVar[str] = "disarm"


@dataclass(frozen=True)
class OwnerGone:
    """Not sent by anyone: the loop's reader makes it when stdin closes (the
    console went away); the loop then leaves once the patient is seated."""

    name: ClassVar[str] = "owner_gone"


@dataclass(frozen=True)
class SetCeiling:
    """Refused with the reason if out of range; applied to host and device."""

    channel: int
    ceiling_ma: float
    name: ClassVar[str] = "set_ceiling"


@dataclass(frozen=True)
class Press:
    """A walker control pressed for ``hold_s``. ``t_host_ns``: when it was
    pressed, on the sender's ``time.monotonic_ns()`` (one host, one clock);
    a press older than ``control.input_age.MAX_INPUT_AGE_S`` when the loop
    sees it never acts. Without it: when the loop reads it."""

    handle: Handle
    control: Control
    hold_s: float = DEFAULT_HOLD_S
    t_host_ns: int | None = None
    name: ClassVar[str] = "press"


Command = Estop | Reset | Status | Stop | Arm | Disarm | OwnerGone | SetCeiling | Press
_BARE: dict[str, Command] = {
    c.name: c for c in (Estop(), Reset(), Status(), Stop(), Arm(), Disarm())
}


def _is_int(value: object) -> TypeGuard[int]:
    return isinstance(value, int) and not isinstance(value, bool)


def _set_ceiling(msg: dict[str, Any]) -> SetCeiling:
    channel, ceiling = msg.get("channel"), msg.get("ceiling_ma")
    if not _is_int(channel) or not 1 <= channel <= hw.MAX_CHANNELS:
        # The loop checks it against the device's own channel count.
        raise IpcError(f"set_ceiling: channel {channel!r} (allowed: 1-{hw.MAX_CHANNELS})")
    if (
        not isinstance(ceiling, int | float)
        or isinstance(ceiling, bool)
        or not math.isfinite(ceiling)
        or ceiling not in hw.CURRENT_MA
    ):
        raise IpcError(f"set_ceiling: ceiling_ma {ceiling!r} (allowed: {hw.CURRENT_MA.text('mA')})")
    return SetCeiling(channel, float(ceiling))


def _press(msg: dict[str, Any]) -> Press:
    handle, control = msg.get("handle"), msg.get("control")
    if not isinstance(handle, str) or handle not in HANDLES:
        raise IpcError(f"press: handle {handle!r} (allowed: left, right)")
    if not isinstance(control, str) or control not in CONTROLS:  # fuzz: a dict is unhashable
        raise IpcError(f"press: control {control!r} (allowed: {', '.join(sorted(CONTROLS))})")
    hold = msg.get("hold_s", DEFAULT_HOLD_S)
    if not isinstance(hold, int | float) or isinstance(hold, bool) or not 0 < hold <= MAX_HOLD_S:
        raise IpcError(f"press: hold_s {hold!r} (allowed: >0-60 s)")
    pressed = msg.get("t_host_ns")
    if pressed is not None and (not _is_int(pressed) or pressed < 0):
        raise IpcError(f"press: t_host_ns {pressed!r} (allowed: the sender's monotonic ns)")
    return Press(Handle[handle.upper()], Control[control.upper()], float(hold), pressed)


def parse_command(line: str) -> Command:
    """One stdin line as a command; IpcError naming what was wrong."""
    try:
        msg = json.loads(line)
    except json.JSONDecodeError as exc:
        raise IpcError(f"not JSON: {exc.msg} at column {exc.colno}") from exc
    if not isinstance(msg, dict) or not isinstance(msg.get("cmd"), str):
        raise IpcError("expected an object with a string 'cmd'")
    version = msg.get("v", IPC_VERSION)
    if version != IPC_VERSION or isinstance(version, bool):
        raise IpcError(f"command version {version!r} (this loop speaks {IPC_VERSION})")
    cmd = msg["cmd"]
    if cmd in _BARE:
        return _BARE[cmd]
    if cmd == SetCeiling.name:
        return _set_ceiling(msg)
    if cmd == Press.name:
        return _press(msg)
    raise IpcError(f"unknown cmd {cmd!r}")


def command_fields(cmd: Command) -> dict[str, Any]:
    """The command as the JSON object it travels as (without the version):
    also what the console's session record keeps of it."""
    fields: dict[str, Any] = {"cmd": cmd.name}
    if isinstance(cmd, SetCeiling):
        fields |= {"channel": cmd.channel, "ceiling_ma": cmd.ceiling_ma}
    elif isinstance(cmd, Press):
        fields |= {
            "handle": cmd.handle.name.lower(),
            "control": cmd.control.name.lower(),
            "hold_s": cmd.hold_s,
        }
        if cmd.t_host_ns is not None:
            fields["t_host_ns"] = cmd.t_host_ns
    return fields


def encode_command(cmd: Command) -> str:
    """One line for the loop's stdin (newline included)."""
    if isinstance(cmd, OwnerGone):
        raise IpcError("owner_gone is the loop's own, never sent")
    return json.dumps({"v": IPC_VERSION, **command_fields(cmd)}) + "\n"
