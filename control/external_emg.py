"""EMG from an amplifier with its own clock and its own path to the host (an
LSL stream), gated on the stimulator's pulse reports: the blocks stay on the
source clock, each pulse is mapped onto it by ``ClockAligner`` (blank onsets
paired with pulses), and only once the aligner is locked do pulses reach the
gate, so an unaligned pulse never cuts a window in the wrong place.

The coarse offset the aligner needs to start (better than a third of the
pulse period) comes from the host: the source's blocks are on the host's LSL
clock (``hal.lsl_emg``) and each pulse report carries both its device time
and when it reached the host."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from control.clock_align import ClockAligner
from hal.emg_source import EmgBlock


@dataclass(frozen=True)
class SourcePulse:
    """A pulse report with its time on the source clock, for the gate."""

    channel: int
    device_time_us: int  # the name the gate's subscribers read; source clock here
    device_s: float  # its true device time
    current_ma: float  # the pulse's current (the standing controller reads M-waves by it)


class AlignedExternalEmg:
    def __init__(
        self,
        pull: Callable[[], list[EmgBlock]],
        sample_rate_hz: float,
        period_s: float,
        host_to_source_s: float = 0.0,
        align_channel: int | None = None,
    ) -> None:
        """``host_to_source_s``: source clock minus host monotonic clock (0 for
        the host's LSL clock on Linux, where both are CLOCK_MONOTONIC)."""
        self._pull = pull
        self.fs = sample_rate_hz
        self.period_s = period_s
        self.host_to_source_s = host_to_source_s
        self.align_channel = align_channel
        self.aligner: ClockAligner | None = None
        self._subscribers: list[Callable[[Any], None]] = []
        self.held_pulses = 0

    def on_pulse(self, ev: Any) -> None:
        device_s = ev.device_time_us / 1e6
        if self.aligner is None:
            source_s = ev.host_rx_ns / 1e9 + self.host_to_source_s
            self.aligner = ClockAligner(self.fs, device_s - source_s, self.period_s)
        # Only the aligned channel's pulses make blanks in its signal; another
        # channel's pulse a few ms away would pair with the wrong blank.
        if self.align_channel is None or ev.channel == self.align_channel:
            self.aligner.add_pulse(device_s)
        if not self.aligner.locked:
            self.held_pulses += 1
            return
        mapped = SourcePulse(
            ev.channel,
            round(self.aligner.to_source(device_s) * 1e6),
            device_s,
            float(ev.current_ma),
        )
        for subscriber in list(self._subscribers):
            subscriber(mapped)

    def subscribe_pulses(self, listener: Callable[[Any], None]) -> None:
        self._subscribers.append(listener)

    def drain(self) -> list[EmgBlock]:
        blocks = self._pull()
        if self.aligner is not None:
            channel = self.align_channel
            for b in blocks:
                if channel is None:
                    channel = self.align_channel = b.channel
                if b.channel == channel:
                    self.aligner.add_block(b.t0_s, b.samples_mv)
        return blocks

    def to_device_s(self, source_s: float) -> float | None:
        return self.aligner.to_device(source_s) if self.aligner and self.aligner.locked else None
