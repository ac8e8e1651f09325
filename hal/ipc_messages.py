"""The messages between the processes (the host loop, the console, the
virtual device's keeper), typed and versioned, and their one wire form: a
JSON object on one line, ``{"type": NAME, "v": VERSION, ...fields}``.

Both ends use these types: the sender builds a message (a field added on
one side and not the other is a type error, not a ``KeyError`` in the
receiver), :func:`encode` writes it, :func:`decode` checks a received line
against the type its ``type`` names and raises :class:`IpcMessageError`
naming the message and the field that was wrong. A receiver logs and drops
such a line; nothing a peer writes can crash it.

The commands the console sends the loop are ``control.ipc_commands``'s (the
same rules, older); these are what comes back, plus the device's plant.

The session record on disk is not this: the console records
:func:`fields_of` a message (the wire object without ``v``), the form it
recorded before these types existed, so the readers of old records read
new ones unchanged."""

from __future__ import annotations

import json
import math
import types
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields
from typing import (
    Any,
    ClassVar,
    Generic,
    Protocol,
    TypeVar,
    Union,
    get_args,
    get_origin,
    get_type_hints,
)

import numpy as np
import numpy.typing as npt

from hal.errors import HalError
from hal.events import EventKind

# A JSON value whose shape is the sender's business (statistics, the
# standing controller's status): checked to be JSON, not field by field.
Json = Any
_OMIT_NONE = {"omit_none": True}  # absent on the wire (and in the record) when None


class Typed(Protocol):
    """Any message of a vocabulary: a frozen dataclass with its wire name and version."""

    __dataclass_fields__: ClassVar[dict[str, Any]]
    message_type: ClassVar[str]
    version: ClassVar[int]


class IpcMessageError(HalError, ValueError):
    """A line that is not a message this receiver knows: ``message`` is its
    type (``""`` if none could be read), ``field`` the field at fault."""

    def __init__(self, message: str, field_name: str, why: str) -> None:
        where = f"{message or 'message'}: " + (f"field {field_name!r}: " if field_name else "")
        super().__init__(where + why)
        self.message = message
        self.field = field_name


@dataclass(frozen=True)
class Ready:
    """The loop has programmed and armed the device: the session may start."""

    realtime: list[str]
    link: str
    patient: str
    channels: dict[int, dict[str, str | float]]  # role, ceiling_ma, pulse_width_us, frequency_hz
    bench_force: bool
    allow_no_fallback: bool
    lsl: bool
    sensors: str | None
    controller: str
    message_type: ClassVar[str] = "ready"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class Event:
    """A loop event (a transition, a refusal, a fault...); ``detail`` is
    the clinician's sentence, rendered from what the event is about."""

    t_s: float | None
    kind: EventKind
    detail: str
    # What it is about, for code to read instead of the sentence: the
    # channel, and a standing controller's notice kind
    # (control.controller_notices.NoticeKind).
    channel: int | None = field(default=None, metadata=_OMIT_NONE)
    notice: str | None = field(default=None, metadata=_OMIT_NONE)
    message_type: ClassVar[str] = "event"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class Status:
    """The loop's answer to a status command."""

    state: str
    steps: int
    latched: str | None
    commanded_ma: dict[int, float]
    ceilings_ma: dict[int, float]
    stats: dict[str, float]
    worst: Json
    ipc_dropped: int
    inputs_dropped: int
    message_type: ClassVar[str] = "status"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class Error:
    """Why the loop could not start (``cause``: config, profile, refused;
    none: the link), or a command line it could not read."""

    detail: str
    cause: str | None = field(default=None, metadata=_OMIT_NONE)
    message_type: ClassVar[str] = "error"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class Done:
    """The loop's last line: how the session ended and its statistics."""

    stats: dict[str, float]
    worst: Json
    ipc_dropped: int
    ended: str
    reason: str | None
    sat_down: bool
    inputs_dropped: int
    message_type: ClassVar[str] = "done"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class CommandOutcome:
    """One command exchange with the device (hal.host_link.CommandRecord)."""

    name: str
    signals: dict[str, float]
    seq: int
    outcome: str
    code: str
    field: str
    t_host_ns: int
    rtt_ms: float
    t_device_us: int | None
    message_type: ClassVar[str] = "command"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class Telemetry:
    """The loop's view at 20 Hz; the bench sensors' readings when it has them."""

    t_s: float
    t_host_ns: int
    t_device_us: int | None
    state: str
    steps: int
    latched: str | None
    commanded_ma: dict[int, float]
    reported_ma: dict[int, float]
    force_n: dict[int, float] | None
    device_alive: bool
    device_state: str | None
    battery: str
    battery_time_left_min: float | None
    stance: Json
    knee_flexion_deg: dict[str, float] | None = field(default=None, metadata=_OMIT_NONE)
    sensor_age_s: float | None = field(default=None, metadata=_OMIT_NONE)
    # The walker handles' load cells ("l", "r"; None: that handle has no
    # reading, its cell absent or faulted); absent without load cells.
    handle_load_n: dict[str, float | None] | None = field(default=None, metadata=_OMIT_NONE)
    message_type: ClassVar[str] = "telemetry"
    # 2: handle_load_n (a version-1 receiver would refuse the field unknown).
    version: ClassVar[int] = 2


