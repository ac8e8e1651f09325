"""An EMG amplifier on Lab Streaming Layer: any LSL stream of type EMG
(pylsl; its wheels bundle liblsl), cut into ``EmgBlock``s stamped on this
host's LSL clock: the amplifier's own timestamps plus LSL's
``time_correction()`` (the offset of its clock to ours, which LSL measures).

That puts the blocks on the host clock, not yet on the stimulator's: the
pulse-to-blank alignment in ``control.external_emg`` does that last step."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from hal.emg_source import EmgBlock
from hal.errors import HalError
from hal.lsl import pylsl


class LslEmgError(HalError, RuntimeError):
    pass


def _quoted(text: str) -> str:
    """``text`` inside an XPath string literal in single quotes (LSL's
    predicates are XPath 1.0, which has no escapes: a quote cannot be in it)."""
    if "'" in text:
        raise LslEmgError(f"an LSL stream name or type with a quote: {text!r}")
    return text


class LslEmgSource:
    def __init__(
        self,
        channels: Sequence[int],
        stream_type: str = "EMG",
        name: str | None = None,
        resolve_timeout_s: float = 5.0,
        scale_to_mv: float = 1.0,
    ) -> None:
        """``channels``: our stimulation channel for each stream channel, in
        the stream's order (extra stream channels are ignored)."""
        if name is None:
            found = pylsl.resolve_byprop("type", stream_type, timeout=resolve_timeout_s)
        else:
            # Both properties in the one query: a resolve by type returns as
            # soon as any EMG stream answers, and on a network with another
            # amplifier (another bench, another test's) that one came back
            # alone and the name filter left nothing (seen: the HIL bench
            # beside the stance tests' EMG stream, stop 37).
            found = pylsl.resolve_bypred(
                f"name='{_quoted(name)}' and type='{_quoted(stream_type)}'",
                timeout=resolve_timeout_s,
            )
        if not found:
            which = f"type {stream_type!r}" + (f" named {name!r}" if name else "")
            raise LslEmgError(f"no LSL stream of {which} within {resolve_timeout_s:g} s")
        info = found[0]
        if info.nominal_srate() <= 0:
            raise LslEmgError(f"LSL stream {info.name()!r} has no regular sample rate")
        if info.channel_count() < len(channels):
            raise LslEmgError(
                f"LSL stream {info.name()!r} has {info.channel_count()} channels, "
                f"{len(channels)} asked for"
            )
        self.name = info.name()
        self.sample_rate_hz = float(info.nominal_srate())
        self.channels = list(channels)
        self.scale_to_mv = scale_to_mv
        self.inlet = pylsl.StreamInlet(info, max_buflen=10)
        self.inlet.open_stream(timeout=resolve_timeout_s)
        self.correction_s = float(self.inlet.time_correction(timeout=resolve_timeout_s))
        self.chunks = 0

    def update_correction(self) -> float:
        self.correction_s = float(self.inlet.time_correction(timeout=1.0))
        return self.correction_s

    def pull(self, timeout_s: float = 0.0) -> list[EmgBlock]:
        """What has arrived, one block per channel; the block's time is its
        first sample's LSL timestamp on our clock."""
        samples, stamps = self.inlet.pull_chunk(timeout=timeout_s)
        if not stamps:
            return []
        self.chunks += 1
        data = np.asarray(samples, dtype=float) * self.scale_to_mv
        t0 = float(stamps[0]) + self.correction_s
        return [
            EmgBlock(ch, t0, self.sample_rate_hz, data[:, i].copy())
            for i, ch in enumerate(self.channels)
        ]

    def blocks(self) -> Iterator[EmgBlock]:
        while True:
            yield from self.pull(timeout_s=0.5)

    def close(self) -> None:
        self.inlet.close_stream()
