"""The patient's safety configuration as the device stores it (region 0 of its
non-volatile store) and enforces it, whatever a host sends. The host builds it
from the patient profile, the walking program and the hardware profile,
checks it with ``problems`` and writes it in standby; the device checks it
again with the same function before it commits it. Byte layout (version 2,
little endian; also in docs/protocol.md):

    offset size  field
    0      1     format version (1)
    1      1     channel count N (= the device's)
    2      2     heartbeat_timeout_ms
    4      2     grace_ms            fallback: standing channels held at their hold level
    6      2     ramp_down_ms        then ramped to 0 over this
    8      2     max_swing_ms        the device ends a swing itself after this
    10     2     min_sit_down_ms     no standing channel falls faster than hold / this
    12     2     min_double_stance_ms  a swing starts only this long after the last
    14     2     swing_window_ms     a leg's swing share is judged over this window
    16     1     max_swing_share_pct   at most this share of the window in swing
    17     1     reserved (0)
    18     16·N  one record per channel, channels 1..N in order:
      +0   1     channel
      +1   1     role (0 none, 1 quad_l, 2 quad_r, 3 peroneal_l, 4 peroneal_r,
                 5 gluteal_l, 6 gluteal_r)
      +2   2     ceiling, 0.1 mA
      +4   2     stance minimum, 0.1 mA (quadriceps in STANCE/SWING never below it)
      +6   2     hold level, 0.1 mA (what a fallback keeps on)
      +8   2     max rise, mA/s
      +10  2     max fall, mA/s
      +12  2     max r.m.s. current, 0.01 mA
      +14  2     max charge per pulse, 0.01 µC
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, replace

from hal import hardware_limits as hw
from hal.crc import crc32c
from hal.errors import HalError
from hal.protocol import NackField, Role
from hal.swing_ledger import SwingBounds

# Version 2 added the swing bounds over time (issue 25, item 2); a version-1
# store reads as UNSUPPORTED_VERSION and the host writes the configuration again.
FORMAT_VERSION = 2
HEADER = struct.Struct("<BBHHHHHHHBB")
RECORD = struct.Struct("<BBHHHHHHH")


def image_size(channel_count: int) -> int:
    return HEADER.size + RECORD.size * channel_count


MAX_IMAGE_BYTES = image_size(hw.MAX_CHANNELS)
_Bad = Callable[[NackField, "int | None", str], None]


@dataclass(frozen=True)
class Problem:
    """One reason a configuration is refused: the NACK detail, the channel
    (None: the whole configuration) and a sentence for people."""

    field: NackField
    channel: int | None
    text: str

    def __str__(self) -> str:
        where = f"channel {self.channel}: " if self.channel is not None else ""
        return f"{where}{self.text}"


class ImageError(HalError, ValueError):
    """Bytes that are not a safety configuration at all."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        super().__init__(str(problem))


@dataclass(frozen=True)
class ChannelSafety:
    channel: int
    role: Role
    ceiling_ma: float
    stance_min_ma: float
    hold_ma: float
    max_rise_ma_per_s: float
    max_fall_ma_per_s: float
    max_rms_ma: float
    max_charge_uc: float


