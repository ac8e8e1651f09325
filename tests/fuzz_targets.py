"""Fuzz targets: each takes arbitrary bytes and must either accept them or
refuse them with the input's own error type; anything else (another
exception, a hang) is a bug. Run coverage-guided by ``bench/fuzz.py TARGET``
(atheris), briefly by hypothesis in tests/test_fuzz_regressions.py, and on
every saved crash input in tests/fuzz_corpus/."""

from __future__ import annotations

import contextlib
from collections.abc import Callable

from control.ipc import IpcError, parse_command
from hal.catalog import load_catalog
from hal.config_loader import ConfigError, parse_yaml
from hal.counters import LinkCounters
from hal.errors import FrameError
from hal.framing import FrameDecoder
from stimulator.config_check import checkers

catalog = load_catalog()
_checkers = checkers()


def serial(data: bytes) -> None:
    """The serial deframer and the catalog, as the host and device run them."""
    decoder = FrameDecoder(LinkCounters())
    for frame_id, payload in decoder.feed(data):
        with contextlib.suppress(FrameError):
            catalog.decode(frame_id, payload)


def can(data: bytes) -> None:
    """One CAN frame: an 11-bit id and up to 8 data bytes."""
    if len(data) < 2:
        return
    frame_id = int.from_bytes(data[:2], "little") & 0x7FF
    with contextlib.suppress(FrameError):
        catalog.decode(frame_id, data[2:10])


def _yaml(data: bytes) -> dict[str, object] | None:
    try:
        return parse_yaml(data.decode("utf-8"), "fuzz")
    except UnicodeDecodeError:
        return None
    except ConfigError:
        return None


def config(data: bytes) -> None:
    """Any configuration file, checked by its own kind (as fes config check)."""
    parsed = _yaml(data)
    if parsed is None:
        return
    checker = _checkers.get(str(parsed.get("kind")))
    if checker is None:
        return
    with contextlib.suppress(ConfigError):
        checker(parsed, "fuzz")


def scenario(data: bytes) -> None:
    """The scenario loader, whatever the file claims to be."""
    parsed = _yaml(data)
    if parsed is None:
        return
    parsed["kind"] = "scenario"
    parsed.setdefault("schema_version", 1)
    with contextlib.suppress(ConfigError):
        _checkers["scenario"](parsed, "fuzz")


def ipc(data: bytes) -> None:
    """A line on the host loop's command input."""
    with contextlib.suppress(IpcError):
        parse_command(data.decode("utf-8", errors="replace"))


TARGETS: dict[str, Callable[[bytes], None]] = {
    "serial": serial,
    "can": can,
    "config": config,
    "scenario": scenario,
    "ipc": ipc,
}
