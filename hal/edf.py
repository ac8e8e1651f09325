"""EDF+ files through edfio (the reader MNE uses): EDF+C, one-second data
records, an "EDF Annotations" signal that times every record and carries the
session's events, each signal's physical range and unit declared so readers
turn its 16-bit samples back into mV or mA.

The header says whose and when, as EDF+ requires: the patient field
carries the patient's code (no name, sex or birthdate: ``code X X X``), the
recording field its start date (``Startdate 24-DEC-2026``) and the header's
start time the wall-clock time of the first sample (UTC); without them edfio
refuses to give the date (AnonymizedDateError) and MNE has no measurement
date. Each signal's transducer field says in words what it is (the 16
characters of a label hold only ``quad_L ch1 cmd``).

The device time of the first sample goes in the recording field's
additional subfield (``device_t0_s=...``) so a replay is stamped on the
device clock again."""

from __future__ import annotations

import datetime as dt
import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from edfio import Edf, EdfAnnotation, EdfSignal, Patient, Recording, read_edf
from numpy.typing import NDArray

RECORD_S = 1.0
T0_KEY = "device_t0_s="
LABEL_CHARS = 16  # EDF's label field


@dataclass(frozen=True)
class Signal:
    label: str
    unit: str
    sample_rate_hz: float
    samples: NDArray[np.float64]
    physical_range: tuple[float, float]
    transducer: str = ""  # what it is, in words (EDF's transducer type, 80 characters)


@dataclass(frozen=True)
class Annotation:
    onset_s: float  # from the first sample
    duration_s: float | None
    text: str


def symmetric_range(samples: NDArray[np.float64], floor: float = 1.0) -> tuple[float, float]:
    """±(the largest magnitude, rounded up): no sample clipped, full resolution."""
    peak = float(np.max(np.abs(samples))) if samples.size else 0.0
    top = max(floor, math.ceil(peak))
    return (-float(top), float(top))


def write(
    path: Path,
    signals: Sequence[Signal],
    annotations: Iterable[Annotation] = (),
    t0_s: float = 0.0,
    equipment: str = "fes-host",
    patient_code: str = "X",
    start: dt.datetime | None = None,
) -> Path:
    """Every signal padded (with its last value) to whole records; a sample
    outside its declared range is a caller's error, not silently clipped.
    ``patient_code`` and ``start`` (the first sample's wall-clock time) fill
    the EDF+ patient and recording fields ("X": unknown)."""
    if not signals:
        raise ValueError(f"{path}: an EDF+ file needs at least one signal")
    for s in signals:
        if len(s.label) > LABEL_CHARS:
            raise ValueError(f"{s.label}: an EDF label has at most {LABEL_CHARS} characters")
    duration_s = max(s.samples.size / s.sample_rate_hz for s in signals)
    n_records = max(1, math.ceil(duration_s / RECORD_S - 1e-9))
    edf_signals = []
    for s in signals:
        per_record = s.sample_rate_hz * RECORD_S
        if abs(per_record - round(per_record)) > 1e-9:
            raise ValueError(f"{s.label}: {s.sample_rate_hz:g} Hz is not whole samples per second")
        n = round(per_record) * n_records
        data = np.asarray(s.samples, dtype=float)
        if not np.all(np.isfinite(data)):
            raise ValueError(f"{s.label}: non-finite samples (EDF has no NaN)")
        lo, hi = s.physical_range
        if data.size and (data.min() < lo or data.max() > hi):
            raise ValueError(f"{s.label}: samples outside the physical range {lo:g}–{hi:g}")
        pad = data[-1] if data.size else 0.0
        data = np.concatenate([data, np.full(max(0, n - data.size), pad)])[:n]
        edf_signals.append(
            EdfSignal(
                data,
                s.sample_rate_hz,
                label=s.label,
                transducer_type=s.transducer,
                physical_dimension=s.unit,
                physical_range=s.physical_range,
            )
        )
    end_s = n_records * RECORD_S
    edf = Edf(
        edf_signals,
        patient=Patient(code=patient_code or "X"),
        recording=Recording(
            startdate=start.date() if start is not None else None,
            equipment_code=equipment,
            additional=(f"{T0_KEY}{t0_s!r}",),
        ),
        starttime=start.time().replace(microsecond=0, tzinfo=None) if start is not None else None,
        data_record_duration=RECORD_S,
        annotations=[
            EdfAnnotation(round(a.onset_s, 6), a.duration_s, a.text)
            for a in annotations
            if 0.0 <= a.onset_s < end_s
        ],
    )
    edf.write(path)
    return path


@dataclass(frozen=True)
class EdfContents:
    signals: dict[str, Signal]
    annotations: list[Annotation]
    t0_s: float


def read(path: Path | str) -> EdfContents:
    """edfio's warnings (a truncated last record, a header that promises more
    records than the file has) are errors here: such a file is refused."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        edf = read_edf(path)
    t0_s = 0.0
    for field in edf.recording.additional:
        if field.startswith(T0_KEY):
            t0_s = float(field.removeprefix(T0_KEY))
    signals = {
        s.label: Signal(
            s.label,
            s.physical_dimension,
            s.sampling_frequency,
            np.asarray(s.data, dtype=float),
            (s.physical_min, s.physical_max),
            s.transducer_type,
        )
        for s in edf.signals
    }
    notes = [Annotation(a.onset, a.duration, a.text) for a in edf.annotations]
    return EdfContents(signals, notes, t0_s)
