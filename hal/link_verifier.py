"""The host's judgement of one received frame: the end-to-end check (CRC,
session binding, freshness; hal/e2e.py), the catch-up after a one-way
outage (hal/stream_pace.py) and the device's word that it ended the session.

Single-threaded and without I/O: ``accept(frame_id, data, now_ns)`` judges
one frame against the receive state it holds and returns ``Accepted`` or
``Dropped(reason)``. It counts nothing and tells no one: the link counts the
verdict, logs drops and dispatches what was accepted (hal/host_link.py), and
calls it under the one lock that also swaps the session. Every check here was
hardened against hostile peers (tests/test_e2e_attack*.py, test_e2e_catch_up.py);
the order of the readings matters and is documented where it is made."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum

from hal.auth import SessionKey
from hal.catalog import Catalog, Decoded
from hal.counters import Count
from hal.e2e import Check, Freshness, intact
from hal.protocol import (
    BATCH_TAGGED_DEVICE_FRAMES,
    DEVICE_TO_HOST,
    SESSIONLESS,
    UNTAGGED_DEVICE_FRAMES,
)
from hal.sequence import Verdict
from hal.stream_pace import StreamPace

# A one-way outage longer than 127 frames of one stream (PulseSync at 300/s:
# 0.4 s) would lose its place; look this many times 256 frames ahead.
TELEMETRY_RESYNC_EPOCHS = 4
# Session-less statuses (host link down) in a row that mean the device ended
# our session; one could be a corrupt bound frame.
SESSION_END_EVIDENCE = 2
# Protocol 3 with device tags: the device tags its first statuses after it
# ended a session under that session's key, at the next freshness values of
# the session's DeviceStatus stream; the host tries this many values past
# the last bound status it read (bound statuses lost just before the end).
SESSION_END_TAG_WINDOW = 16
# Without such a tag a session-less status counts only once no new bound
# status came for this long (the host's device timeout): a device that reset
# lost the key and cannot tag, and a forger cannot end a session whose
# device still reports.
STATUS_TIMEOUT_NS = 250_000_000


class DropReason(Enum):
    """Why a frame was not used; the value is the link counter it bumps."""

    UNKNOWN_ID = Count.UNKNOWN_IDS
    WRONG_DIRECTION = Count.WRONG_DIRECTION
    LENGTH = Count.LENGTH_ERRORS
    CRC = Count.E2E_CRC_ERRORS
    DUPLICATE = Count.DUPLICATES
    STALE = Count.STALE
    DECODE = Count.DECODE_ERRORS
    RESYNC_HELD = Count.RESYNCS_HELD
    UNBOUND_IN_SESSION = Count.UNBOUND_IN_SESSION
    # Protocol 3, device to host: a frame that verified bound by its CRC
    # and whose DeviceAuthenticator failed, or never came (hal/device_tags.py).
    TAG = Count.DEVICE_TAG_FAILURES
    TAG_MISSING = Count.DEVICE_TAGS_MISSING
    # A DeviceAuthenticator when this host checks no device tags (no key).
    TAG_UNCHECKED = Count.DEVICE_TAGS_UNCHECKED
    # EmgSamples: the first frame of a batch given up (hal/emg_tags.py).
    EMG_BATCH = Count.EMG_BATCHES_DROPPED


@dataclass(frozen=True)
class Accepted:
    """A frame to use: new on its stream and intact."""

    message: Decoded
    lost: int = 0  # frames of its stream skipped before it
    resynced: bool = False  # read by the catch-up after an outage
    # The device's second session-less status in a row: it ended the session
    # with this id (the verifier has dropped it).
    ended_session: int | None = None


@dataclass(frozen=True)
class Dropped:
    """A frame not used, and why. Besides ``reason`` the link counts what
    the judging found on the way, as it always has: ``also`` (a repeat of the
    first session-end status is a duplicate too), ``lost`` and ``resynced``
    (a new reading, found by the catch-up or not, that then did not decode:
    its stream moved)."""

    reason: DropReason
    also: DropReason | None = None
    lost: int = 0
    resynced: bool = False


@dataclass(frozen=True)
class ReceiveView:
    """What the verifier holds, frozen: which session, and where each stream
    was last read (bound, while opening, and session-less)."""

    session_id: int | None
    opening_id: int | None
    closing: bool
    positions: tuple[tuple[int, int], ...]  # (frame id, freshness) of the session
    opening_positions: tuple[tuple[int, int], ...]
    sessionless_positions: tuple[tuple[int, int], ...]
    # (frame id, catch-up values) the session holds for a stream's next
    # frame to confirm (hal/e2e.py)
    held: tuple[tuple[int, tuple[int, ...]], ...] = ()

    def position(self, frame_id: int) -> int | None:
        """Where the session's stream of ``frame_id`` was last read."""
        return dict(self.positions).get(frame_id)

    def opening_position(self, frame_id: int) -> int | None:
        return dict(self.opening_positions).get(frame_id)

    def sessionless_position(self, frame_id: int) -> int | None:
        return dict(self.sessionless_positions).get(frame_id)


