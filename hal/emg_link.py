"""EMG over the stimulator link: the bandwidth rule both ends apply, the
sample coding, and the host-side assembler that turns EmgTimebase/EmgSamples
messages into device-stamped ``EmgBlock``s (the same blocks every other EMG
source yields).

Why not all six channels at 10 kHz: that is 60 000 samples/s, 30 000
EmgSamples frames/s; a 1 Mbaud serial line carries ~5 500 frames/s and CAN at
1 Mbit/s ~7 400. EMG may take at most half the link (commands, acks, status
and pulse reports keep the rest), so the device accepts a stream only within
``emg_budget_samples_per_s`` — e.g. one channel at 2.5 kHz on CAN 500 kbit/s,
two on 1 Mbaud serial. Monitoring all six channels needs an EMG front end with
its own connection (a source not stamped with the device clock, aligned on
the host: ``control.clock_align``).

Each EmgSamples carries two samples and the absolute index of the first
modulo 8192; the host unwraps it to the index nearest the one expected from
the time since the stream started (±4096 samples is ±1.6 s at 2.5 kHz, far
beyond any link latency), so lost frames are counted exactly and the blocks
after a loss keep their true device time."""

from __future__ import annotations

import math
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hal.catalog import Decoded
from hal.emg_source import EmgBlock
from hal.profile import HardwareProfile

LinkKind = Literal["serial", "can"]

ADC_RATE_HZ = 10_000
STREAM_RATE_RANGE_HZ = (1000, 5000)
UV_PER_COUNT = 2.0
INVALID_COUNT = -32768
INDEX_MODULO = 8192
EMG_LINK_SHARE = 0.5
SERIAL_FRAME_BITS = 18 * 10  # 0x00 + COBS(2 id + 1 len + 8 data + 4 CRC) + 0x00, 8N1
CAN_FRAME_BITS = 135  # 11-bit id, 8 bytes, worst-case stuffing, interframe space


def link_frame_capacity_per_s(profile: HardwareProfile, kind: LinkKind) -> float:
    if kind == "can":
        return profile.link.can_bitrate / CAN_FRAME_BITS
    return profile.link.serial_baudrate / SERIAL_FRAME_BITS


def emg_budget_samples_per_s(profile: HardwareProfile, kind: LinkKind) -> float:
    return 2.0 * EMG_LINK_SHARE * link_frame_capacity_per_s(profile, kind)


def stream_problem(
    channel_mask: int, sample_rate_hz: int, profile: HardwareProfile, kind: LinkKind
) -> tuple[str, str] | None:
    """Why a requested stream cannot run, as (field, reason); None if it can.
    Field is ``channels``, ``rate`` or ``bandwidth``."""
    if channel_mask == 0 or sample_rate_hz == 0:
        return None  # stream off
    if channel_mask >> profile.channel_count:
        return "channels", f"mask 0x{channel_mask:02X} names channels above {profile.channel_count}"
    lo, hi = STREAM_RATE_RANGE_HZ
    if not lo <= sample_rate_hz <= hi or ADC_RATE_HZ % sample_rate_hz or sample_rate_hz % 100:
        return "rate", (
            f"{sample_rate_hz} Hz is not a {lo}-{hi} Hz divisor of the {ADC_RATE_HZ} Hz ADC "
            "in steps of 100 Hz"
        )
    n = bin(channel_mask).count("1")
    need, budget = n * sample_rate_hz, emg_budget_samples_per_s(profile, kind)
    if need > budget:
        return "bandwidth", (
            f"{n} channel(s) x {sample_rate_hz} Hz = {need} samples/s exceeds the "
            f"{budget:.0f} samples/s EMG may use on this {kind} link"
        )
    return None


# Suppressor: the blank must cover the longest pulse plus its ~0.2 ms edge
# transient; blank + margin must leave at least half of the shortest period
# (50 Hz: 20 ms) for measuring.
BLANK_RANGE_US = (500, 5000)
END_MARGIN_RANGE_US = (500, 5000)
MAX_GATED_US = 10_000


def suppressor_problem(
    blank_us: int, end_margin_us: int, profile: HardwareProfile
) -> tuple[str, str] | None:
    """Why suppressor settings are refused, as (field ``blank``/``end_margin``,
    reason); None if they are acceptable."""
    lo, hi = BLANK_RANGE_US
    if not lo <= blank_us <= hi:
        return "blank", f"blank {blank_us} us outside {lo}-{hi} us"
    longest = profile.ranges.pulse_width.max_us + 200
    if blank_us < longest:
        return (
            "blank",
            f"blank {blank_us} us is shorter than the longest pulse + 200 us ({longest})",
        )
    lo, hi = END_MARGIN_RANGE_US
    if not lo <= end_margin_us <= hi:
        return "end_margin", f"end margin {end_margin_us} us outside {lo}-{hi} us"
    if blank_us + end_margin_us > MAX_GATED_US:
        return "end_margin", (
            f"blank + end margin {blank_us + end_margin_us} us leaves under half of a 50 Hz period"
        )
    return None


def mask_channels(channel_mask: int) -> list[int]:
    return [bit + 1 for bit in range(8) if channel_mask >> bit & 1]


def to_counts(samples_mv: np.ndarray) -> list[int]:
    """mV to link counts; clipped or non-finite samples become INVALID_COUNT."""
    counts = np.round(np.asarray(samples_mv, dtype=float) * 1000.0 / UV_PER_COUNT)
    bad = ~np.isfinite(counts) | (counts <= INVALID_COUNT) | (counts > 32767)
    return [INVALID_COUNT if b else int(c) for c, b in zip(counts, bad, strict=True)]


