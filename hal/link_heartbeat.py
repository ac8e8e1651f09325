"""The host heartbeat: one HostHeartbeat bound to the session (and its
Authenticator) each period, withheld while the owner does not prove it is
alive, and the device's liveness checked on the same step.

A step, ``due(now)`` / ``tick(now)``, that the heartbeat thread (``run``)
calls each period, or a single-threaded simulated-time driver instead."""

from __future__ import annotations

import threading
from collections import deque

from hal.auth import STREAM_HEARTBEATS
from hal.catalog import Catalog
from hal.counters import Count, LinkCounters
from hal.device_liveness import DeviceLiveness
from hal.link_clock import NsClock
from hal.link_sender import FrameSender, authenticator
from hal.link_session import LinkSession


class Heartbeat:
    def __init__(
        self,
        catalog: Catalog,
        period_s: float,
        clock: NsClock,
        session: LinkSession,
        sender: FrameSender,
        counters: LinkCounters,
        liveness: DeviceLiveness,
    ) -> None:
        self._catalog = catalog
        self._period_ns = int(period_s * 1e9)
        self._clock = clock
        self._session = session
        self._sender = sender
        self._counters = counters
        self._liveness = liveness
        self._paused = threading.Event()
        self._liveness_ns: int | None = None
        self._proof_ns = clock()
        self._last_sent_ns: int | None = None
        self._next_beat_ns: int | None = None  # None: the first tick beats at once
        self.intervals_ns: deque[int] = deque(maxlen=20_000)

    # ------------------------------------------------------------ liveness
    def require_liveness(self, max_age_s: float | None) -> None:
        """From now on a heartbeat goes out only if ``prove_alive`` was called
        within ``max_age_s`` (None: always)."""
        self._proof_ns = self._clock()
        self._liveness_ns = None if max_age_s is None else int(max_age_s * 1e9)

    def prove_alive(self) -> None:
        self._proof_ns = self._clock()

    def pause(self) -> None:
        self._paused.set()

    def resume(self) -> None:
        self._paused.clear()

    def summary(self) -> dict[str, float]:
        """Intervals between heartbeats sent (the sender's jitter, not the link's losses)."""
        ordered = sorted(self.intervals_ns) or [0]
        return {
            "heartbeats": len(ordered),
            "heartbeat_p99_ms": ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))] / 1e6,
            "heartbeat_max_ms": ordered[-1] / 1e6,
        }

    # ---------------------------------------------------------------- step
    def send(self, now_ns: int | None = None) -> None:
        """One heartbeat bound to the session (none without a session: the
        device would not count it)."""
        session = self._session.tx
        if session is None:
            return
        now = self._clock() if now_ns is None else now_ns
        frame_id, packed = self._catalog.pack(
            "HostHeartbeat", {"host_time_ms": (now // 1_000_000) & 0xFFFFFFFF}
        )
        sealed = self._session.seal_heartbeat(session, frame_id, packed)
        frames = [(frame_id, sealed.data)]
        if sealed.key is not None:
            frames.append(
                authenticator(
                    self._catalog,
                    frame_id,
                    sealed.data,
                    STREAM_HEARTBEATS,
                    sealed.freshness,
                    sealed.key,
                )
            )
        self._sender.send_all(frames)
        if self._last_sent_ns is not None:
            self.intervals_ns.append(now - self._last_sent_ns)
        self._last_sent_ns = now

    def due(self, now_ns: int) -> bool:
        return self._next_beat_ns is None or now_ns >= self._next_beat_ns

    def next_ns(self, now_ns: int) -> int:
        nxt = self._next_beat_ns
        return now_ns if nxt is None else max(nxt, now_ns)

    def tick(self, now_ns: int) -> None:
        """One period's step: the heartbeat (withheld while the owner does
        not prove it is alive, none while paused), then the device's liveness."""
        now = now_ns
        if self._next_beat_ns is None:
            self._next_beat_ns = now
        liveness = self._liveness_ns
        stalled = liveness is not None and now - self._proof_ns > liveness
        if stalled:
            self._counters.bump(Count.HEARTBEATS_WITHHELD)
            self._last_sent_ns = None  # a withheld beat is not jitter
        elif not self._paused.is_set():
            self.send(now)
        self._liveness.check(now)
        self._next_beat_ns += self._period_ns
        if self._next_beat_ns < now:  # we fell behind (suspended): do not burst
            self._next_beat_ns = now + self._period_ns

    def run(self, stop: threading.Event) -> None:
        """The heartbeat thread: a tick each period until ``stop``."""
        self._next_beat_ns = None
        while not stop.is_set():
            self.tick(self._clock())
            assert self._next_beat_ns is not None
            stop.wait(max(self._next_beat_ns - self._clock(), 0) / 1e9)
