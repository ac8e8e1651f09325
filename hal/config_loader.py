"""Load a YAML file into a frozen pydantic model, or fail with one message that
names the file, each bad field, its value and what is allowed.

Every config file carries ``schema_version`` and ``kind``; loading never uses
anything but ``yaml.safe_load``."""

from __future__ import annotations

import math
import pickle
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any, TypeVar

import annotated_types
import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from hal.errors import HalError

M = TypeVar("M", bound=BaseModel)


MAX_CONFIG_CHARS = 1_000_000
# Parsed documents by their text. Why: PyYAML's pure-Python parser takes
# about 11 ms for the Giat parameter file, and an evaluation's stands read
# the same plant files again for every patient and strategy (17 % of the
# harness's CPU). A hit returns a fresh copy (a pickle round trip, 0.04 ms),
# so a caller may change what it gets; a text that fails to parse is never
# stored, so every bad file is parsed, and refused, again.
_PARSED: OrderedDict[str, bytes] = OrderedDict()
_PARSED_MAX = 64
_PARSED_LOCK = threading.Lock()  # the console's server threads load configs too


class FrozenModel(BaseModel):
    """Base of every config model: immutable, unknown keys refused."""

    model_config = ConfigDict(
        frozen=True, extra="forbid", strict=False, validate_default=True, defer_build=True
    )


class ConfigError(HalError, ValueError):
    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = source
        self.problems = problems
        lines = "\n".join(f"  - {p}" for p in problems)
        super().__init__(f"{source}: invalid configuration\n{lines}")


_UNITS = {
    "_ma": "mA",
    "_hz": "Hz",
    "_us": "µs",
    "_ms": "ms",
    "_s": "s",
    "_cm2": "cm²",
    "_pct": "%",
    "_n": "N",
}


def _unit_of(name: str) -> str:
    for suffix, unit in _UNITS.items():
        if name.endswith(suffix):
            return f" {unit}"
    return ""


def _fmt(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) and math.isfinite(value) else str(value)


def _field_bounds(model: type[BaseModel], loc: tuple[int | str, ...]) -> str | None:
    """The allowed range of the field at ``loc``, from its Field(ge=, le=) metadata."""
    current: Any = model
    info = None
    for part in loc:
        if isinstance(part, int):
            continue
        if not (isinstance(current, type) and issubclass(current, BaseModel)):
            return None
        info = current.model_fields.get(part)
        if info is None:
            return None
        current = _inner_model(info.annotation)
    if info is None:
        return None
    lo: Any = None
    hi: Any = None
    lo_open = hi_open = False
    for meta in info.metadata:
        if isinstance(meta, annotated_types.Ge):
            lo = meta.ge
        elif isinstance(meta, annotated_types.Gt):
            lo, lo_open = meta.gt, True
        elif isinstance(meta, annotated_types.Le):
            hi = meta.le
        elif isinstance(meta, annotated_types.Lt):
            hi, hi_open = meta.lt, True
    if lo is None and hi is None:
        return None
    unit = _unit_of(str(loc[-1]))
    if lo is not None and hi is not None:
        return (
            f"allowed {'>' if lo_open else ''}{_fmt(lo)}–{'<' if hi_open else ''}{_fmt(hi)}{unit}"
        )
    if lo is not None:
        return f"allowed {'>' if lo_open else '≥'} {_fmt(lo)}{unit}"
    return f"allowed {'<' if hi_open else '≤'} {_fmt(hi)}{unit}"


def _inner_model(annotation: Any) -> Any:
    args = getattr(annotation, "__args__", None)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in args or ():
        inner = _inner_model(arg)
        if inner is not None:
            return inner
    return None


def format_loc(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def describe_validation_error(model: type[BaseModel], exc: ValidationError) -> list[str]:
    problems = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        where = format_loc(loc)
        kind = err["type"]
        if kind == "missing":
            problems.append(f"{where}: missing required field")
            continue
        if kind == "extra_forbidden":
            problems.append(f"{where}: unknown key (value {err.get('input')!r})")
            continue
        msg = err["msg"].removeprefix("Value error, ")
        value = err.get("input")
        bounds = _field_bounds(model, loc)
        text = f"{where} = {value!r}: {msg}"
        if bounds and bounds not in msg:
            text += f" ({bounds})"
        problems.append(text)
    return problems


def read_yaml(path: Path) -> dict[str, Any]:
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(source, [f"cannot read file: {exc.strerror or exc}"]) from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(source, [f"not UTF-8 text: {exc}"]) from exc
    return parse_yaml(text, source)


def parse_yaml(text: str, source: str) -> dict[str, Any]:
    if len(text) > MAX_CONFIG_CHARS:
        raise ConfigError(source, [f"{len(text)} characters: larger than any configuration"])
    with _PARSED_LOCK:
        cached = _PARSED.get(text)
        if cached is not None:
            _PARSED.move_to_end(text)
    if cached is not None:
        copy: dict[str, Any] = pickle.loads(cached)  # stored only once it was a mapping
        return copy
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(source, [f"{where}YAML syntax error: {problem}"]) from exc
    except RecursionError as exc:
        raise ConfigError(source, ["nested too deeply to be a configuration"]) from exc
    if not isinstance(data, dict):
        raise ConfigError(source, [f"top level must be a mapping, got {type(data).__name__}"])
    stored = pickle.dumps(data)
    with _PARSED_LOCK:
        _PARSED[text] = stored
        if len(_PARSED) > _PARSED_MAX:
            _PARSED.popitem(last=False)
    return data


def validate_model(model: type[M], data: dict[str, Any], source: str) -> M:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(source, describe_validation_error(model, exc)) from exc


def load_model(model: type[M], path: Path | str) -> M:
    path = Path(path)
    return validate_model(model, read_yaml(path), str(path))