def _positions(freshness: Freshness | None, ids: tuple[int, ...]) -> tuple[tuple[int, int], ...]:
    if freshness is None:
        return ()
    return tuple((i, last) for i in ids if (last := freshness.last_rx(i)) is not None)


def _held(
    freshness: Freshness | None, ids: tuple[int, ...]
) -> tuple[tuple[int, tuple[int, ...]], ...]:
    if freshness is None:
        return ()
    return tuple((i, held) for i in ids if (held := freshness.held_rx(i)))


class LinkVerifier:
    """The receive state of one host link and the rule that moves it."""

    def __init__(
        self,
        catalog: Catalog,
        max_stream_rate_hz: float,
        now_ns: int,
        status_timeout_ns: int = STATUS_TIMEOUT_NS,
    ) -> None:
        self.catalog = catalog
        self._status_timeout_ns = status_timeout_ns
        self._max_stream_rate_hz = max_stream_rate_hz
        self._estop_id = catalog.frame_id("EmergencyStop")
        self._tag_id = catalog.frame_id("DeviceAuthenticator")
        # the streams a view shows: every frame the device sends
        self._device_ids = tuple(sorted(catalog.frame_id(n) for n in DEVICE_TO_HOST))
        self._session: Freshness | None = None
        self._opening: Freshness | None = None
        # The session keys: with one, a bound frame is read only with its
        # device tag (protocol 3); without (a v2 baseline, a bench's adopted
        # session), by its CRC alone, as before.
        self._key: SessionKey | None = None
        self._opening_key: SessionKey | None = None
        self._sessionless = Freshness()
        # session-less statuses with the host link down heard in this session
        self._evidence = Freshness()
        self._unbound_status = 0
        # when the session's last new bound status arrived (or it opened)
        self._bound_status_ns = now_ns
        # per device stream of this session: how fast it came (the catch-up's bound)
        self._pace: dict[int, StreamPace] = {}
        self._session_start_ns = now_ns
        self._closing = False
        self._tag_failed = False  # the last accept: a CRC verified, its tag did not

    # -------------------------------------------------------------- session
    @property
    def session_id(self) -> int | None:
        return self._session.session_id if self._session is not None else None

    def begin_opening(self, session_id: int, key: SessionKey | None = None) -> None:
        """The device's SessionOpen ack is sealed for the session it opens:
        check frames against it too while it is being opened (``key``: and
        its device tag under the session's key)."""
        self._opening = Freshness(session_id)
        self._opening_key = key

    def end_opening(self) -> None:
        self._opening = None
        self._opening_key = None

    def holds(self, frame_id: int) -> bool:
        """Whether a frame with this id waits for its device tag (hal/device_tags.py):
        a frame the device may bind, while a session with a key is open or opening."""
        if self._key is None and self._opening_key is None:
            return False
        if frame_id == self._tag_id:
            return True
        if not self.catalog.is_known(frame_id):
            return False
        name = self.catalog.name_of(frame_id)
        return (
            name in DEVICE_TO_HOST
            and name not in SESSIONLESS
            and name not in UNTAGGED_DEVICE_FRAMES
        )

    def open_session(
        self,
        session_id: int,
        now_ns: int,
        positions: Mapping[int, int] | None = None,
        key: SessionKey | None = None,
    ) -> None:
        """The session is open: bound frames are read for it from now on.
        ``positions``: frame id -> freshness of streams already heard (a
        session adopted from elsewhere; benches and tests). ``key``: the
        session key, which every bound frame's device tag must verify under."""
        opening = self._opening
        self._key = key
        self._opening_key = None
        # The frames read while opening (the SessionOpen ack) are the
        # session's first: keep their positions.
        if opening is not None and opening.session_id == session_id:
            self._session = opening
        else:
            self._session = Freshness(session_id)
        for frame_id, value in (positions or {}).items():
            self._session.accept(frame_id, value)
        self._opening = None
        self._unbound_status = 0
        self._evidence = Freshness()
        self._bound_status_ns = now_ns
        # Whatever the device sent session-less before is history.
        self._sessionless.forget_rx()
        self._pace, self._session_start_ns = {}, now_ns

    def set_closing(self, closing: bool) -> None:
        """We are closing the session: what follows the ack comes session-less."""
        self._closing = closing

    def end_session(self) -> None:
        """Ended by us: what follows comes session-less, as it should."""
        self._session = None
        self._key = None

    @property
    def session_key(self) -> SessionKey | None:
        """The key the open session's device frames verify under (None: none,
        or a host that checks no device tags)."""
        return self._key if self._session is not None else None

    def last_read(self, frame_id: int) -> int | None:
        """Where the open session's stream of ``frame_id`` was last read."""
        return self._session.last_rx(frame_id) if self._session is not None else None

    def view(self) -> ReceiveView:
        return ReceiveView(
            self.session_id,
            self._opening.session_id if self._opening is not None else None,
            self._closing,
            _positions(self._session, self._device_ids),
            _positions(self._opening, self._device_ids),
            _positions(self._sessionless, self._device_ids),
            _held(self._session, self._device_ids),
        )

    def stream_rate_hz(self, frame_id: int) -> float | None:
        """How fast the session's stream of ``frame_id`` came (None: not known)."""
        pace = self._pace.get(frame_id)
        return pace.frames_per_s() if pace is not None else None

    # -------------------------------------------------------------- receive
    def accept(
        self,
        frame_id: int,
        data: bytes,
        now_ns: int,
        tag: int | None = None,
        batch_freshness: int | None = None,
        batch_dropped: bool = False,
    ) -> Accepted | Dropped:
        """The frame as a message if it passes its end-to-end check and is
        new; otherwise why it was dropped. ``now_ns``: when it arrived (the
        link's monotonic clock). ``tag``: its DeviceAuthenticator's tag
        (hal/device_tags.py); with a session key a bound frame is read only
        at a freshness this tag verifies at, so a frame without one, or
        with a wrong one, moves no stream and no view of the device.
        ``batch_freshness``: an EmgSamples' freshness, which its batch's tag
        verified (hal/emg_tags.py); with a session key an EmgSamples is read
        only so (``batch_dropped``: the first frame of a batch given up)."""
        if (
            self.session_key is not None
            and self.catalog.is_known(frame_id)
            and self.catalog.name_of(frame_id) in BATCH_TAGGED_DEVICE_FRAMES
        ):
            return self._batched(frame_id, data, now_ns, batch_freshness, batch_dropped)
        verdict = self._accept(frame_id, data, now_ns, tag)
        if self._tag_failed and isinstance(verdict, Dropped) and verdict.reason is DropReason.CRC:
            return Dropped(DropReason.TAG if tag is not None else DropReason.TAG_MISSING)
        return verdict

    def _batched(
        self,
        frame_id: int,
        data: bytes,
        now_ns: int,
        freshness: int | None,
        dropped: bool,
    ) -> Accepted | Dropped:
        """An EmgSamples in a session with a key: read at the freshness its
        batch's tag verified at (the gate checked its CRC there), if that is
        new on the stream; never without one."""
        session = self._session
        if freshness is None or session is None or len(data) != 8:
            return Dropped(DropReason.TAG_MISSING, DropReason.EMG_BATCH if dropped else None)
        last = session.last_rx(frame_id)
        if last is not None and freshness <= last:
            verdict = Verdict.DUPLICATE if freshness == last else Verdict.STALE
            return Dropped(DropReason(verdict.value))
        session.accept(frame_id, freshness)
        self._pace_of(frame_id).heard(now_ns, freshness)
        lost = 0 if last is None else freshness - last - 1
        return self._judged(frame_id, data, Verdict.NEW, freshness, lost, True)

    def _authentic(
        self, candidate: Freshness, frame_id: int, data: bytes, tag: int | None
    ) -> Callable[[int], bool] | None:
        key = self._key if candidate is self._session else self._opening_key
        if key is None or self.catalog.name_of(frame_id) in UNTAGGED_DEVICE_FRAMES:
            return None

        def authentic(freshness: int) -> bool:
            if tag is not None and key.verify_device(frame_id, data, freshness, tag):
                return True
            self._tag_failed = True
            return False

        return authentic

    def _accept(
        self, frame_id: int, data: bytes, now_ns: int, tag: int | None
    ) -> Accepted | Dropped:
        now = now_ns
        self._tag_failed = False
        if not self.catalog.is_known(frame_id):
            return Dropped(DropReason.UNKNOWN_ID)
        name = self.catalog.name_of(frame_id)
        if name not in DEVICE_TO_HOST:
            return Dropped(DropReason.WRONG_DIRECTION)
        if len(data) != 8:
            return Dropped(DropReason.LENGTH)
        if frame_id == self._tag_id:
            return Dropped(DropReason.TAG_UNCHECKED)
        session = self._session
        bound = (
            [s for s in (session, self._opening) if s is not None]
            if name not in SESSIONLESS
            else []
        )
        pace = self._pace_of(frame_id) if session is not None and bound else None
        # A new reading must be at least as far on as the frames that arrived
        # and failed since the stream was last read (hal/stream_pace.py).
        min_new = pace.min_new(now, self._session_start_ns) if pace is not None else 0
        # A frame that verifies session-less too may only continue a bound
        # stream, never skip ahead on it (hal/e2e.py max_lost): the device's
        # session-less acks (another host's refused Connect, our e-stop's
        # session-less copy) verify bound 1 in 256.
        sessionless_ok = intact(frame_id, data)
        for candidate in bound:
            check = candidate.check(
                frame_id,
                data,
                min_ahead=min_new if candidate is session else 0,
                max_lost=0 if sessionless_ok else None,
                authentic=self._authentic(candidate, frame_id, data, tag),
            )
            if check.verdict is not None:
                if pace is not None and candidate is session and check.verdict is not Verdict.NEW:
                    pace.missed(data[1])
                return self._bound(frame_id, data, name, check, now)
        in_session = session is not None and not self._closing
        if name == "SessionChallenge" or in_session:
            # Judged by its CRC alone, its counter never: a challenge is
            # matched by our fresh nonce (a device that reset restarts its
            # counters, and must still be heard); in a session, reading a
            # session-less frame must not move the session-less state, or one
            # corrupt frame that passes the 8-bit check (1 in 256) puts the
            # host's window ahead of the device's genuine statuses.
            if sessionless_ok:
                return self._unbound(
                    frame_id, data, name, session if in_session else None, now, tag
                )
        else:
            check = self._sessionless.check(frame_id, data)
            if check.verdict is not None:
                return self._judged(
                    frame_id, data, check.verdict, check.freshness, check.lost, False
                )
        # Last, the catch-up after a one-way outage (each try costs
        # another 1-in-256 chance of a wrong frame passing).
        # A value found so is held until the stream's next frame confirms
        # it; the frame that found it is dropped (hal/e2e.py).
        if pace is not None:
            pace.missed(data[1])
        for candidate in bound:
            paced = pace is not None and candidate is session
            caught_up = candidate.check(
                frame_id,
                data,
                resync_epochs=(
                    TELEMETRY_RESYNC_EPOCHS if pace is None or pace.may_catch_up() else 0
                ),
                max_ahead=(pace.max_ahead(now, self._session_start_ns) if paced and pace else None),
                min_ahead=min_new if paced else 0,
                authentic=self._authentic(candidate, frame_id, data, tag),
            )
            if caught_up.verdict is not None:
                verdict = self._bound(frame_id, data, name, caught_up, now)
                if isinstance(verdict, Accepted):
                    return Accepted(verdict.message, verdict.lost, resynced=True)
                return Dropped(verdict.reason, verdict.also, verdict.lost, resynced=True)
            if caught_up.held:
                return Dropped(DropReason.RESYNC_HELD)
        return Dropped(DropReason.CRC)

    def _pace_of(self, frame_id: int) -> StreamPace:
        pace = self._pace.get(frame_id)
        if pace is None:
            pace = self._pace[frame_id] = StreamPace(self._max_stream_rate_hz)
        return pace

    def _unbound(
        self,
        frame_id: int,
        data: bytes,
        name: str,
        session: Freshness | None,
        now_ns: int,
        tag: int | None,
    ) -> Accepted | Dropped:
        """A session-less frame whose CRC verified, judged without its counter
        (``session``: the one the host held when the frame arrived; ``tag``:
        the DeviceAuthenticator that came with it)."""
        if session is None:  # a SessionChallenge before a session
            return self._judged(frame_id, data, Verdict.NEW, data[1], 0, False)
        try:
            msg = self.catalog.unpack(frame_id, data, data[1], False)
        except ValueError:
            return Dropped(DropReason.DECODE)
        also: DropReason | None = None
        if (
            name == "DeviceStatus"
            and not int(msg.signals["host_link_ok"])
            and self._credible_end(session, frame_id, data, now_ns, tag)
        ):
            # The device saying it ended the session (heartbeat timeout, a
            # reset): two in a row, the second newer than the first, with no
            # new bound status between, end it. Counted from this session's
            # first such status, so a device that reset and restarted its
            # counters at 0 is believed within two status periods of being
            # credible.
            check = self._evidence.check(frame_id, data)
            if check.verdict is Verdict.STALE:
                # Behind the first one heard: that one was forged, corrupt or
                # sent before a reset. Count again from this one, so two
                # genuine statuses in a row always end the session.
                self._evidence = Freshness()
                check = self._evidence.check(frame_id, data)
                self._unbound_status = 0
            if check.verdict is Verdict.NEW:
                self._unbound_status += 1
                if self._unbound_status >= SESSION_END_EVIDENCE:
                    ended = session.session_id
                    self._session = None
                    self._key = None
                    self._sessionless.accept(frame_id, check.freshness)
                    return Accepted(msg, ended_session=ended)
            elif check.verdict is not None:
                also = DropReason(check.verdict.value)
        elif name == "CommandAck" and int(msg.signals["acked_id"]) == self._estop_id:
            # The ack of an EmergencyStop copy sent session-less (the device
            # had ended our session): the stop must not look unanswered.
            return Accepted(msg)
        return Dropped(DropReason.UNBOUND_IN_SESSION, also)

    def _credible_end(
        self, session: Freshness, frame_id: int, data: bytes, now_ns: int, tag: int | None
    ) -> bool:
        """Whether a session-less host-link-down status may count towards the
        session's end. Without a session key (protocol 2, a bench's baseline)
        always, as before. With one, only with a tag that verifies under the
        key at a freshness just past the session's last bound status (the
        device tags its first statuses after the end so), or once no new
        bound status came for the status timeout: two forged statuses no
        longer end a session whose device still reports, and a device that
        reset (no key, no tag) is believed once its bound statuses stopped."""
        key = self._key
        if key is None or now_ns - self._bound_status_ns > self._status_timeout_ns:
            return True
        if tag is None:
            return False
        last = session.last_rx(frame_id)
        first = 0 if last is None else last + 1
        return any(
            key.verify_device(frame_id, data, first + k, tag) for k in range(SESSION_END_TAG_WINDOW)
        )

    def _bound(
        self, frame_id: int, data: bytes, name: str, check: Check, now_ns: int
    ) -> Accepted | Dropped:
        if check.verdict is Verdict.NEW:
            self._pace_of(frame_id).heard(now_ns, check.freshness)
            if name == "DeviceStatus":
                # Only a new status proves the session lives: a duplicate or
                # a replayed old one between the device's session-less
                # statuses must not hide the session's end.
                self._unbound_status = 0
                self._evidence = Freshness()
                self._bound_status_ns = now_ns
        return self._judged(frame_id, data, check.verdict, check.freshness, check.lost, True)

    def _judged(
        self,
        frame_id: int,
        data: bytes,
        verdict: Verdict | None,
        freshness: int,
        lost: int,
        bound: bool,
    ) -> Accepted | Dropped:
        if verdict is not Verdict.NEW:
            return Dropped(DropReason(verdict.value) if verdict is not None else DropReason.CRC)
        try:
            msg = self.catalog.unpack(frame_id, data, freshness, bound)
        except ValueError:
            return Dropped(DropReason.DECODE, lost=lost)
        return Accepted(msg, lost)
