"""The peer's receive path: every device frame verified and judged, then kept
(docs/protocol.md: the receiver rule, the catch-up after an outage with its
held values and our host's pace bound, "Which reading wins", Sessions 7a).

It reads the session (session.py) under the peer's one condition, and ends
it when the page's host would: two session-less DeviceStatus in a row with
host_link_ok 0.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from tests.doc_peer.catalog import BY_ID, unpack_signals
from tests.doc_peer.e2e import Judgement, StreamReceiver, Verdict, verifies
from tests.doc_peer.pace import StreamPace, distance_past
from tests.doc_peer.session import PeerSession

# The page: "our host waits for two in a row" session-less DeviceStatus with host_link_ok 0.
SESSION_END_STATUSES = 2
ESTOP_ID = 0x010


@dataclass(frozen=True)
class Received:
    """One device frame that verified and was judged new.

    `used` False: a session-less frame that arrived during the peer's session
    and verified by its CRC alone (page, Sessions 7a: never judged by the
    table), but which the page's host does not use there ("Which reading
    wins": only a DeviceStatus with host_link_ok 0; Sessions 8: a CommandAck
    of an EmergencyStop). The peer keeps it for observation only (what a
    second host on the line would get); nothing of its own acts on it.
    """

    name: str
    frame_id: int
    signals: Mapping[str, int]
    bound: bool
    freshness: int
    t_host_s: float
    message: bytes
    used: bool = True


@dataclass
class Counters:
    crc_failures: int = 0
    duplicates: int = 0
    stale: int = 0
    lost: int = 0
    unknown_ids: int = 0
    retries: int = 0
    # Catch-up values found and held (their frames dropped, see e2e.py).
    held: int = 0
    # Readings that verified but that the pace bound refused (see pace.py).
    paced_out: int = 0
    # Session-less frames that verified for the session too but did not
    # continue its bound stream: read session-less ("Which reading wins").
    ambiguous: int = 0
    # Session-less streams restarted by two stale frames in a row (Sessions 7a).
    restarts: int = 0
    # Ambiguous commands re-sealed under the next freshness ("Which reading wins").
    reseals: int = 0


def _continues(rx: StreamReceiver, judgement: Judgement) -> bool:
    """Does a bound reading continue its stream: delta 1, or freshness 0 for its first frame?"""
    if judgement.verdict is not Verdict.NEW:
        return False
    if rx.last is None:
        return judgement.freshness == 0
    return judgement.freshness == rx.last + 1


class Inbox:
    """Judges each device frame and keeps the new ones, in order, in `frames`.

    `cond` is the peer's condition: every call here is made holding it
    except `accept`, which takes it; waiters on it are woken per frame kept.
    """

    def __init__(
        self, cond: threading.Condition, session: PeerSession, clock_ns: Callable[[], int]
    ) -> None:
        self._cond = cond
        self._session = session
        self._clock_ns = clock_ns
        self.counters = Counters()
        self.frames: list[Received] = []
        self.last_status_s: float | None = None
        self.session_ended_s: float | None = None
        self._bound_rx: dict[int, StreamReceiver] = {}
        self._pace: dict[int, StreamPace] = {}
        self._sessionless_rx: dict[int, StreamReceiver] = {}
        # Per session-less stream: the counter byte of a stale frame that the
        # stream's next judged frame may confirm as a restart (Sessions 7a).
        self._sessionless_stale: dict[int, int] = {}
        self._link_down_statuses = 0
        # The counter byte of the first end status counted (Sessions 7a).
        self._link_down_first: int | None = None

    def begin_session(self, session_id: int) -> None:
        """The peer holds `session_id` from now on (SessionOpen sent, not acked yet)."""
        self._session.begin(session_id, self._clock_ns())
        self._reset()
        self.session_ended_s = None

    def end_session(self) -> None:
        self._session.clear()
        self._reset()

    def _reset(self) -> None:
        """Forget every stream's judgement: a session began or ended."""
        self._bound_rx = {}
        self._pace = {}
        self._sessionless_rx = {}
        self._sessionless_stale = {}
        self._link_down_statuses = 0
        self._link_down_first = None

    def accept(self, frame_id: int, message: bytes) -> None:
        catalog = BY_ID.get(frame_id)
        if catalog is None or catalog.host_to_device or len(message) != 8:
            self.counters.unknown_ids += 1
            return
        now = time.monotonic()
        now_ns = self._clock_ns()
        name = catalog.name
        low = message[1]
        with self._cond:
            session_id = self._session.id
            sessionless = verifies(frame_id, message, None, 0)
            if session_id is None:
                self._accept_sessionless(name, frame_id, message, sessionless, now)
                return
            # Page, "Which reading wins": first the session (the rebuilt
            # value), then session-less, then the catch-up; the first that
            # verifies is the reading. A session-less frame that verifies for
            # the session too is taken as bound only if it continues its bound
            # stream (see _continues); otherwise it is read session-less and
            # the bound stream does not move.
            rx = self._bound_rx.setdefault(frame_id, StreamReceiver(bound=True))
            pace = self._pace.setdefault(frame_id, StreamPace(read_ns=self._session.start_ns))

            def check(freshness: int) -> bool:
                return verifies(frame_id, message, session_id, freshness)

            def admits(freshness: int) -> bool:
                return pace.admits(distance_past(rx.last, freshness), now_ns, catch_up=False)

            def admits_catch_up(freshness: int) -> bool:
                return pace.admits(distance_past(rx.last, freshness), now_ns, catch_up=True)

            judgement = rx.peek(low, check)
            refused = False
            if judgement.verdict is Verdict.NEW:
                assert judgement.freshness is not None
                if not admits(judgement.freshness):
                    refused = True
                    judgement = Judgement(Verdict.FAILED, None)
            if (
                judgement.verdict is not Verdict.FAILED
                and sessionless
                and not _continues(rx, judgement)
            ):
                self.counters.ambiguous += 1
                judgement = Judgement(Verdict.FAILED, None)
            if judgement.verdict is not Verdict.FAILED:
                self._settle_bound(rx, pace, judgement, name, frame_id, message, now, now_ns)
                return
            if sessionless:
                # Read session-less: not a frame of the bound stream, so
                # neither a reading nor a counted arrival of it.
                if self._session.confirmed:
                    self._accept_sessionless_in_session(name, frame_id, message, now)
                else:  # SessionOpen not acked yet: still before the session
                    self._accept_sessionless(name, frame_id, message, True, now)
                return
            # The catch-up, tried last: a held value confirmed by this frame,
            # else a new value to hold (see e2e.StreamReceiver); none at all
            # for a never-read stream whose frames keep failing (pace.py).
            if pace.may_catch_up(rx.last is None, now_ns):
                judgement = rx.peek_confirmation(low, check, admits)
                if judgement.verdict is Verdict.FAILED:
                    judgement = rx.peek_after_outage(low, check, admits_catch_up)
            if judgement.verdict is Verdict.HELD:
                rx.accept(judgement)  # held, not used: this frame is dropped
                pace.arrived(low)  # ... and did not move the stream
                self.counters.held += 1
                return
            if judgement.verdict is Verdict.NEW:
                self._settle_bound(rx, pace, judgement, name, frame_id, message, now, now_ns)
                return
            pace.arrived(low)
            if refused:
                self.counters.paced_out += 1
            else:
                self.counters.crc_failures += 1

    def _settle_bound(
        self,
        rx: StreamReceiver,
        pace: StreamPace,
        judgement: Judgement,
        name: str,
        frame_id: int,
        message: bytes,
        now: float,
        now_ns: int,
    ) -> None:
        """Commit, count and deliver a bound reading (NEW, DUPLICATE or STALE)."""
        assert judgement.freshness is not None
        rx.accept(judgement)
        self._count(judgement.verdict, judgement.lost)
        if judgement.verdict is Verdict.NEW:
            pace.read(judgement.freshness, now_ns)
            self._deliver(name, frame_id, message, True, judgement.freshness, now)
        else:  # verified stale or duplicate: it arrived and did not move the stream
            pace.arrived(message[1])

    def _accept_sessionless(
        self, name: str, frame_id: int, message: bytes, verified: bool, now: float
    ) -> None:
        """A frame before a session: session-less, judged by the table (page, Sessions 7a).

        Except a SessionChallenge and a Connect's refusal, which are matched
        by what they answer (HostPeer.request_challenge), never by their
        counter; and two stale frames of a stream in a row, the second after
        the first, restart that stream there (a device that reset restarts at 0).
        """
        if not verified:
            self.counters.crc_failures += 1
            return
        signals = unpack_signals(BY_ID[frame_id], message)
        if name == "SessionChallenge" or (name == "CommandAck" and signals["acked_id"] == 0x0F0):
            # Its counter is neither judged nor moves the stream's `last`.
            self._deliver(name, frame_id, message, False, message[1], now)
            return
        low = message[1]
        rx = self._sessionless_rx.setdefault(frame_id, StreamReceiver(bound=False))
        judgement = rx.peek(low, lambda _f: True)
        if judgement.verdict is Verdict.STALE:
            first = self._sessionless_stale.get(frame_id)
            if first is not None and 1 <= (low - first) % 256 <= 127:
                # The second stale frame in a row, after the first: the stream
                # restarts there, with this frame as its first.
                del self._sessionless_stale[frame_id]
                rx.last, rx.held = low, []
                self.counters.restarts += 1
                self._deliver(name, frame_id, message, False, low, now)
                return
            self._sessionless_stale[frame_id] = low
        else:
            self._sessionless_stale.pop(frame_id, None)
        rx.accept(judgement)
        assert judgement.freshness is not None
        self._count(judgement.verdict, judgement.lost)
        if judgement.verdict is Verdict.NEW:
            self._deliver(name, frame_id, message, False, judgement.freshness, now)

    def _accept_sessionless_in_session(
        self, name: str, frame_id: int, message: bytes, now: float
    ) -> None:
        """A session-less frame during the session: its CRC alone, the counters never move.

        Used only as the page says: a DeviceStatus with host_link_ok 0 ("Which
        reading wins", Sessions 7 and 7a) and a CommandAck of an EmergencyStop
        (Sessions 8); every other one is kept unused (see Received.used).
        """
        signals = unpack_signals(BY_ID[frame_id], message)
        used = (name == "DeviceStatus" and signals["host_link_ok"] == 0) or (
            name == "CommandAck" and signals["acked_id"] == ESTOP_ID
        )
        self._deliver(name, frame_id, message, False, message[1], now, used=used)

    def _count(self, verdict: Verdict, lost: int) -> None:
        if verdict is Verdict.DUPLICATE:
            self.counters.duplicates += 1
        elif verdict is Verdict.STALE:
            self.counters.stale += 1
        self.counters.lost += lost

    def _deliver(
        self,
        name: str,
        frame_id: int,
        message: bytes,
        bound: bool,
        freshness: int,
        now: float,
        *,
        used: bool = True,
    ) -> None:
        signals = unpack_signals(BY_ID[frame_id], message)
        self.frames.append(Received(name, frame_id, signals, bound, freshness, now, message, used))
        if used and name == "DeviceStatus":
            self.last_status_s = now
            if self._session.confirmed:
                # Sessions 7a: counted from this session's first session-less
                # host_link_ok 0 status; only a new bound status sets it back;
                # one stale against the first counted starts the count again
                # from it (a forged or corrupt first one cannot hide the end).
                if bound:
                    self._link_down_statuses = 0
                    self._link_down_first = None
                elif signals["host_link_ok"] == 0:
                    first = self._link_down_first
                    if first is None or (message[1] - first) % 256 >= 128:
                        self._link_down_first = message[1]
                        self._link_down_statuses = 1
                    else:
                        self._link_down_statuses += 1
                    if self._link_down_statuses >= SESSION_END_STATUSES:
                        self.end_session()
                        self.session_ended_s = now
        self._cond.notify_all()