@dataclass(frozen=True)
class SafetyConfig:
    channels: tuple[ChannelSafety, ...]
    heartbeat_timeout_ms: int
    grace_ms: int
    ramp_down_ms: int
    max_swing_ms: int
    min_sit_down_ms: int
    min_double_stance_ms: int = 200
    swing_window_ms: int = 10_000
    max_swing_share_pct: int = 60
    version: int = FORMAT_VERSION

    @property
    def swing_bounds(self) -> SwingBounds:
        return SwingBounds(
            self.min_double_stance_ms * 1000, self.swing_window_ms * 1000, self.max_swing_share_pct
        )

    # ------------------------------------------------------------ lookups
    def channel(self, number: int) -> ChannelSafety | None:
        for ch in self.channels:
            if ch.channel == number:
                return ch
        return None

    def by_role(self, role: Role) -> ChannelSafety | None:
        for ch in self.channels:
            if ch.role is role:
                return ch
        return None

    @property
    def standing_ready(self) -> bool:
        """Both quadriceps configured: standing phases are possible at all."""
        return all(self.by_role(r) is not None for r in (Role.QUAD_L, Role.QUAD_R))

    def with_ceiling(self, channel: int, ceiling_ma: float) -> SafetyConfig:
        """The configuration after SetCeiling: the hold level follows a lower
        ceiling down (never below the stance minimum: the device refuses that)."""
        return replace(
            self,
            channels=tuple(
                replace(ch, ceiling_ma=ceiling_ma, hold_ma=min(ch.hold_ma, ceiling_ma))
                if ch.channel == channel
                else ch
                for ch in self.channels
            ),
        )

    # -------------------------------------------------------------- bytes
    def to_bytes(self) -> bytes:
        out = bytearray(
            HEADER.pack(
                self.version,
                len(self.channels),
                self.heartbeat_timeout_ms,
                self.grace_ms,
                self.ramp_down_ms,
                self.max_swing_ms,
                self.min_sit_down_ms,
                self.min_double_stance_ms,
                self.swing_window_ms,
                min(max(self.max_swing_share_pct, 0), 0xFF),
                0,
            )
        )
        for ch in sorted(self.channels, key=lambda c: c.channel):
            out += RECORD.pack(
                ch.channel,
                int(ch.role),
                _u16(ch.ceiling_ma * 10),
                _u16(ch.stance_min_ma * 10),
                _u16(ch.hold_ma * 10),
                _u16(ch.max_rise_ma_per_s),
                _u16(ch.max_fall_ma_per_s),
                _u16(ch.max_rms_ma * 100),
                _u16(ch.max_charge_uc * 100),
            )
        return bytes(out)

    def crc(self) -> int:
        return crc32c(self.to_bytes())

    def quantized(self) -> SafetyConfig:
        """What the device will hold (values at their wire resolution)."""
        return from_bytes(self.to_bytes())


def _u16(value: float) -> int:
    return min(max(round(value), 0), 0xFFFF)


def from_bytes(data: bytes) -> SafetyConfig:
    """Parse an image; structural faults raise ImageError (content is judged
    by ``problems``)."""
    if len(data) < HEADER.size:
        raise ImageError(Problem(NackField.LENGTH, None, f"{len(data)} bytes is too short"))
    if data[0] != FORMAT_VERSION:
        raise ImageError(
            Problem(
                NackField.IMAGE_VERSION,
                None,
                f"format version {data[0]}; this device reads {FORMAT_VERSION}",
            )
        )
    version, count, hb, grace, ramp, swing, sit, double_stance, window, share, _ = (
        HEADER.unpack_from(data)
    )
    if not 1 <= count <= hw.MAX_CHANNELS:
        raise ImageError(
            Problem(NackField.CHANNEL_COUNT, None, f"{count} channels; allowed 1–{hw.MAX_CHANNELS}")
        )
    if len(data) != image_size(count):
        raise ImageError(
            Problem(
                NackField.LENGTH,
                None,
                f"{len(data)} bytes for {count} channels; expected {image_size(count)}",
            )
        )
    channels = []
    for i in range(count):
        number, role, ceiling, stance, hold, rise, fall, rms, charge = RECORD.unpack_from(
            data, HEADER.size + i * RECORD.size
        )
        try:
            role_value = Role(role)
        except ValueError:
            raise ImageError(
                Problem(NackField.ROLE, number, f"role {role} is not a known role")
            ) from None
        channels.append(
            ChannelSafety(
                number,
                role_value,
                ceiling / 10,
                stance / 10,
                hold / 10,
                float(rise),
                float(fall),
                rms / 100,
                charge / 100,
            )
        )
    return SafetyConfig(
        tuple(channels),
        heartbeat_timeout_ms=hb,
        grace_ms=grace,
        ramp_down_ms=ramp,
        max_swing_ms=swing,
        min_sit_down_ms=sit,
        min_double_stance_ms=double_stance,
        swing_window_ms=window,
        max_swing_share_pct=share,
        version=version,
    )


