"""Every fixed limit of the stimulator, in one place (seed section 2.1 and the
blueprint's safety model). The hardware profile may narrow the ranges, never
widen them; the device's stored safety configuration is validated against
the same numbers on the host (before sending) and on the device (on commit)."""

from __future__ import annotations

from typing import NamedTuple


class Span(NamedTuple):
    lo: float
    hi: float

    def __contains__(self, value: object) -> bool:
        return isinstance(value, int | float) and self.lo <= value <= self.hi

    def text(self, unit: str) -> str:
        return f"{self.lo:g}–{self.hi:g} {unit}"


MAX_CHANNELS = 6
CURRENT_MA = Span(0.0, 400.0)
FREQUENCY_HZ = Span(10.0, 50.0)
PULSE_WIDTH_US = Span(100, 300)
CURRENT_RESOLUTION_MA = 0.1  # catalog: 0.1 mA steps
# IEC 60601-2-10 as quoted in the blueprint: 50 mA r.m.s. for any waveform;
# 400 mA x 300 µs is the largest charge a pulse can carry.
MAX_RMS_CURRENT_MA = 50.0
MAX_CHARGE_UC = CURRENT_MA.hi * PULSE_WIDTH_US.hi / 1000.0

# Link and device timing (hardware profile ``link:``/``safe_behaviour:`` and the
# stored safety configuration).
HEARTBEAT_TIMEOUT_MS = Span(50, 1000)
GRACE_MS = Span(0, 10_000)
RAMP_DOWN_MS = Span(500, 10_000)
MAX_SWING_MS = Span(200, 3000)
MIN_SIT_DOWN_MS = Span(500, 10_000)
# Swings over time (hal.swing_ledger): the least double stance between two
# swings, the window a leg's swing share is judged over, and that share.
MIN_DOUBLE_STANCE_MS = Span(100, 5000)
SWING_WINDOW_MS = Span(2000, 60_000)
MAX_SWING_SHARE_PCT = Span(10, 90)
RISE_MA_PER_S = Span(1, 10_000)
FALL_MA_PER_S = Span(1, 20_000)
SEQUENCE_OFFSET_US = Span(0, 99_999)  # below one period at the lowest frequency