def from_count(count: int) -> float:
    return math.nan if count == INVALID_COUNT else count * UV_PER_COUNT / 1000.0


@dataclass
class _ChannelStream:
    next_abs: int = 0
    started: bool = False
    block_t0_abs: int = 0
    pending: list[float] = field(default_factory=list)


class LinkEmgAssembler:
    """Host side of the EMG stream. Feed it every decoded message
    (``on_message``); blocks come out of ``blocks()`` / ``drain()``.

    Anomalies are counted, never raised: ``no_timebase`` (samples before the
    stream's timebase is known), ``unexpected_channel``, ``lost_frames``,
    ``out_of_order`` (duplicate or older frames), ``invalid_samples`` (clipped
    or invalid counts, passed on as NaN so the gate marks those windows)."""

    def __init__(
        self,
        unwrap_us: Callable[[int], int],
        block_samples: int = 25,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        max_queued: int = 2000,
    ) -> None:
        self._unwrap_us = unwrap_us
        self.block_samples = block_samples
        self._clock_ns = clock_ns
        self.counters: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._queue: queue.Queue[EmgBlock | None] = queue.Queue(maxsize=max_queued)
        self._mask = 0
        self._rate_hz = 0
        self._start_ns: int | None = None
        self._t0_us: int | None = None
        self._streams: dict[int, _ChannelStream] = {}

    # ----------------------------------------------------------- control
    def expect(self, channel_mask: int, sample_rate_hz: int, started_ns: int | None = None) -> None:
        """The host asked for this stream (on its ack); a new stream starts at
        sample index 0, its timebase follows."""
        with self._lock:
            self._flush_all()
            self._mask, self._rate_hz = channel_mask, sample_rate_hz
            self._start_ns = self._clock_ns() if started_ns is None else started_ns
            self._t0_us = None
            self._streams = {ch: _ChannelStream() for ch in mask_channels(channel_mask)}

    def close(self) -> None:
        with self._lock:
            self._flush_all()
        self._put(None)

    # ------------------------------------------------------------ input
    def on_message(self, msg: Decoded, host_rx_ns: int) -> None:
        if msg.name == "EmgTimebase":
            self._on_timebase(msg)
        elif msg.name == "EmgSamples":
            with self._lock:
                self._on_samples(msg, host_rx_ns)

    def _on_timebase(self, msg: Decoded) -> None:
        s = msg.signals
        with self._lock:
            if int(s["channel_mask"]) != self._mask or int(s["sample_rate_hz"]) != self._rate_hz:
                self.counters["timebase_mismatch"] += 1
                return
            self._t0_us = self._unwrap_us(int(s["stream_t0_us"]))

    def _on_samples(self, msg: Decoded, host_rx_ns: int) -> None:
        s = msg.signals
        channel = int(s["channel"])
        stream = self._streams.get(channel)
        if stream is None:
            self.counters["unexpected_channel"] += 1
            return
        if self._t0_us is None or self._start_ns is None:
            self.counters["no_timebase"] += 1
            return
        expected = (host_rx_ns - self._start_ns) / 1e9 * self._rate_hz
        idx = int(s["sample_index"])
        delta = (idx - round(expected)) % INDEX_MODULO
        if delta >= INDEX_MODULO // 2:
            delta -= INDEX_MODULO
        absolute = max(0, round(expected) + delta)
        if stream.started and absolute < stream.next_abs:
            self.counters["out_of_order"] += 1
            return
        if stream.started and absolute > stream.next_abs:
            self.counters["lost_frames"] += (absolute - stream.next_abs) // 2
            self._flush(channel, stream)
        if not stream.pending:
            stream.block_t0_abs = absolute
        stream.started = True
        for key in ("sample0", "sample1"):
            value = from_count(int(s[key]))
            if math.isnan(value):
                self.counters["invalid_samples"] += 1
            stream.pending.append(value)
        stream.next_abs = absolute + 2
        if len(stream.pending) >= self.block_samples:
            self._flush(channel, stream)

    # ------------------------------------------------------------ output
    def _flush(self, channel: int, stream: _ChannelStream) -> None:
        if not stream.pending or self._t0_us is None:
            return
        t0_s = (self._t0_us + stream.block_t0_abs * 1e6 / self._rate_hz) / 1e6
        block = EmgBlock(channel, t0_s, float(self._rate_hz), np.array(stream.pending))
        stream.pending = []
        self._put(block)

    def _flush_all(self) -> None:
        for channel, stream in self._streams.items():
            self._flush(channel, stream)

    def _put(self, block: EmgBlock | None) -> None:
        try:
            self._queue.put_nowait(block)
        except queue.Full:
            self.counters["dropped_blocks"] += 1  # nobody is reading: never block the rx thread

    def drain(self) -> list[EmgBlock]:
        out: list[EmgBlock] = []
        while True:
            try:
                block = self._queue.get_nowait()
            except queue.Empty:
                return out
            if block is not None:
                out.append(block)

    def blocks(self, timeout_s: float = 1.0) -> Iterator[EmgBlock]:
        """Blocks as they come, until ``close()`` or ``timeout_s`` of silence."""
        while True:
            try:
                block = self._queue.get(timeout=timeout_s)
            except queue.Empty:
                return
            if block is None:
                return
            yield block
