"""A bench sensor on Lab Streaming Layer: a force transducer's amplifier, a
goniometer, anything that streams labelled float channels at a regular rate.
The host keeps each channel's latest reading and when it was taken (on this
host's LSL clock, through LSL's clock correction), so a reading that stopped
coming reads as stale, not as the last value for ever.

The hardware-in-the-loop bench's rig (``sim.bench_plant``) publishes its
force and knee angles this way; so does a lab's own DAQ through an LSL app."""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from hal.errors import HalError
from hal.lsl import pylsl


class LslSensorError(HalError, RuntimeError):
    pass


T = TypeVar("T")


def open_side_by_side(openers: Sequence[Callable[[], T]], close: Callable[[T], None]) -> list[T]:
    """Each opener on a thread of its own, their results in order. Opening an
    LSL stream is seconds of waiting on the network (the resolve, the
    stream's header, the first clock offsets), not CPU: one after another,
    the bench's host loop took 2.3 s to open its sensors. If any fails, the
    ones that opened are closed and the first failure is raised."""
    with ThreadPoolExecutor(max_workers=len(openers), thread_name_prefix="lsl-open") as pool:
        futures = [pool.submit(opener) for opener in openers]
    opened: list[T] = []
    failure: BaseException | None = None
    for future in futures:
        exc = future.exception()
        if exc is None:
            opened.append(future.result())
        elif failure is None:
            failure = exc
    if failure is not None:
        for item in opened:
            close(item)
        raise failure
    return opened


class LslSensorStream:
    def __init__(self, name: str, resolve_timeout_s: float = 5.0) -> None:
        found = pylsl.resolve_byprop("name", name, timeout=resolve_timeout_s)
        if not found:
            raise LslSensorError(f"no LSL stream named {name!r} within {resolve_timeout_s:g} s")
        self.name = name
        self.inlet = pylsl.StreamInlet(
            found[0], max_buflen=2, processing_flags=pylsl.proc_clocksync
        )
        info = self.inlet.info(timeout=resolve_timeout_s)
        self.labels = _labels(info)
        self.rig = _rig(info)
        self.inlet.open_stream(timeout=resolve_timeout_s)
        # The first clock-corrected pull would wait for LSL's first offset
        # estimate: take it here, not on the reader's first poll.
        self.inlet.time_correction(timeout=resolve_timeout_s)
        self.latest: dict[str, float] = {}
        self.stamp_s: float | None = None
        self.samples = 0

    def poll(self) -> dict[str, float]:
        """Read what has arrived; the latest reading of each channel."""
        samples, stamps = self.inlet.pull_chunk(timeout=0.0)
        if stamps:
            last = samples[-1]
            self.latest = {
                label: float(v) for label, v in zip(self.labels, last, strict=False)
                if math.isfinite(float(v))
            }  # fmt: skip
            self.stamp_s = float(stamps[-1])
            self.samples += len(stamps)
        return self.latest

    def age_s(self) -> float | None:
        return None if self.stamp_s is None else pylsl.local_clock() - self.stamp_s

    def close(self) -> None:
        self.inlet.close_stream()


def _rig(info: pylsl.StreamInfo) -> dict[str, str]:
    """The stream's ``<rig>`` metadata (sim.bench_sensors: what else its
    source publishes), empty for a source that does not say."""
    out: dict[str, str] = {}
    node = info.desc().child("rig").first_child()
    while not node.empty():
        out[node.name()] = node.child_value()
        node = node.next_sibling()
    return out


def _labels(info: pylsl.StreamInfo) -> list[str]:
    labels = []
    ch = info.desc().child("channels").child("channel")
    while not ch.empty():
        labels.append(ch.child_value("label"))
        ch = ch.next_sibling()
    if len(labels) != info.channel_count():
        return [f"ch{i + 1}" for i in range(info.channel_count())]
    return labels


