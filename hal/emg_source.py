"""EMG sources behind one interface: each yields ``EmgBlock``s stamped with
the device time of their first sample. Implemented here: replay of a recorded
file, CSV or EDF+ (the European Data Format, the biosignal standard, written
and read through edfio in ``hal.edf``), and any in-memory signal (the
simulated EMG); the link's stream is in ``hal.emg_link``, an LSL amplifier
in ``hal.lsl_emg``.

A file that cannot be replayed faithfully is refused with one message naming
the file and what is wrong (wrong sample rate, uneven timestamps, non-numeric
or non-finite values, a malformed header); nothing is yielded from it."""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from hal.errors import HalError

if TYPE_CHECKING:
    from hal import edf

EMG_LABEL = re.compile(r"EMG (?:\S+ )?ch(\d+)")


class EmgFileError(HalError, ValueError):
    def __init__(self, path: Path | str, problem: str) -> None:
        super().__init__(f"{path}: {problem}")


@dataclass(frozen=True)
class EmgBlock:
    channel: int
    t0_s: float  # device time of samples[0]
    sample_rate_hz: float
    samples_mv: NDArray[np.float64]


class EmgSource(Protocol):
    def blocks(self) -> Iterator[EmgBlock]: ...


@dataclass
class ArraySource:
    """A signal already in memory (e.g. sim.plant.emg's), cut into blocks."""

    channel: int
    t0_s: float
    sample_rate_hz: float
    samples_mv: NDArray[np.float64]
    block_size: int = 1000

    def blocks(self) -> Iterator[EmgBlock]:
        for i in range(0, self.samples_mv.size, self.block_size):
            yield EmgBlock(
                self.channel,
                self.t0_s + i / self.sample_rate_hz,
                self.sample_rate_hz,
                self.samples_mv[i : i + self.block_size],
            )


class _Replay:
    """A recording loaded whole: ``data`` is samples x channels, in mV."""

    channels: list[int]
    data: NDArray[np.float64]
    t0_s: float
    sample_rate_hz: float
    block_size: int

    def blocks(self) -> Iterator[EmgBlock]:
        for i in range(0, self.data.shape[0], self.block_size):
            for j, ch in enumerate(self.channels):
                yield EmgBlock(
                    ch,
                    self.t0_s + i / self.sample_rate_hz,
                    self.sample_rate_hz,
                    self.data[i : i + self.block_size, j].copy(),
                )


# -------------------------------------------------------------------- CSV
def write_csv(
    path: Path, t0_s: float, sample_rate_hz: float, channels: dict[int, NDArray[np.float64]]
) -> None:
    """Columns: device time t_s, then ch<N>_mv per channel."""
    n = min(v.size for v in channels.values())
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", *(f"ch{c}_mv" for c in channels)])
        for i in range(n):
            w.writerow(
                [f"{t0_s + i / sample_rate_hz:.7f}", *(f"{v[i]:.6g}" for v in channels.values())]
            )


class CsvReplay(_Replay):
    def __init__(self, path: Path | str, expected_rate_hz: float, block_size: int = 1000):
        self.path = Path(path)
        self.block_size = block_size
        try:
            with self.path.open(newline="") as fh:
                rows = list(csv.reader(fh))
        except OSError as exc:
            raise EmgFileError(path, f"cannot read: {exc.strerror or exc}") from exc
        if len(rows) < 3:
            raise EmgFileError(path, "fewer than two samples")
        header = rows[0]
        if (
            header[0] != "t_s"
            or not all(h.startswith("ch") and h.endswith("_mv") for h in header[1:])
            or len(header) < 2
        ):
            raise EmgFileError(path, f"header {header!r}: expected t_s, ch<N>_mv, ...")
        try:
            self.channels = [int(h[2:-3]) for h in header[1:]]
            data = np.array([[float(x) for x in r] for r in rows[1:]], dtype=float)
        except ValueError as exc:
            raise EmgFileError(path, f"non-numeric value ({exc})") from exc
        if data.shape[1] != len(header):
            raise EmgFileError(path, "rows of unequal length")
        if not np.all(np.isfinite(data)):
            row = int(np.argwhere(~np.isfinite(data))[0][0]) + 2
            raise EmgFileError(path, f"non-finite value at line {row}")
        dt = np.diff(data[:, 0])
        rate = 1.0 / float(np.median(dt))
        if abs(rate - expected_rate_hz) > 1e-3 * expected_rate_hz:
            raise EmgFileError(path, f"sample rate {rate:.1f} Hz, expected {expected_rate_hz:g} Hz")
        if np.max(np.abs(dt - 1 / rate)) > 0.1 / rate:
            raise EmgFileError(path, "timestamps are not evenly spaced (missing samples?)")
        self.sample_rate_hz = expected_rate_hz
        self.t0_s = float(data[0, 0])
        self.data = data[:, 1:]


# -------------------------------------------------------------------- EDF+
def write_edf(
    path: Path,
    sample_rate_hz: float,
    channels: dict[int, NDArray[np.float64]],
    t0_s: float = 0.0,
    annotations: Iterable[edf.Annotation] = (),
) -> Path:
    """EDF+C through edfio: one "EMG ch<N>" signal per channel in mV, its
    physical range the signal's own peak rounded up (nothing clipped)."""
    # Imported here: edfio is an EDF file's cost, not that of every process
    # that handles EMG blocks (the host loop's start, issue 27 item 7).
    from hal import edf

    signals = [
        edf.Signal(f"EMG ch{c}", "mV", sample_rate_hz, v, edf.symmetric_range(v))
        for c, v in channels.items()
    ]
    return edf.write(path, signals, annotations, t0_s)


class EdfReplay(_Replay):
    """The "EMG ch<N>" signals of any EDF/EDF+ file edfio reads (ours, or
    another program's with those labels)."""

    def __init__(self, path: Path | str, expected_rate_hz: float, block_size: int = 1000):
        self.path = Path(path)
        self.block_size = block_size
        if not self.path.exists():
            raise EmgFileError(path, "cannot read: no such file")
        from hal import edf  # edfio only for an EDF file (write_edf says why)

        try:
            contents = edf.read(self.path)
        except Exception as exc:  # edfio raises several types for a bad file
            raise EmgFileError(path, f"not a readable EDF file ({exc})") from exc
        # "EMG ch<N>", or a session export's "EMG <muscle> ch<N>"
        found = {label: EMG_LABEL.fullmatch(label) for label in contents.signals}
        emg = {label: contents.signals[label] for label, m in found.items() if m is not None}
        if not emg:
            raise EmgFileError(path, f"no 'EMG ch<N>' signal among {sorted(contents.signals)}")
        rates = sorted({sig.sample_rate_hz for sig in emg.values()})
        if rates != [expected_rate_hz]:
            raise EmgFileError(path, f"sample rate {rates} Hz, expected {expected_rate_hz:g} Hz")
        self.channels = [int(m.group(1)) for m in found.values() if m is not None]
        self.sample_rate_hz = expected_rate_hz
        self.data = np.stack([sig.samples for sig in emg.values()], axis=1)
        self.t0_s = contents.t0_s
        if not math.isfinite(self.t0_s):
            raise EmgFileError(path, "device start time is not finite")