def problems(config: SafetyConfig, channel_count: int, max_current_ma: float) -> list[Problem]:
    """Every reason the device would refuse ``config`` (empty: it accepts it)."""
    out: list[Problem] = []

    def bad(fld: NackField, channel: int | None, text: str) -> None:
        out.append(Problem(fld, channel, text))

    numbers = [ch.channel for ch in config.channels]
    if sorted(numbers) != list(range(1, channel_count + 1)):
        bad(
            NackField.CHANNEL_COUNT,
            None,
            f"channels {sorted(numbers)}; the device has channels 1–{channel_count}, each once",
        )
    roles = [ch.role for ch in config.channels if ch.role is not Role.NONE]
    for role in {r for r in roles if roles.count(r) > 1}:
        bad(NackField.ROLE, None, f"role {role.label} on more than one channel")
    for ch in config.channels:
        _channel_problems(ch, max_current_ma, bad)
    timing = (
        ("heartbeat_timeout_ms", NackField.HEARTBEAT_TIMEOUT, hw.HEARTBEAT_TIMEOUT_MS),
        ("grace_ms", NackField.GRACE, hw.GRACE_MS),
        ("ramp_down_ms", NackField.RAMP_DOWN, hw.RAMP_DOWN_MS),
        ("max_swing_ms", NackField.MAX_SWING, hw.MAX_SWING_MS),
        ("min_sit_down_ms", NackField.MIN_SIT_DOWN, hw.MIN_SIT_DOWN_MS),
        ("min_double_stance_ms", NackField.DOUBLE_STANCE, hw.MIN_DOUBLE_STANCE_MS),
        ("swing_window_ms", NackField.SWING_SHARE, hw.SWING_WINDOW_MS),
    )
    for name, fld, span in timing:
        value = getattr(config, name)
        if value not in span:
            bad(fld, None, f"{name} = {value}; allowed {span.text('ms')}")
    if config.max_swing_share_pct not in hw.MAX_SWING_SHARE_PCT:
        bad(
            NackField.SWING_SHARE,
            None,
            f"max_swing_share_pct = {config.max_swing_share_pct}; allowed "
            f"{hw.MAX_SWING_SHARE_PCT.text('%')}",
        )
    if config.swing_window_ms * config.max_swing_share_pct // 100 < config.max_swing_ms:
        bad(
            NackField.SWING_SHARE,
            None,
            f"a {config.max_swing_share_pct} % share of {config.swing_window_ms} ms is shorter "
            f"than one swing of max_swing_ms {config.max_swing_ms}",
        )
    if config.ramp_down_ms < config.min_sit_down_ms:
        bad(
            NackField.RAMP_DOWN,
            None,
            f"ramp_down_ms {config.ramp_down_ms} is shorter than min_sit_down_ms "
            f"{config.min_sit_down_ms}: the fallback would sit the patient down too fast",
        )
    return out


def _channel_problems(ch: ChannelSafety, max_current_ma: float, bad: _Bad) -> None:
    n = ch.channel
    if not 0 <= ch.ceiling_ma <= max_current_ma:
        bad(NackField.CEILING, n, f"ceiling {ch.ceiling_ma:g} mA; allowed 0–{max_current_ma:g} mA")
    if ch.stance_min_ma > ch.ceiling_ma:
        bad(
            NackField.STANCE_MIN,
            n,
            f"stance minimum {ch.stance_min_ma:g} mA is above the ceiling {ch.ceiling_ma:g} mA",
        )
    if ch.hold_ma > ch.ceiling_ma:
        bad(
            NackField.HOLD_CURRENT,
            n,
            f"hold level {ch.hold_ma:g} mA is above the ceiling {ch.ceiling_ma:g} mA",
        )
    if ch.role.is_quadriceps and ch.stance_min_ma <= 0:
        bad(NackField.STANCE_MIN, n, f"{ch.role.label} needs a stance minimum above 0 mA")
    if ch.role.is_standing:
        if ch.hold_ma <= 0:
            bad(NackField.HOLD_CURRENT, n, f"{ch.role.label} needs a hold level above 0 mA")
        elif ch.hold_ma < ch.stance_min_ma:
            bad(
                NackField.HOLD_CURRENT,
                n,
                f"hold level {ch.hold_ma:g} mA is below the stance minimum "
                f"{ch.stance_min_ma:g} mA: a fallback would let the knee buckle",
            )
    elif ch.stance_min_ma or ch.hold_ma:
        bad(
            NackField.ROLE,
            n,
            f"role {ch.role.label} has no stance minimum or hold level (set them to 0)",
        )
    for name, fld, span in (
        ("max_rise_ma_per_s", NackField.RISE_RATE, hw.RISE_MA_PER_S),
        ("max_fall_ma_per_s", NackField.FALL_RATE, hw.FALL_MA_PER_S),
    ):
        value = getattr(ch, name)
        if value not in span:
            bad(fld, n, f"{name} = {value:g}; allowed {span.text('mA/s')}")
    if not 0 < ch.max_rms_ma <= hw.MAX_RMS_CURRENT_MA:
        bad(
            NackField.RMS,
            n,
            f"max r.m.s. {ch.max_rms_ma:g} mA; allowed above 0 up to {hw.MAX_RMS_CURRENT_MA:g} mA",
        )
    if not 0 < ch.max_charge_uc <= hw.MAX_CHARGE_UC:
        bad(
            NackField.CHARGE,
            n,
            f"max charge {ch.max_charge_uc:g} µC; allowed above 0 up to {hw.MAX_CHARGE_UC:g} µC",
        )