# The force stream's ``<rig>`` key saying whether the rig publishes insoles
# ("yes" / "no"; sim.bench_sensors). Absent (a lab's own DAQ), the insole
# stream is looked for for INSOLE_RESOLVE_S: the bench's loop waited that
# second out at every start without insoles.
RIG_INSOLES = "insoles"


class BenchSensors:
    """The bench's force transducers (``PREFIX-force``, labels ``ch<N>_force_n``)
    and goniometers (``PREFIX-knee``, ``knee_l_flexion_deg`` ...), and the
    patient's pressure insoles if he wears them (``PREFIX-insole``,
    ``insole_l_load_n`` ...), read for the host's record on a thread of their
    own: whoever asks for the latest reading (the host loop's tick) never
    waits on LSL."""

    POLL_S = 0.02
    # Insoles are optional: a bench without them is found out this quickly
    # once the force and knee streams have been (they come from one source).
    INSOLE_RESOLVE_S = 1.0

    def __init__(
        self, force: LslSensorStream, knee: LslSensorStream, insole: LslSensorStream | None = None
    ) -> None:
        self.force, self.knee, self.insole = force, knee, insole
        self._lock = threading.Lock()
        self._reading: dict[str, object] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="bench-sensors", daemon=True)
        self._thread.start()

    @classmethod
    def open(cls, spec: str, resolve_timeout_s: float = 10.0) -> BenchSensors:
        kind, _, prefix = spec.partition(":")
        if kind != "lsl" or not prefix:
            raise LslSensorError(f"sensors {spec!r}: expected lsl:PREFIX")
        force, knee = open_side_by_side(
            [
                functools.partial(LslSensorStream, f"{prefix}-{part}", resolve_timeout_s)
                for part in ("force", "knee")
            ],
            LslSensorStream.close,
        )
        declared = force.rig.get(RIG_INSOLES)
        insole: LslSensorStream | None = None
        try:
            if declared == "yes":  # the rig says so: they must be found
                insole = LslSensorStream(f"{prefix}-insole", resolve_timeout_s)
            elif declared != "no":  # a source that does not say: look briefly
                try:
                    insole = LslSensorStream(
                        f"{prefix}-insole", min(cls.INSOLE_RESOLVE_S, resolve_timeout_s)
                    )
                except LslSensorError:
                    insole = None  # no insoles on this bench
        except BaseException:
            force.close()
            knee.close()
            raise
        return cls(force, knee, insole)

    def read(self) -> dict[str, object]:
        """The latest readings (empty until the first arrived)."""
        with self._lock:
            return dict(self._reading)

    def _poll(self) -> None:
        while not self._stop.is_set():
            reading = self._take()
            with self._lock:
                self._reading = reading
            time.sleep(self.POLL_S)

    def _take(self) -> dict[str, object]:
        forces = self.force.poll()
        knees = self.knee.poll()
        streams = [self.force, self.knee]
        insoles: dict[str, float] = {}
        if self.insole is not None:
            insoles = self.insole.poll()
            streams.append(self.insole)
        ages = [a for a in (s.age_s() for s in streams) if a is not None]
        reading: dict[str, object] = {
            "force_n": {
                int(label[2:].split("_")[0]): round(v, 1)
                for label, v in forces.items()
                if label.startswith("ch") and label.endswith("_force_n")
            },
            "knee_flexion_deg": {
                label.split("_")[1]: round(v, 2)
                for label, v in knees.items()
                if label.startswith("knee_")
            },
            "sensor_age_s": round(max(ages), 3) if ages else None,
        }
        if self.insole is not None:
            reading["insole_load_n"] = {
                label.split("_")[1]: round(v, 1)
                for label, v in insoles.items()
                if label.startswith("insole_") and label.endswith("_load_n")
            }
        return reading

    @property
    def has_insoles(self) -> bool:
        return self.insole is not None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.force.close()
        self.knee.close()
        if self.insole is not None:
            self.insole.close()
