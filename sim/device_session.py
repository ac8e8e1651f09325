"""Compatibility: the device's session lives in ``sim.device.session``."""

from sim.device.session import (
    CHALLENGE_LIFETIME_US,
    COMMAND_STREAM,
    HEARTBEAT_STREAM,
    Challenge,
    DeviceSession,
    StoredCommand,
    new_challenge,
)

__all__ = [
    "CHALLENGE_LIFETIME_US",
    "COMMAND_STREAM",
    "HEARTBEAT_STREAM",
    "Challenge",
    "DeviceSession",
    "StoredCommand",
    "new_challenge",
]
