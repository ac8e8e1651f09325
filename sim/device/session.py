"""The device's side of a protocol-3 session: who owns the device, the
freshness of every stream bound to that session, the heartbeat clock and the
last command with its stored ack (a retry gets the identical ack frame).

A session is opened only with the challenge the device chose (single use,
short-lived), so a replayed Connect or SessionOpen opens nothing; it ends on
CloseSession, on a heartbeat timeout and at a device reset, and never
survives a link loss: a host that comes back opens a new one."""

from __future__ import annotations

from dataclasses import dataclass, field

from hal.auth import SessionKey
from hal.e2e import Freshness
from hal.entropy import SYSTEM_ENTROPY, Entropy

CHALLENGE_LIFETIME_US = 1_000_000
COMMAND_STREAM = "commands"
HEARTBEAT_STREAM = "heartbeats"


@dataclass
class Challenge:
    value: int
    host_nonce: int
    issued_us: int

    def valid(self, value: int, now_us: int) -> bool:
        return value == self.value and now_us - self.issued_us <= CHALLENGE_LIFETIME_US


def new_challenge(host_nonce: int, now_us: int, entropy: Entropy = SYSTEM_ENTROPY) -> Challenge:
    """``entropy``: the hardware's random source (``HardwareContext.entropy``)."""
    value = 0
    while value == 0:  # 0 is never a session id
        value = entropy.randbits(32)
    return Challenge(value, host_nonce, now_us)


@dataclass
class StoredCommand:
    """The last command answered, so that an identical retry is re-acked,
    not re-applied."""

    frame_id: int
    data: bytes
    ack_frame: tuple[int, bytes]
    ack_tag: tuple[int, bytes] | None = None  # the ack's DeviceAuthenticator


@dataclass
class DeviceSession:
    session_id: int
    opened_us: int
    last_heartbeat_us: int
    # The session key (hal/auth.py): every bound frame's tag is checked with it.
    key: SessionKey | None = None
    freshness: Freshness = field(init=False)
    last_command: StoredCommand | None = None
    heartbeats: int = 0
    max_gap_us: int = 0  # the longest wait between two new heartbeats

    def __post_init__(self) -> None:
        self.freshness = Freshness(self.session_id)
        # SessionOpen is command 0 of the session; heartbeats start afresh.
        self.freshness.accept(COMMAND_STREAM, 0)

    def heard(self, now_us: int) -> None:
        self.heartbeats += 1
        self.max_gap_us = max(self.max_gap_us, now_us - self.last_heartbeat_us)
        self.last_heartbeat_us = now_us

    def expired(self, now_us: int, timeout_ms: int) -> bool:
        return now_us - self.last_heartbeat_us > timeout_ms * 1000
