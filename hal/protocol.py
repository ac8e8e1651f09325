"""Named values of the link protocol. The DBC's VAL_ tables are the source;
``tests/test_catalog.py`` fails if these enums and the DBC ever disagree."""

from __future__ import annotations

from enum import IntEnum

PROTOCOL_VERSION = 1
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


class Field(IntEnum):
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


class DeviceState(IntEnum):
    DISARMED = 0
    ARMED = 1
    FALLBACK_HOLD = 2
    FALLBACK_RAMP = 3
    ESTOP = 4


class Phase(IntEnum):
    STANDBY = 0
    STAND_UP = 1
    STANCE = 2
    SWING_LEFT = 3
    SWING_RIGHT = 4
    SIT_DOWN = 5

    @property
    def is_standing(self) -> bool:
        return self in (
            Phase.STAND_UP,
            Phase.STANCE,
            Phase.SWING_LEFT,
            Phase.SWING_RIGHT,
            Phase.SIT_DOWN,
        )


class Role(IntEnum):
    NONE = 0
    QUAD_L = 1
    QUAD_R = 2
    PERONEAL_L = 3
    PERONEAL_R = 4
    GLUTEAL_L = 5
    GLUTEAL_R = 6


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


# Host -> device messages that are commands (sequence-numbered, acked).
COMMANDS = frozenset(
    {
        "Connect",
        "SetChannel",
        "SetCeiling",
        "SetSequence",
        "Arm",
        "SetPhase",
        "ResetEmergencyStop",
        "SetSafetyTiming",
        "SetFallback",
        "SetEmgStream",
        "SetSuppressor",
        "EmergencyStop",
    }
)
HOST_TO_DEVICE = COMMANDS | {"HostHeartbeat"}
DEVICE_TO_HOST = frozenset(
    {
        "CommandAck",
        "DeviceStatus",
        "ChannelStatus",
        "SuppressorStatus",
        "PulseSync",
        "WalkerInput",
        "EmgTimebase",
        "EmgSamples",
    }
)
