"""Named values of the link protocol (version 3). The DBC's VAL_ tables are the
source; ``tests/test_catalog.py`` fails if these enums and the DBC ever disagree."""

from __future__ import annotations

from enum import IntEnum
from typing import Literal

PROTOCOL_VERSION = 3
CHANNEL_MIN = 1
RESET_CONFIRM = 0x5A  # ResetEmergencyStop.confirm: a lone bit flip cannot reset a latch


class NackCode(IntEnum):
    ACK = 0
    OUT_OF_RANGE = 1
    ABOVE_CEILING = 2
    DISARMED = 3
    ESTOP_LATCHED = 4
    BAD_CHANNEL = 5
    BAD_STATE = 6
    BAD_VALUE = 7
    NOT_CONNECTED = 8
    UNSUPPORTED = 9
    NOT_OWNER = 10
    BAD_SESSION = 11
    STANCE_MIN = 12
    DOSE_LIMIT = 13
    NOT_CONFIGURED = 14
    PHASE_RULE = 15
    STORE_ERROR = 16
    LOCAL_MODE = 17
    BATTERY = 18
    NOT_PAIRED = 19  # the device holds no key, or not this host's


class NackField(IntEnum):
    """CommandAck.detail: which field a NACK is about."""

    NONE = 0
    CHANNEL = 1
    CURRENT = 2
    PULSE_WIDTH = 3
    FREQUENCY = 4
    CEILING = 5
    OFFSET = 6
    PHASE = 7
    ROLE = 8
    HOLD_CURRENT = 9
    HEARTBEAT_TIMEOUT = 10
    GRACE = 11
    RAMP_DOWN = 12
    CONFIRM = 13
    PROTOCOL_VERSION = 14
    MESSAGE = 15
    EMG_CHANNELS = 16
    EMG_RATE = 17
    BLANK = 18
    END_MARGIN = 19
    CHALLENGE = 20
    STANCE_MIN = 21
    RMS = 22
    CHARGE = 23
    RISE_RATE = 24
    FALL_RATE = 25
    MAX_SWING = 26
    MIN_SIT_DOWN = 27
    REGION = 28
    LENGTH = 29
    CHUNK = 30
    IMAGE_CRC = 31
    IMAGE_VERSION = 32
    IMAGE_INCOMPLETE = 33
    CHANNEL_COUNT = 34
    STORE = 35
    PROGRAM = 36
    SLOT = 37
    BATTERY = 38
    MODE = 39
    DOUBLE_STANCE = 40
    SWING_SHARE = 41
    PAIRING = 42


class DeviceState(IntEnum):
    DISARMED = 0
    ARMED = 1
    FALLBACK_HOLD = 2
    FALLBACK_RAMP = 3
    ESTOP = 4

    @property
    def in_fallback(self) -> bool:
        return self in (DeviceState.FALLBACK_HOLD, DeviceState.FALLBACK_RAMP)


class Phase(IntEnum):
    STANDBY = 0
    STAND_UP = 1
    STANCE = 2
    SWING_LEFT = 3
    SWING_RIGHT = 4
    SIT_DOWN = 5

    @property
    def is_standing(self) -> bool:
        """The patient is off the chair (or on the way): stopping drops him."""
        return self is not Phase.STANDBY

    @property
    def is_upright(self) -> bool:
        """Fully standing: the knees carry the body, quadriceps above their minimum."""
        return self in (Phase.STANCE, Phase.SWING_LEFT, Phase.SWING_RIGHT)

    @property
    def swing_side(self) -> str | None:
        return {Phase.SWING_LEFT: "l", Phase.SWING_RIGHT: "r"}.get(self)


RoleName = Literal["quad_l", "quad_r", "peroneal_l", "peroneal_r", "gluteal_l", "gluteal_r", "none"]


class Role(IntEnum):
    """A channel's role. Frames and the device's store carry the number;
    configuration files and the host's role-keyed maps carry the label
    (``quad_l``, ...: the member's name in lower case, ``RoleName``).
    ``Role.from_label`` and ``Role.label`` are the one mapping between the two."""

    NONE = 0
    QUAD_L = 1
    QUAD_R = 2
    PERONEAL_L = 3
    PERONEAL_R = 4
    GLUTEAL_L = 5
    GLUTEAL_R = 6

    @property
    def is_standing(self) -> bool:
        """Roles that hold the patient up: kept on (at their hold level) by a fallback."""
        return self in STANDING_ROLES

    @property
    def is_quadriceps(self) -> bool:
        return self in (Role.QUAD_L, Role.QUAD_R)

    @property
    def is_peroneal(self) -> bool:
        return self in (Role.PERONEAL_L, Role.PERONEAL_R)

    @property
    def side(self) -> str | None:
        return None if self is Role.NONE else self.name[-1].lower()

    @property
    def label(self) -> str:
        """The role as configuration files and the console spell it (``quad_l``)."""
        return self.name.lower()

    @classmethod
    def from_label(cls, label: str) -> Role:
        """The role a configuration label names (``quad_l`` -> QUAD_L);
        KeyError for a label that names none."""
        return cls[label.upper()]


STANDING_ROLES = frozenset({Role.QUAD_L, Role.QUAD_R, Role.GLUTEAL_L, Role.GLUTEAL_R})


class EStopSource(IntEnum):
    UNSPECIFIED = 0
    CONSOLE = 1
    WALKER = 2
    HOST_SUPERVISOR = 3
    DEVICE_BUTTON = 4
    CLI = 5