@dataclass(frozen=True)
class Pulse:
    channel: int
    current_ma: float
    t_device_us: int
    t_host_ns: int
    message_type: ClassVar[str] = "pulse"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class Mwave:
    """One pulse's M-wave features (control.emg_monitor.MWaveFeature); a
    value that is not finite travels as None."""

    channel: int
    t_s: float
    valid: bool
    reason: str
    ptp_mv: float | None
    latency_ms: float | None
    duration_ms: float | None
    area_mv_ms: float | None
    ptp_norm: float | None
    fatigue_index: float | None
    force_ratio: float | None
    force_ratio_sd: float | None
    message_type: ClassVar[str] = "mwave"
    version: ClassVar[int] = 1


@dataclass(frozen=True, eq=False)
class Emg:
    """A block of EMG. The sender hands over the array as it is: the
    writer rounds it to 0.1 µV and lists it, a lost sample (NaN) as null;
    decoded, it is the list."""

    channel: int
    t0_s: float
    sample_rate_hz: float
    samples_mv: list[float | None] | npt.NDArray[np.float64]
    message_type: ClassVar[str] = "emg"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class PlantForce:
    """The simulated patient's force per channel (newtons), from the process
    that owns the plant (the virtual device), every 100 ms."""

    t_device_us: int
    force_n: dict[int, float]
    message_type: ClassVar[str] = "plant_force"
    version: ClassVar[int] = 1


Message = (
    Ready | Event | Status | Error | Done | CommandOutcome | Telemetry | Pulse | Mwave | Emg
) | PlantForce
MESSAGE_TYPES: tuple[type[Message], ...] = (
    Ready, Event, Status, Error, Done, CommandOutcome, Telemetry, Pulse, Mwave, Emg, PlantForce,
)  # fmt: skip
# The loop's stream lines: the ones dropped (and counted) when its reader falls behind.
STREAM_TYPES = frozenset({Telemetry.message_type, Pulse.message_type, Mwave.message_type})


# ------------------------------------------------------------------ encode
def _listed(obj: object) -> object:
    """An array (EMG samples) rounded and listed, here on the writer's
    thread: on the loop's it cost up to a millisecond per tick."""
    if isinstance(obj, np.ndarray):
        return [None if v != v else v for v in np.round(obj.astype(float), 4).tolist()]
    return str(obj)


def fields_of(msg: Typed) -> dict[str, Any]:
    """The message as the JSON object it travels as, without the version:
    also what the session record keeps of it."""
    out: dict[str, Any] = {"type": msg.message_type}
    for f in fields(msg):
        value = getattr(msg, f.name)
        if value is None and f.metadata.get("omit_none"):
            continue
        out[f.name] = value
    return out


def encode(msg: Typed) -> str:
    """One line (newline included). Cheap on the sender's side if called
    on a writer thread: arrays are listed here."""
    body = fields_of(msg)
    return json.dumps({"type": body.pop("type"), "v": msg.version, **body}, default=_listed) + "\n"


# ------------------------------------------------------------------ decode
Check = Callable[[object, str], Any]  # (value, where) -> the value for the message, or raises


class _Wrong(Exception):
    """A value at ``where`` (a field, or a path inside one) that is wrong;
    never leaves ``decode``, which names it in an ``IpcMessageError``."""

    def __init__(self, where: str, why: str) -> None:
        super().__init__(why)
        self.where, self.why = where, why


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _plain(kind: type, name: str) -> Check:
    def check(value: object, where: str) -> object:
        if kind is float and (_is_int(value) or isinstance(value, float)):
            return value
        if kind is int and _is_int(value):
            return value
        if kind not in (int, float) and isinstance(value, kind):
            return value
        raise _Wrong(where, f"expected {name}, got {value!r:.60}")

    return check


def _none(value: object, where: str) -> object:
    if value is not None:
        raise _Wrong(where, f"expected null, got {value!r:.60}")
    return None


def _json(value: object, where: str) -> object:
    return value  # anything json.loads made is JSON


def _enum(kind: type[EventKind]) -> Check:
    allowed = ", ".join(k.value for k in kind)

    def check(value: object, where: str) -> object:
        try:
            if isinstance(value, str):
                return kind(value)
        except ValueError:
            pass
        raise _Wrong(where, f"{value!r:.60} is not one of: {allowed}")

    return check


def _union(options: list[Check], names: str) -> Check:
    def check(value: object, where: str) -> object:
        deeper: _Wrong | None = None
        for option in options:
            try:
                return option(value, where)
            except _Wrong as wrong:
                # An object or list of the right shape, wrong inside: say where.
                if wrong.where != where:
                    deeper = wrong
        if deeper is not None:
            raise deeper
        raise _Wrong(where, f"expected {names}, got {value!r:.60}")

    return check


