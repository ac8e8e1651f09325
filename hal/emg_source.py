"""EMG sources behind one interface: each yields ``EmgBlock``s stamped with
the device time of their first sample. Implemented here: replay of a recorded
file, CSV or EDF+ (the European Data Format, the biosignal standard; written
and read by this module, no dependency), and any in-memory signal (the
simulated EMG). Frames over the stimulator link are not built yet.

A file that cannot be replayed faithfully is refused with one message naming
the file and what is wrong (wrong sample rate, uneven timestamps, non-numeric
or non-finite values, a malformed header); nothing is yielded from it."""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

EDF_DIGITAL = (-32768, 32767)


class EmgFileError(ValueError):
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
def _field(text: str, width: int) -> bytes:
    return text[:width].ljust(width).encode("ascii")


def write_edf(
    path: Path,
    sample_rate_hz: float,
    channels: dict[int, NDArray[np.float64]],
    t0_s: float = 0.0,
    range_mv: float = 10_000.0,
) -> None:
    """EDF+C (continuous): one-second data records, int16 samples scaled to
    ±range_mv. The device time of the first sample goes in the recording field
    so a replay is stamped on the device clock."""
    fs = round(sample_rate_hz)
    if fs != sample_rate_hz:
        raise ValueError("EDF needs a whole number of samples per one-second record")
    n_records = min(v.size for v in channels.values()) // fs
    ns = len(channels)
    head = b"".join(
        [
            _field("0", 8),
            _field("X X X X", 80),
            _field(f"Startdate X X fes-host device_t0_s={t0_s!r}", 80),
            _field("01.01.00", 8),
            _field("00.00.00", 8),
            _field(str(256 * (ns + 1)), 8),
            _field("EDF+C", 44),
            _field(str(n_records), 8),
            _field("1", 8),
            _field(str(ns), 4),
        ]
    )
    labels = [f"EMG ch{c}" for c in channels]
    per = [
        [_field(lbl, 16) for lbl in labels],
        [_field("", 80)] * ns,
        [_field("mV", 8)] * ns,
        [_field(f"{-range_mv:g}", 8)] * ns,
        [_field(f"{range_mv:g}", 8)] * ns,
        [_field(str(EDF_DIGITAL[0]), 8)] * ns,
        [_field(str(EDF_DIGITAL[1]), 8)] * ns,
        [_field("", 80)] * ns,
        [_field(str(fs), 8)] * ns,
        [_field("", 32)] * ns,
    ]
    header = head + b"".join(b"".join(col) for col in per)
    scale = (EDF_DIGITAL[1] - EDF_DIGITAL[0]) / (2 * range_mv)
    with path.open("wb") as fh:
        fh.write(header)
        for r in range(n_records):
            for v in channels.values():
                seg = np.clip(v[r * fs : (r + 1) * fs], -range_mv, range_mv)
                digital = np.round((seg + range_mv) * scale + EDF_DIGITAL[0])
                fh.write(digital.astype("<i2").tobytes())


class EdfReplay(_Replay):
    def __init__(self, path: Path | str, expected_rate_hz: float, block_size: int = 1000):
        self.path = Path(path)
        self.block_size = block_size
        try:
            raw = self.path.read_bytes()
        except OSError as exc:
            raise EmgFileError(path, f"cannot read: {exc.strerror or exc}") from exc
        try:
            ns = int(raw[252:256])
            n_records = int(raw[236:244])
            record_s = float(raw[244:252])
            if not raw[192:197] == b"EDF+C" and not raw[0:1] == b"0":
                raise ValueError("not EDF")
            base = 256

            def col(offset: int, width: int) -> list[str]:
                start = base + offset * ns
                return [
                    raw[start + i * width : start + (i + 1) * width].decode("ascii").strip()
                    for i in range(ns)
                ]

            labels = col(0, 16)
            o = 16 + 80 + 8
            pmin = [float(x) for x in col(o, 8)]
            pmax = [float(x) for x in col(o + 8, 8)]
            dmin = [int(x) for x in col(o + 16, 8)]
            dmax = [int(x) for x in col(o + 24, 8)]
            nsamp = [int(x) for x in col(o + 32 + 80, 8)]
            recording = raw[88:168].decode("ascii")
        except (ValueError, UnicodeDecodeError) as exc:
            raise EmgFileError(path, f"malformed EDF header ({exc})") from exc
        rates = {n / record_s for n in nsamp}
        if len(rates) != 1 or abs(rates.pop() - expected_rate_hz) > 1e-6:
            raise EmgFileError(
                path,
                f"sample rate {[n / record_s for n in nsamp]} Hz, expected {expected_rate_hz:g} Hz",
            )
        header_bytes = 256 * (ns + 1)
        expected_size = header_bytes + n_records * sum(nsamp) * 2
        if len(raw) != expected_size:
            raise EmgFileError(path, f"{len(raw)} bytes, header promises {expected_size}")
        try:
            self.channels = [int(lbl.split("ch")[-1]) for lbl in labels]
        except ValueError as exc:
            raise EmgFileError(path, f"signal labels {labels!r}: expected 'EMG ch<N>'") from exc
        data = np.frombuffer(raw[header_bytes:], dtype="<i2").reshape(n_records, ns, -1)
        self.sample_rate_hz = expected_rate_hz
        gain = [(pmax[i] - pmin[i]) / (dmax[i] - dmin[i]) for i in range(ns)]
        self.data = np.stack(
            [
                (data[:, i, :].reshape(-1).astype(float) - dmin[i]) * gain[i] + pmin[i]
                for i in range(ns)
            ],
            axis=1,
        )
        self.t0_s = 0.0
        if "device_t0_s=" in recording:
            try:
                self.t0_s = float(recording.split("device_t0_s=")[1].split()[0])
            except ValueError:
                self.t0_s = 0.0
        if not math.isfinite(self.t0_s):
            raise EmgFileError(path, "device start time is not finite")
