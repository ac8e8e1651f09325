"""The host link's timing: the heartbeat's period, how long the device may
be silent, how long a command waits for its ack and how often it is retried."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LinkTiming:
    heartbeat_period_s: float = 0.05
    device_timeout_s: float = 0.25
    ack_timeout_s: float = 0.1
    max_retries: int = 2
    estop_copies: int = 3  # an e-stop is sent this many times back to back
    # The most frames per second one device stream can carry (EMG at CAN
    # 1 Mbit/s: 3 703): bounds the catch-up of a stream whose pace is unknown.
    max_stream_rate_hz: float = 4000.0