def _listing(item: Check) -> Check:
    def check(value: object, where: str) -> object:
        if not isinstance(value, list):
            raise _Wrong(where, f"expected a list, got {value!r:.60}")
        return [item(v, f"{where}[{i}]") for i, v in enumerate(value)]

    return check


def _mapping(int_keys: bool, item: Check) -> Check:
    def key(k: str, where: str) -> object:
        if not int_keys:
            return k
        try:
            return int(k)
        except ValueError:
            raise _Wrong(where, f"key {k!r:.30} is not a channel number") from None

    def check(value: object, where: str) -> object:
        if not isinstance(value, dict):
            raise _Wrong(where, f"expected an object, got {value!r:.60}")
        return {key(k, where): item(v, f"{where}[{k!r:.30}]") for k, v in value.items()}

    return check


def _checker(annotation: object) -> Check:
    """The check of one field's annotation (the forms these types use)."""
    origin = get_origin(annotation)
    if annotation is Any:
        return _json
    if annotation is type(None):
        return _none
    if annotation is EventKind:
        return _enum(EventKind)
    if annotation in (int, float, str, bool):
        assert isinstance(annotation, type)
        return _plain(annotation, annotation.__name__)
    if origin in (types.UnionType, Union):
        args = [a for a in get_args(annotation) if get_origin(a) is not np.ndarray]
        names = " or ".join(
            getattr(a, "__name__", str(a)).replace("NoneType", "null") for a in args
        )
        return _union([_checker(a) for a in args], names)
    if origin is list:
        (item,) = get_args(annotation)
        return _listing(_checker(item))
    if origin is dict:
        key, item = get_args(annotation)
        return _mapping(key is int, _checker(item))
    raise TypeError(f"no wire check for {annotation!r}")


@dataclass(frozen=True)
class _Schema:
    kind: type[Any]
    checks: dict[str, Check]
    required: frozenset[str]


def _schema(kind: type[Typed]) -> _Schema:
    hints = get_type_hints(kind)
    own = fields(kind)
    return _Schema(
        kind,
        {f.name: _checker(hints[f.name]) for f in own},
        frozenset(f.name for f in own if f.default is MISSING),
    )


M = TypeVar("M", bound=Typed)


class Vocabulary(Generic[M]):
    """The message types one receiver knows (the loop's, the bench plant's):
    a type name means one schema within a vocabulary, so two conversations
    may each have their own ``pulse``."""

    def __init__(self, kinds: tuple[type[M], ...]) -> None:
        self.kinds = kinds
        self.schemas = {k.message_type: _schema(k) for k in kinds}

    def decode(self, line: str | bytes) -> M:
        """One received line as its message; IpcMessageError naming what was wrong."""
        return self.decode_object(parse(line))

    def decode_object(self, obj: object) -> M:
        """A parsed line as its message. A receiver that keeps the JSON
        object as it came (the console's record and page) checks it with
        this first."""
        if not isinstance(obj, dict):
            raise IpcMessageError("", "", f"expected a JSON object, got {type(obj).__name__}")
        name = obj.get("type")
        if not isinstance(name, str):
            raise IpcMessageError("", "type", f"expected a message type, got {name!r:.60}")
        schema = self.schemas.get(name)
        if schema is None:
            known = ", ".join(self.schemas)
            raise IpcMessageError(name, "type", f"unknown message type (known: {known})")
        version = obj.get("v")
        if version != schema.kind.version or not _is_int(version):
            raise IpcMessageError(
                name, "v", f"version {version!r:.20} (this receiver speaks {schema.kind.version})"
            )
        values = {k: v for k, v in obj.items() if k not in ("type", "v")}
        missing = sorted(schema.required - values.keys())
        if missing:
            raise IpcMessageError(name, missing[0], "missing")
        unknown = sorted(values.keys() - schema.checks.keys())
        if unknown:
            raise IpcMessageError(name, unknown[0], "not a field of this message")
        try:
            checked: dict[str, Any] = {k: schema.checks[k](v, k) for k, v in values.items()}
        except _Wrong as wrong:
            raise IpcMessageError(name, wrong.where, wrong.why) from None
        message: M = schema.kind(**checked)
        return message


LOOP: Vocabulary[Message] = Vocabulary(MESSAGE_TYPES)
SCHEMAS: dict[str, _Schema] = LOOP.schemas


def decode(line: str | bytes) -> Message:
    """One line from the loop (or the device's plant) as its message."""
    return LOOP.decode(line)


def parse(line: str | bytes) -> object:
    """A received line as JSON (what :func:`decode_object` then checks)."""
    try:
        return json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise IpcMessageError("", "", f"not JSON ({exc})") from exc


def decode_object(obj: object) -> Message:
    """A parsed line from the loop as its message (:meth:`Vocabulary.decode_object`)."""
    return LOOP.decode_object(obj)


def finite_or_none(value: float) -> float | None:
    """NaN and infinities are not JSON: they travel as None."""
    return value if math.isfinite(value) else None
