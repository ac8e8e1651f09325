"""Counters of every way a frame can go wrong, kept by each end of the link."""

from __future__ import annotations

import threading
from collections import Counter
from enum import Enum, StrEnum


class Category(Enum):
    """What a counter says about the link."""

    TRAFFIC = "traffic"  # what flowed, not what went wrong
    LINK_EVENT = "link_event"  # went wrong, but not about a received frame
    REJECTION = "rejection"  # a frame (or bytes of one) received and never acted on


class Count(StrEnum):
    """Every counter a link end keeps, each with its category. A counter that
    is not a member cannot be bumped (mypy and ``LinkCounters.bump``), so a
    new way for a frame to go wrong is classified where it is named, not by
    whoever sums the counters later."""

    # traffic
    FRAMES_RX = "frames_rx"
    FRAMES_TX = "frames_tx"
    PACKETS_RX = "packets_rx"
    PACKETS_TX = "packets_tx"
    ACKS_RX = "acks_rx"
    COMMANDS_APPLIED = "commands_applied"
    RETRIES = "retries"
    NACKS = "nacks"
    ACK_TIMEOUTS = "ack_timeouts"
    GARBAGE_BYTES = "garbage_bytes"
    TX_DROPPED = "tx_dropped"
    # link events
    DEVICE_LOST = "device_lost"
    SESSIONS_LOST = "sessions_lost"
    LOST_FRAMES = "lost_frames"
    TX_ERRORS = "tx_errors"
    RX_ERRORS = "rx_errors"
    CLOSE_ERRORS = "close_errors"
    LISTENER_ERRORS = "listener_errors"
    COMMAND_LISTENER_ERRORS = "command_listener_errors"
    HEARTBEATS_WITHHELD = "heartbeats_withheld"
    WATCHDOG_WITHHELD = "watchdog_withheld"
    INITS = "inits"
    MODE_PROBE_FAILURES = "mode_probe_failures"
    STIMULATION_ERRORS = "stimulation_errors"
    # device loop iterations that left input waiting in the OS buffer (their
    # link budget spent: sim.device_runner); frames dropped over the budget
    # are rejections (``rx_over_budget``)
    RX_BACKLOG_TICKS = "rx_backlog_ticks"
    # rejections: the frame layer (hal.errors.FrameError kinds)
    FRAME_ERROR = "frame_error"
    COBS_ERRORS = "cobs_errors"
    FRAME_CRC_ERRORS = "frame_crc_errors"
    LENGTH_ERRORS = "length_errors"
    OVERSIZE_FRAMES = "oversize_frames"
    UNKNOWN_IDS = "unknown_ids"
    E2E_CRC_ERRORS = "e2e_crc_errors"
    DECODE_ERRORS = "decode_errors"
    WRONG_DIRECTION = "wrong_direction"
    # rejections: freshness and sessions (hal.link_verifier.DropReason)
    DUPLICATES = "duplicates"
    STALE = "stale"
    RESYNCS_HELD = "resyncs_held"
    UNBOUND_IN_SESSION = "unbound_in_session"
    # rejections: protocol 3's device-to-host tags (hal.device_tags)
    DEVICE_TAG_FAILURES = "device_tag_failures"
    DEVICE_TAGS_MISSING = "device_tags_missing"
    DEVICE_TAGS_UNCHECKED = "device_tags_unchecked"
    DEVICE_TAG_HOLD_OVERFLOWS = "device_tag_hold_overflows"
    DEVICE_TAGS_WITHOUT_FRAME = "device_tags_without_frame"
    # EmgSamples held for a batch tag that failed or never came, given up
    # whole (hal.emg_tags): one per batch (its frames: device_tags_missing)
    EMG_BATCHES_DROPPED = "emg_batches_dropped"
    RESYNCS = "resyncs"
    RESEALS = "reseals"
    UNMATCHED_ACKS = "unmatched_acks"
    VERSION_MISMATCH = "version_mismatch"
    UNEXPECTED_PACKETS = "unexpected_packets"
    # a HandleLoad frame that verified but whose values are not a reading
    # (hal.handle_load): refused whole
    HANDLE_LOAD_REFUSED = "handle_load_refused"
    # rejections: adapters (SLCAN, CAN)
    ADAPTER_GARBAGE = "adapter_garbage"
    CAN_REJECTED_FRAMES = "can_rejected_frames"
    SLCAN_BAD_LINES = "slcan_bad_lines"
    SLCAN_CLOSE_HELD = "slcan_close_held"
    # rejections: the ScienceMode 2 packet decoder (hal.sciencemode2.packet)
    TRUNCATED = "truncated"
    NOISE_BYTES = "noise_bytes"
    OVERSIZE = "oversize"
    BAD_HEADER = "bad_header"
    CRC_ERRORS = "crc_errors"
    BAD_STUFFING = "bad_stuffing"

    @property
    def category(self) -> Category:
        if self in _TRAFFIC:
            return Category.TRAFFIC
        if self in _LINK_EVENTS:
            return Category.LINK_EVENT
        return Category.REJECTION


_FIRST_EVENT = list(Count).index(Count.DEVICE_LOST)
_FIRST_REJECTION = list(Count).index(Count.FRAME_ERROR)
_TRAFFIC = frozenset(list(Count)[:_FIRST_EVENT])
_LINK_EVENTS = frozenset(list(Count)[_FIRST_EVENT:_FIRST_REJECTION])
TRAFFIC: frozenset[str] = frozenset(c.value for c in _TRAFFIC)
LINK_EVENTS: frozenset[str] = frozenset(c.value for c in _LINK_EVENTS)


class LinkCounters:
    """Thread-safe named counters. Names are the ``kind`` of each FrameError
    plus the link-level events (``frames_rx``, ``duplicates``, ``retries``...)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()

    def bump(self, kind: Count, n: int = 1) -> None:
        if not isinstance(kind, Count):
            raise TypeError(f"{kind!r} is not a link counter (hal.counters.Count)")
        with self._lock:
            self._counts[kind.value] += n

    def __getitem__(self, kind: str) -> int:
        with self._lock:
            return self._counts[kind]

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def rejected_frames(self) -> int:
        """Frames (or bytes of would-be frames) received but never acted on,
        whatever the reason: every counter that is neither traffic nor a
        link event."""
        with self._lock:
            return sum(
                v for k, v in self._counts.items() if Count(k).category is Category.REJECTION
            )

    def link_events(self) -> int:
        """Things that went wrong on the link that are not a received frame
        (the device lost, a send or receive that raised, a withheld heartbeat)."""
        with self._lock:
            return sum(
                v for k, v in self._counts.items() if Count(k).category is Category.LINK_EVENT
            )
