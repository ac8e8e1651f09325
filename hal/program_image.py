"""Device program images: a training programme plus the patient's channel plan
as the stimulator stores it in a program slot (store regions 1..8) and runs it
in local mode. The host compiles and checks it (``stimulator.program_image``);
the device checks it again with the same ``problems`` on commit, on select and
at power-on, against the safety configuration it has stored then. Byte layout
(format version 1, little endian; docs/protocol.md "Program images"):

    offset size field
    0      1    format version (1)
    1      1    kind: 1 walk, 2 stand (timed rests), 3 sit (quadriceps exercise)
    2      1    channel count N (= the device's)
    3      1    run handle: 0 left, 1 right
    4      2    image length in bytes (72 + 8·N + 4)
    6      1    stand-up roles: bit (role - 1) set for each role the stand-up ramps
    7      1    flags: bit 0 alternate legs (sit)
    8      16   name, UTF-8, NUL padded
    24     4    created, Unix time in s
    28     2    stand-up ramp, ms
    30     2    swing, ms
    32     2    quadriceps return ramp after a swing, ms
    34     2    sit-down ramp, ms
    36     2    joystick step, 0.1 mA
    38     2    joystick repeat delay, ms
    40     2    joystick repeat period, ms
    42     2    stance floor of the joystick, 0.1 mA
    44     2    peroneal onset rate, mA/s
    46     1    exercised role 1 (sit), 0 otherwise
    47     1    exercised role 2 (sit), 0 none
    48     2    count: standing bouts (stand) or repetitions (sit), else 0
    50     4    standing bout, ms (stand)
    54     4    seated rest, ms (stand)
    58     2    exercise ramp up, ms (sit)
    60     2    exercise hold, ms (sit)
    62     2    exercise ramp down, ms (sit)
    64     4    exercise rest, ms (sit)
    68     4    exercise total time, ms (sit)
    72     8·N  one record per channel, channels 1..N in order:
      +0   1    channel
      +1   1    role (as in the safety configuration; it must match it)
      +2   2    level, 0.1 mA: stance (standing roles), swing (peroneal),
                contraction (exercised quadriceps); 0 for an unused channel
      +4   2    pulse width, µs
      +6   2    frequency, 0.1 Hz
    end-4  4    CRC-32C of every byte before it

The image's CRC (``ProgramImage.crc``, ``listed_crc``: what the slot listing
and ``fes program list`` show) is that trailer, the CRC-32C of the body: two
images that differ in one byte (in any burst of up to 32 bits) always list
different CRCs. A CRC-32C over the whole image, trailer included, is the same
for every intact image (CRC-32C's residue, ``RESIDUE``): it tells a corrupt
image from an intact one, never one programme from another.

Every parser here is total: ``from_bytes`` returns an image or raises
``ImageError`` (naming the NACK field), whatever the bytes; ``problems``
returns the reasons, never raises, for any image it returned and any safety
configuration.

Everything a programme times is held in whole milliseconds and every current
in 0.1 mA, and the host runs the programme at that resolution too
(``quantized``), so both ends compute the same demands."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, replace

from hal import hardware_limits as hw
from hal.crc import crc32c
from hal.dose import charge_per_pulse_uc, rms_current_ma
from hal.protocol import Handle, NackField, Role
from hal.safety_config import ImageError, Problem, SafetyConfig
from hal.walker_core import QUADS, STAND_ROLES, CoreProgram, ProgramKind

FORMAT_VERSION = 1
HEADER = struct.Struct("<BBBBHBB16sIHHHHHHHHHBBHIIHHHII")
RECORD = struct.Struct("<BBHHH")
TRAILER = struct.Struct("<I")
NAME_BYTES = 16
SLOT_COUNT = 8  # store regions 1..8
FLAG_ALTERNATE = 0x01
# CRC-32C over any bytes followed by their own CRC-32C (little endian).
RESIDUE = 0x48674BC7
_Bad = Callable[[NackField, "int | None", str], None]


def image_size(channel_count: int) -> int:
    return HEADER.size + RECORD.size * channel_count + TRAILER.size


MAX_PROGRAM_BYTES = image_size(hw.MAX_CHANNELS)


@dataclass(frozen=True)
class ImageChannel:
    channel: int
    role: Role
    level_ma: float
    pulse_width_us: int
    frequency_hz: float


@dataclass(frozen=True)
class ProgramImage:
    core: CoreProgram
    channels: tuple[ImageChannel, ...]
    run_handle: Handle = Handle.RIGHT
    created_s: int = 0
    version: int = FORMAT_VERSION

    @property
    def roles(self) -> dict[str, int]:
        """Role label -> channel, for the state machine."""
        return {ch.role.label: ch.channel for ch in self.channels if ch.role is not Role.NONE}

    def channel(self, number: int) -> ImageChannel | None:
        for ch in self.channels:
            if ch.channel == number:
                return ch
        return None

    def to_bytes(self) -> bytes:
        core = self.core
        count = 0
        if core.kind is ProgramKind.STAND:
            count = core.bouts
        elif core.kind is ProgramKind.SIT:
            count = core.repetitions
        ex = [int(Role.from_label(r)) for r in core.exercise_roles] + [0, 0]
        mask = 0
        for label in core.stand_up_roles:
            mask |= 1 << (int(Role.from_label(label)) - 1)
        body = bytearray(
            HEADER.pack(
                self.version,
                int(core.kind),
                len(self.channels),
                int(self.run_handle),
                image_size(len(self.channels)),
                mask,
                FLAG_ALTERNATE if core.alternate else 0,
                core.name.encode("utf-8")[:NAME_BYTES],
                self.created_s & 0xFFFFFFFF,
                _ms(core.stand_up_ramp_s),
                _ms(core.swing_s),
                _ms(core.quad_return_ramp_s),
                _ms(core.sit_down_ramp_s),
                _dma(core.adjust_step_ma),
                _ms(core.repeat_delay_s),
                _ms(core.repeat_every_s),
                _dma(core.min_stance_ma),
                _u16(core.max_rise_ma_per_s),
                ex[0],
                ex[1],
                count,
                _ms32(core.stand_s),
                _ms32(core.rest_s),
                _ms(core.ramp_up_s),
                _ms(core.on_s),
                _ms(core.ramp_down_s),
                _ms32(core.off_s),
                _ms32(core.total_s),
            )
        )
        for ch in sorted(self.channels, key=lambda c: c.channel):
            body += RECORD.pack(
                ch.channel,
                int(ch.role),
                _dma(ch.level_ma),
                _u16(ch.pulse_width_us),
                _u16(ch.frequency_hz * 10),
            )
        return bytes(body) + TRAILER.pack(crc32c(bytes(body)))

    def crc(self) -> int:
        """The image's own CRC: CRC-32C of its body, every byte before the
        trailer (= the trailer's value). What the slot listing reports
        (``listed_crc``); not what StoreCommit carries, which is CRC-32C over
        every staged byte, trailer included (``RESIDUE`` for any intact image)."""
        return crc32c(self.to_bytes()[: -TRAILER.size])


def listed_crc(raw: bytes | bytearray) -> int:
    """The CRC the slot listing reports for the stored bytes ``raw``: CRC-32C
    of the body (every byte before the 4-byte trailer), computed, not read, so
    it equals the trailer (and ``ProgramImage.crc``) for an intact image and
    still names a corrupt one's content; 0 for an empty slot. Never raises."""
    if not raw:
        return 0
    return crc32c(bytes(raw[: -TRAILER.size]) if len(raw) > TRAILER.size else bytes(raw))


def _u16(value: float) -> int:
    return min(max(round(value), 0), 0xFFFF)


def _ms(seconds: float) -> int:
    return _u16(seconds * 1000)


def _ms32(seconds: float) -> int:
    return min(max(round(seconds * 1000), 0), 0xFFFFFFFF)


def _dma(current_ma: float) -> int:
    return _u16(current_ma * 10)


def quantized(core: CoreProgram) -> CoreProgram:
    """``core`` at the resolution an image holds (ms, 0.1 mA)."""

    def s(value: float) -> float:
        return round(value * 1000) / 1000

    def ma(value: float) -> float:
        return round(value * 10) / 10

    return replace(
        core,
        name=core.name.encode("utf-8")[:NAME_BYTES].decode("utf-8", "ignore"),
        levels_ma={r: ma(v) for r, v in core.levels_ma.items()},
        stand_up_ramp_s=s(core.stand_up_ramp_s),
        swing_s=s(core.swing_s),
        quad_return_ramp_s=s(core.quad_return_ramp_s),
        sit_down_ramp_s=s(core.sit_down_ramp_s),
        adjust_step_ma=ma(core.adjust_step_ma),
        repeat_delay_s=s(core.repeat_delay_s),
        repeat_every_s=s(core.repeat_every_s),
        min_stance_ma=ma(core.min_stance_ma),
        max_rise_ma_per_s=float(round(core.max_rise_ma_per_s)),
        stand_s=s(core.stand_s),
        rest_s=s(core.rest_s),
        ramp_up_s=s(core.ramp_up_s),
        on_s=s(core.on_s),
        ramp_down_s=s(core.ramp_down_s),
        off_s=s(core.off_s),
        total_s=s(core.total_s),
    )


def _role(value: int, channel: int | None) -> Role:
    try:
        return Role(value)
    except ValueError:
        raise ImageError(
            Problem(NackField.ROLE, channel, f"role {value} is not a known role")
        ) from None


def from_bytes(data: bytes) -> ProgramImage:
    """Parse an image; structural faults raise ImageError (content is judged
    by ``problems``, against the stored safety configuration)."""
    if len(data) < HEADER.size + TRAILER.size:
        raise ImageError(Problem(NackField.LENGTH, None, f"{len(data)} bytes is too short"))
    if data[0] != FORMAT_VERSION:
        raise ImageError(
            Problem(
                NackField.IMAGE_VERSION,
                None,
                f"program image format {data[0]}; this device reads {FORMAT_VERSION}",
            )
        )
    (
        version,
        kind,
        count,
        run_handle,
        length,
        mask,
        flags,
        raw_name,
        created,
        stand_up_ms,
        swing_ms,
        return_ms,
        sit_ms,
        step_dma,
        repeat_delay_ms,
        repeat_every_ms,
        floor_dma,
        rise,
        ex1,
        ex2,
        n,
        stand_ms,
        rest_ms,
        up_ms,
        on_ms,
        down_ms,
        off_ms,
        total_ms,
    ) = HEADER.unpack_from(data)
    if not 1 <= count <= hw.MAX_CHANNELS:
        raise ImageError(
            Problem(NackField.CHANNEL_COUNT, None, f"{count} channels; allowed 1–{hw.MAX_CHANNELS}")
        )
    expected = image_size(count)
    if len(data) != expected or length != expected:
        raise ImageError(
            Problem(
                NackField.LENGTH,
                None,
                f"{len(data)} bytes (length field {length}) for {count} channels; "
                f"expected {expected}",
            )
        )
    (stored_crc,) = TRAILER.unpack_from(data, expected - TRAILER.size)
    if crc32c(data[: expected - TRAILER.size]) != stored_crc:
        raise ImageError(Problem(NackField.IMAGE_CRC, None, "the image's own CRC-32C is wrong"))
    try:
        program_kind = ProgramKind(kind)
    except ValueError:
        raise ImageError(
            Problem(NackField.PROGRAM, None, f"kind {kind}; known: 1 walk, 2 stand, 3 sit")
        ) from None
    if run_handle not in (0, 1):
        raise ImageError(Problem(NackField.PROGRAM, None, f"run handle {run_handle}; 0 or 1"))
    try:
        name = raw_name.rstrip(b"\0").decode("utf-8")
    except UnicodeDecodeError:
        raise ImageError(Problem(NackField.PROGRAM, None, "the name is not UTF-8")) from None
    channels = []
    for i in range(count):
        number, role, level, pw, freq = RECORD.unpack_from(data, HEADER.size + i * RECORD.size)
        channels.append(ImageChannel(number, _role(role, number), level / 10, pw, freq / 10))
    stand_up_roles = tuple(
        r.label for r in Role if r is not Role.NONE and mask & (1 << (int(r) - 1))
    )
    exercise = tuple(_role(v, None).label for v in (ex1, ex2) if v)
    levels = {c.role.label: c.level_ma for c in channels if c.role is not Role.NONE and c.level_ma}
    core = CoreProgram(
        kind=program_kind,
        name=name,
        levels_ma=levels,
        stand_up_ramp_s=stand_up_ms / 1000,
        stand_up_roles=stand_up_roles,
        swing_s=swing_ms / 1000,
        quad_return_ramp_s=return_ms / 1000,
        sit_down_ramp_s=sit_ms / 1000,
        adjust_step_ma=step_dma / 10,
        repeat_delay_s=repeat_delay_ms / 1000,
        repeat_every_s=repeat_every_ms / 1000,
        min_stance_ma=floor_dma / 10,
        max_rise_ma_per_s=float(rise),
        stand_s=stand_ms / 1000 if program_kind is ProgramKind.STAND else 0.0,
        rest_s=rest_ms / 1000 if program_kind is ProgramKind.STAND else 0.0,
        bouts=n if program_kind is ProgramKind.STAND else 0,
        exercise_roles=exercise,
        ramp_up_s=up_ms / 1000,
        on_s=on_ms / 1000,
        ramp_down_s=down_ms / 1000,
        off_s=off_ms / 1000,
        repetitions=n if program_kind is ProgramKind.SIT else 0,
        alternate=bool(flags & FLAG_ALTERNATE),
        total_s=total_ms / 1000,
    )
    return ProgramImage(core, tuple(channels), Handle(run_handle), created, version)


# ----------------------------------------------------------------- rules
@dataclass(frozen=True)
class Ramp:
    """One change a programme makes between 0 and a channel's level: the
    stand-up (0 to the stance level), an exercise's ramp up (0 to the
    contraction level) and ramp down (back to 0). ``seconds`` 0 is a step."""

    what: str  # how a reason names it: "stand-up ramp", "stand_up.ramp_s", ...
    role: str
    seconds: float
    level_ma: float
    rising: bool = True
    step_why: str = ""  # for a step that is not a ramp of 0 s: why it steps


def ramps(core: CoreProgram) -> list[Ramp]:
    """Every ramp from 0 or to 0 that ``core``'s state machine
    (``hal.walker_core``) makes, by role, at the levels it holds. A standing
    role with a stance level that the stand-up does not ramp steps to it as
    the stand-up ends (STANCE holds every standing role at its level)."""
    levels = {r: v for r, v in core.levels_ma.items() if v > 0}
    if core.kind is ProgramKind.SIT:
        out = []
        for role in dict.fromkeys(core.exercise_roles):
            if role in levels:
                out.append(Ramp("exercise ramp up", role, core.ramp_up_s, levels[role]))
                out.append(Ramp("exercise ramp down", role, core.ramp_down_s, levels[role], False))
        return out
    out = [
        Ramp("stand-up ramp", role, core.stand_up_ramp_s, levels[role])
        for role in dict.fromkeys(core.stand_up_roles)
        if role in levels
    ]
    for role in STAND_ROLES:
        if role in levels and role not in core.stand_up_roles:
            why = f"{role} is not among the stand-up roles: it steps"
            out.append(Ramp("stand-up", role, 0.0, levels[role], step_why=why))
    return out


def ramp_text(ramp: Ramp, allowed_ma_per_s: float, rule: str) -> str | None:
    """Why ``ramp`` is faster than ``allowed_ma_per_s`` (``rule`` names where
    that rate comes from), or None if it is not. Never divides by zero."""
    level = ramp.level_ma
    if level <= max(allowed_ma_per_s, 0.0) * ramp.seconds * (1 + 1e-9):
        return None
    where = f"to {level:g} mA" if ramp.rising else f"from {level:g} mA to 0"
    if ramp.step_why:
        lead = f"{ramp.step_why} {where} at once as the stand-up ends"
    elif ramp.seconds > 0:
        lead = (
            f"{ramp.what} {ramp.seconds:g} s takes {ramp.role} {where} "
            f"at {level / ramp.seconds:.0f} mA/s"
        )
    else:
        lead = f"{ramp.what} 0 s takes {ramp.role} {where} at once"
    if allowed_ma_per_s > 0:
        least = math.ceil(level / allowed_ma_per_s * 1000 - 1e-6) / 1000
        return f"{lead}; {rule} allows {allowed_ma_per_s:g} mA/s (≥ {least:g} s)"
    return f"{lead}; {rule} allows no change at all"


def _span(
    bad: _Bad, fld: NackField, name: str, value: float, lo: float, hi: float, unit: str
) -> None:
    if not lo <= value <= hi:
        bad(fld, None, f"{name} = {value:g} {unit}; allowed {lo:g}–{hi:g} {unit}")


def problems(
    image: ProgramImage,
    config: SafetyConfig | None,
    channel_count: int,
    pulse_width_us: tuple[float, float] = (hw.PULSE_WIDTH_US.lo, hw.PULSE_WIDTH_US.hi),
    frequency_hz: tuple[float, float] = (hw.FREQUENCY_HZ.lo, hw.FREQUENCY_HZ.hi),
) -> list[Problem]:
    """Every reason the device would refuse ``image`` with the safety
    configuration ``config`` stored (empty: it accepts it). The programme must
    lie inside the configuration: the same roles on the same channels, every
    level within its channel's ceiling and dose caps, the quadriceps' stance
    levels at or above their minimum, no swing longer and no sit-down quicker
    than the configuration allows, no ramp from or to 0 (``ramps``) faster
    than the channel's stored rise or fall rate. Never raises."""
    out: list[Problem] = []

    def bad(fld: NackField, channel: int | None, text: str) -> None:
        out.append(Problem(fld, channel, text))

    if config is None:
        bad(NackField.STORE, None, "no safety configuration stored: a programme needs one")
        return out
    core = image.core
    numbers = [ch.channel for ch in image.channels]
    if sorted(numbers) != list(range(1, channel_count + 1)):
        bad(
            NackField.CHANNEL_COUNT,
            None,
            f"channels {sorted(numbers)}; the device has channels 1–{channel_count}, each once",
        )
        return out
    for ch in image.channels:
        _channel_problems(ch, image, config, pulse_width_us, frequency_hz, bad)
    _timing_problems(core, config, bad)
    roles = image.roles
    used = {
        ProgramKind.WALK: ("quad_l", "quad_r", "peroneal_l", "peroneal_r"),
        ProgramKind.STAND: QUADS,
        ProgramKind.SIT: core.exercise_roles,
    }[core.kind]
    for label in used:
        if label not in roles:
            bad(NackField.ROLE, None, f"the {core.kind.label} programme needs a {label} channel")
        elif core.levels_ma.get(label, 0.0) <= 0:
            bad(NackField.PROGRAM, roles[label], f"{label} needs a level above 0 mA")
    if core.kind is not ProgramKind.SIT:
        for label in core.stand_up_roles:
            if not Role.from_label(label).is_standing:
                bad(NackField.PROGRAM, None, f"stand-up role {label} is not a standing role")
        if not set(QUADS) <= set(core.stand_up_roles):
            bad(NackField.PROGRAM, None, "the stand-up must ramp both quadriceps")
    return out


def _channel_problems(
    ch: ImageChannel,
    image: ProgramImage,
    config: SafetyConfig,
    pulse_width_us: tuple[float, float],
    frequency_hz: tuple[float, float],
    bad: _Bad,
) -> None:
    n = ch.channel
    stored = config.channel(n)
    if stored is None or stored.role is not ch.role:
        what = stored.role.label if stored is not None else "nothing"
        bad(
            NackField.ROLE,
            n,
            f"role {ch.role.label} here, but the stored configuration has {what} on channel {n}",
        )
        return
    if not pulse_width_us[0] <= ch.pulse_width_us <= pulse_width_us[1]:
        bad(
            NackField.PULSE_WIDTH,
            n,
            f"pulse width {ch.pulse_width_us} µs; allowed "
            f"{pulse_width_us[0]:g}–{pulse_width_us[1]:g} µs",
        )
    if not frequency_hz[0] <= ch.frequency_hz <= frequency_hz[1]:
        bad(
            NackField.FREQUENCY,
            n,
            f"frequency {ch.frequency_hz:g} Hz; allowed {frequency_hz[0]:g}–{frequency_hz[1]:g} Hz",
        )
    level = ch.level_ma
    tolerance = hw.CURRENT_RESOLUTION_MA / 2
    if ch.role is Role.NONE and level > 0:
        bad(NackField.ROLE, n, f"an unused channel with a level of {level:g} mA")
    if level > stored.ceiling_ma + tolerance:
        bad(
            NackField.CEILING,
            n,
            f"level {level:g} mA is above the stored ceiling {stored.ceiling_ma:g} mA",
        )
    if level > 0:
        if charge_per_pulse_uc(level, ch.pulse_width_us) > stored.max_charge_uc + 1e-9:
            bad(
                NackField.CHARGE,
                n,
                f"{level:g} mA × {ch.pulse_width_us} µs is above the stored charge cap "
                f"{stored.max_charge_uc:g} µC",
            )
        rms = rms_current_ma(level, ch.pulse_width_us, ch.frequency_hz)
        if rms > stored.max_rms_ma + 1e-9:
            bad(
                NackField.RMS,
                n,
                f"{rms:.1f} mA r.m.s. is above the stored cap {stored.max_rms_ma:g} mA",
            )
    core = image.core
    standing = core.kind is not ProgramKind.SIT
    if standing and ch.role.is_quadriceps and level + tolerance < stored.stance_min_ma:
        bad(
            NackField.STANCE_MIN,
            n,
            f"stance level {level:g} mA is below the stored stance minimum "
            f"{stored.stance_min_ma:g} mA",
        )
    if ch.role is not Role.NONE and image.roles.get(ch.role.label) == n:
        for ramp in ramps(core):
            if ramp.role != ch.role.label:
                continue
            rising = ramp.rising
            allowed = stored.max_rise_ma_per_s if rising else stored.max_fall_ma_per_s
            why = ramp_text(ramp, allowed, f"the stored {'rise' if rising else 'fall'} rate")
            if why is not None:
                bad(NackField.RISE_RATE, n, why)
    if standing and ch.role.is_peroneal and core.max_rise_ma_per_s > stored.max_rise_ma_per_s:
        bad(
            NackField.RISE_RATE,
            n,
            f"the swing onset at {core.max_rise_ma_per_s:g} mA/s is faster than the stored "
            f"{stored.max_rise_ma_per_s:g} mA/s",
        )


def _timing_problems(core: CoreProgram, config: SafetyConfig, bad: _Bad) -> None:
    p = NackField.PROGRAM
    _span(bad, p, "joystick step", core.adjust_step_ma, 0.1, 20, "mA")
    _span(bad, p, "repeat delay", core.repeat_delay_s, 0.001, 5, "s")
    _span(bad, p, "repeat period", core.repeat_every_s, 0.1, 5, "s")
    if core.kind is ProgramKind.SIT:
        _span(bad, p, "exercise ramp up", core.ramp_up_s, 0.001, 10, "s")
        _span(bad, p, "exercise hold", core.on_s, 0, 60, "s")
        _span(bad, p, "exercise ramp down", core.ramp_down_s, 0.001, 10, "s")
        _span(bad, p, "exercise rest", core.off_s, 0, 120, "s")
        _span(bad, p, "repetitions", core.repetitions, 1, 500, "")
        _span(bad, p, "total time", core.total_s, 0.001, 7200, "s")
        roles = core.exercise_roles
        if not roles or len(set(roles)) != len(roles) or not set(roles) <= set(QUADS):
            bad(p, None, f"exercised roles {list(roles)}: one or both quadriceps, each once")
        return
    _span(bad, p, "stand-up ramp", core.stand_up_ramp_s, 0.001, 10, "s")
    _span(bad, p, "sit-down ramp", core.sit_down_ramp_s, 0.001, 10, "s")
    if core.sit_down_ramp_s * 1000 < config.min_sit_down_ms:
        bad(
            NackField.MIN_SIT_DOWN,
            None,
            f"sit-down ramp {core.sit_down_ramp_s:g} s is quicker than the stored minimum "
            f"{config.min_sit_down_ms} ms",
        )
    floors = [c.stance_min_ma for c in config.channels if c.role.is_quadriceps]
    if floors and core.min_stance_ma + hw.CURRENT_RESOLUTION_MA / 2 < max(floors):
        bad(
            NackField.STANCE_MIN,
            None,
            f"the joystick's stance floor {core.min_stance_ma:g} mA is below the stored "
            f"stance minimum {max(floors):g} mA",
        )
    if core.kind is ProgramKind.WALK:
        _span(bad, p, "swing", core.swing_s, 0.001, 3, "s")
        _span(bad, p, "quadriceps return ramp", core.quad_return_ramp_s, 0, 2, "s")
        if core.swing_s * 1000 > config.max_swing_ms:
            bad(
                NackField.MAX_SWING,
                None,
                f"swing {core.swing_s:g} s is longer than the stored maximum "
                f"{config.max_swing_ms} ms",
            )
    else:
        _span(bad, p, "standing bout", core.stand_s, 0.001, 3600, "s")
        _span(bad, p, "seated rest", core.rest_s, 0, 3600, "s")
        _span(bad, p, "bouts", core.bouts, 1, 50, "")