class Handle(IntEnum):
    LEFT = 0
    RIGHT = 1


class Control(IntEnum):
    NONE = 0
    LATERAL = 1
    MEDIAL = 2
    FORWARD = 3
    BACKWARD = 4
    SWING = 5
    RUN = 6


class ErrorFlag(IntEnum):
    """DeviceStatus.error_flags bits."""

    HOST_LINK_LOST = 1 << 0
    REJECTED_FRAMES = 1 << 1
    LOW_BATTERY = 1 << 2
    ESTOP_LATCHED = 1 << 3
    NOT_CONFIGURED = 1 << 4
    SWING_ENDED_BY_DEVICE = 1 << 5
    FOREIGN_FRAMES = 1 << 6
    BATTERY_CRITICAL = 1 << 7
    LOCAL_MODE = 1 << 8
    CLOCK_FAULT = 1 << 9
    STORE_FAULT = 1 << 10


class ConfigState(IntEnum):
    """SafetyStatus.config_state: what the device's store holds."""

    NONE = 0
    VALID = 1
    CORRUPT = 2
    UNSUPPORTED_VERSION = 3
    INVALID = 4


class ResetReason(IntEnum):
    POWER_ON = 0
    WATCHDOG = 1
    FIRMWARE_FAULT = 2
    BROWN_OUT = 3


class Region(IntEnum):
    """Regions of the device's non-volatile store (StoreBegin/Write/Commit):
    the safety configuration and the program slots 1..8."""

    SAFETY_CONFIG = 0
    SLOT_1 = 1
    SLOT_2 = 2
    SLOT_3 = 3
    SLOT_4 = 4
    SLOT_5 = 5
    SLOT_6 = 6
    SLOT_7 = 7
    SLOT_8 = 8

    @property
    def is_slot(self) -> bool:
        return self is not Region.SAFETY_CONFIG


class Mode(IntEnum):
    """Who drives the outputs: the host (remote) or the stored programme (local)."""

    REMOTE = 0
    LOCAL = 1


class SlotState(IntEnum):
    """SlotStatus.state: what a program slot holds, judged against the
    safety configuration stored now."""

    EMPTY = 0
    VALID = 1
    CORRUPT = 2  # the image fails its own CRC or does not parse
    UNSUPPORTED_VERSION = 3
    INVALID = 4  # parses, but does not fit the stored safety configuration


class BatteryLevel(IntEnum):
    """BatteryStatus.level."""

    OK = 0
    LOW = 1  # warn: the handle units and the host are told
    CRITICAL = 2  # no stand-up; a standing patient is sat down by the device
    CUT_OFF = 3  # below the pack's end voltage: brown-out


class ProgramActivity(IntEnum):
    """ProgramStatus.activity (hal.walker_core.Activity)."""

    READY = 0
    ACTIVE = 1
    RESTING = 2
    COMPLETE = 3
    WAITING_ARM = 4


def enum_or(cls: type[IntEnum], value: int, default: IntEnum) -> IntEnum:
    """``cls(value)`` for a known value, else ``default`` (no private enum maps)."""
    try:
        return cls(value)
    except ValueError:
        return default


# Host -> device messages that are commands (numbered by the command stream, acked).
COMMANDS = frozenset(
    {
        "Connect",
        "SessionOpen",
        "CloseSession",
        "SetChannel",
        "SetCeiling",
        "SetSequence",
        "Arm",
        "SetPhase",
        "ResetEmergencyStop",
        "SetEmgStream",
        "SetSuppressor",
        "StoreBegin",
        "StoreWrite",
        "StoreCommit",
        "SelectProgram",
        "ListSlots",
        "EmergencyStop",
        "Pair",
    }
)
# Authenticator carries the tag of the bound frame before it: not a command.
HOST_TO_DEVICE = COMMANDS | {"HostHeartbeat", "Authenticator"}
DEVICE_TO_HOST = frozenset(
    {
        "CommandAck",
        "SessionChallenge",
        "DeviceStatus",
        "ChannelStatus",
        "SuppressorStatus",
        "SafetyStatus",
        "PulseSync",
        "WalkerInput",
        "HandleLoad",
        "EmgTimebase",
        "EmgSamples",
        "BatteryStatus",
        "ProgramStatus",
        "SlotStatus",
        "SlotInfo",
        "SlotName",
        # The tag of the bound device frame before it (hal/auth.py).
        "DeviceAuthenticator",
    }
)
# Sealed without a session whatever the state: Connect and the challenge open
# one; EmergencyStop is honoured from anyone (and bound to a session if the
# sender has one, so the device can say whose it was).
# DeviceAuthenticator too: its counter is the tagged frame's byte 1, its CRC
# session-less (the tag inside is what binds it).
SESSIONLESS = frozenset({"Connect", "SessionChallenge", "DeviceAuthenticator"})
# Bound device frames sent without a DeviceAuthenticator of their own: a
# tag per EMG frame would double the stream, and at its maximum (half of a
# 1 Mbit/s CAN bus) the bus would not carry it (docs/protocol.md, "Device
# tags"). They are tagged per batch instead (hal/emg_tags.py): one
# DeviceAuthenticator after up to 8 of them.
UNTAGGED_DEVICE_FRAMES = frozenset({"EmgSamples"})
BATCH_TAGGED_DEVICE_FRAMES = UNTAGGED_DEVICE_FRAMES
