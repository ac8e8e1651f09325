"""The M-wave fatigue monitor as one service: pulses and EMG blocks in, one
``MWaveFeature`` per pulse and channel out, published at the pulse rate to
whoever subscribes (the intensity controller, the session recorder, the
console).

A subscriber that raises is counted (``subscriber_errors``) and keeps its
subscription; the loop that polls never sees the exception. Invalid windows
are published too, marked invalid with the reason, so a consumer can tell a
missing measurement from a low one."""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass

from control.emg_gating import FatigueMonitor, GatingSettings, MWave
from control.emg_stream import EmgGate
from control.ptp_force import PtpForceFit
from hal.emg_source import EmgBlock
from hal.guard_log import GuardLog

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MWaveFeature:
    channel: int
    t_s: float  # device time of the pulse
    valid: bool
    reason: str
    ptp_mv: float
    latency_ms: float
    duration_ms: float
    area_mv_ms: float
    ptp_norm: float | None  # PTP / reference of the first stable pulses
    fatigue_index: float | None  # 1 - smoothed PTP_norm, >= 0
    force_ratio: float | None  # F/F0 from the PTP-force fit, if one is loaded
    force_ratio_sd: float | None

    def as_dict(self) -> dict[str, float | int | bool | str | None]:
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in asdict(self).items()
        }


Subscriber = Callable[[MWaveFeature], object]


class EmgMonitor:
    def __init__(
        self,
        sample_rate_hz: float,
        settings: GatingSettings | None = None,
        ptp_force: PtpForceFit | None = None,
    ) -> None:
        self.gate = EmgGate(sample_rate_hz, settings)
        self.fatigue = FatigueMonitor()
        self.ptp_force = ptp_force
        self.counters: Counter[str] = Counter()
        self._subscriber_guard = GuardLog(log, "an M-wave subscriber")
        self._subscribers: list[Subscriber] = []

    def subscribe(self, subscriber: Subscriber) -> Callable[[], None]:
        self._subscribers.append(subscriber)
        return lambda: self._subscribers.remove(subscriber)

    def add_pulse(self, channel: int, t_s: float) -> None:
        self.gate.add_pulse(channel, t_s)

    def add_block(self, block: EmgBlock) -> None:
        self.gate.add_block(block.channel, block.t0_s, block.samples_mv, block.sample_rate_hz)

    def all_counters(self) -> dict[str, int]:
        return dict(self.gate.counters + self.counters)

    def poll(self) -> list[MWaveFeature]:
        out = [self._feature(w) for w in self.gate.poll()]
        for feature in out:
            for subscriber in list(self._subscribers):
                try:
                    subscriber(feature)
                except Exception:
                    self.counters["subscriber_errors"] += 1
                    self._subscriber_guard.failed()
        return out

    def _feature(self, wave: MWave) -> MWaveFeature:
        norm = fatigue = force = force_sd = None
        tracked = self.fatigue.update(wave)
        if tracked is not None:
            norm, fatigue = tracked
            if self.ptp_force is not None and norm > 0:
                force, force_sd = self.ptp_force.force_ratio(norm)
        return MWaveFeature(
            wave.channel,
            wave.t_s,
            wave.valid,
            wave.reason,
            wave.ptp_mv,
            wave.latency_ms,
            wave.duration_ms,
            wave.area_mv_ms,
            norm,
            fatigue,
            force,
            force_sd,
        )
