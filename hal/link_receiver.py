"""The host link's receive path around the pure verifier: a bound device
frame is held until its DeviceAuthenticator (hal/device_tags.py), judged
(hal/link_verifier.py), counted under why it was dropped, or dispatched:
acks to the command or the Connect waiting for them, challenges to the
handshake, statuses to the device's liveness, telemetry to the listeners.

``run`` is the receiver thread; a single-threaded simulated-time driver
hands frames to ``receive`` itself. Whatever the transport or a listener
raises, the receiver lives on: losing it would look like a dead device."""

from __future__ import annotations

import logging
import threading

from hal.catalog import Decoded
from hal.counters import Count, LinkCounters
from hal.device_liveness import DeviceLiveness
from hal.device_tags import Release
from hal.errors import DeviceFrameNotAuthentic
from hal.guard_log import GuardLog
from hal.latency_trace import mark
from hal.link_clock import NsClock
from hal.link_commands import CommandPipeline
from hal.link_handshake import Handshake
from hal.link_listeners import LinkListeners
from hal.link_session import LinkSession
from hal.link_verifier import Dropped, DropReason
from hal.transport import FrameTransport

# Frames handled per pass of the receive loop before it looks at its stop
# flag again (a device-side flood cannot keep it from closing).
RX_FRAMES_PER_PASS = 64


class LinkReceiver:
    def __init__(
        self,
        transport: FrameTransport,
        clock: NsClock,
        session: LinkSession,
        handshake: Handshake,
        commands: CommandPipeline,
        liveness: DeviceLiveness,
        listeners: LinkListeners,
        counters: LinkCounters,
        log: logging.Logger,
    ) -> None:
        """``log``: the link's logger (hal.host_link's: what log configs filter on)."""
        self._log = log
        # A port that fails to read (unplugged, closed under it): counted
        # and logged, rate-limited; the receiver waits and tries again.
        self._rx_guard = GuardLog(log, "host link: reading the transport")
        self._transport = transport
        self._clock = clock
        self._session = session
        self._handshake = handshake
        self._commands = commands
        self._liveness = liveness
        self._listeners = listeners
        self._counters = counters
        # Device frames whose tag failed or never came: logged, rate-limited
        # (a forger's flood must not flood the log).
        self._tag_guard = GuardLog(log, "device frame authentication")

    def receive(self, frame_id: int, data: bytes, now_ns: int | None = None) -> Decoded | None:
        """One frame from the device: the message used, of this frame or of
        the one its tag released. ``now_ns``: when it arrived (the link's
        clock unless given)."""
        mark("h_rx", frame_id)
        now = self._clock() if now_ns is None else now_ns
        offered = self._session.offer(frame_id, data, now)
        for name in offered.counts:
            self._counters.bump(name)
        used: Decoded | None = None
        for release in offered.releases:
            used = self._judge(release)
        return used

    def release_held(self, now_ns: int | None = None) -> None:
        """Judge the device frames whose tag did not come in time."""
        now = self._clock() if now_ns is None else now_ns
        for release in self._session.expire(now):
            self._judge(release)

    def _judge(self, release: Release) -> Decoded | None:
        judged = self._session.judge(release)
        verdict = judged.verdict
        if isinstance(verdict, Dropped):
            self._count_drop(release.frame_id, verdict)
            return None
        if judged.ended_session:
            self._counters.bump(Count.SESSIONS_LOST)
            self._listeners.tell_session(False)
        if verdict.resynced:
            self._counters.bump(Count.RESYNCS)
        if verdict.lost:
            self._counters.bump(Count.LOST_FRAMES, verdict.lost)
        self._counters.bump(Count.FRAMES_RX)
        mark("h_accepted", release.frame_id)
        self._dispatch(verdict.message, release.arrived_ns)
        return verdict.message

    def _count_drop(self, frame_id: int, dropped: Dropped) -> None:
        if dropped.resynced:
            self._counters.bump(Count.RESYNCS)
        if dropped.lost:
            self._counters.bump(Count.LOST_FRAMES, dropped.lost)
        if dropped.also is not None:
            self._counters.bump(dropped.also.value)
        self._counters.bump(dropped.reason.value)
        if dropped.reason in (DropReason.TAG, DropReason.TAG_MISSING):
            try:
                raise DeviceFrameNotAuthentic(
                    f"device frame 0x{frame_id:03X}: "
                    + ("tag does not verify" if dropped.reason is DropReason.TAG else "no tag")
                )
            except DeviceFrameNotAuthentic:
                self._tag_guard.failed()
            return
        self._log.debug("host link: frame 0x%03X dropped (%s)", frame_id, dropped.reason.name)

    def _dispatch(self, msg: Decoded, now: int) -> None:
        if msg.name == "CommandAck":
            self._counters.bump(Count.ACKS_RX)
            if not self._handshake.on_ack(msg):
                self._commands.on_ack(msg)
            return
        if msg.name == "SessionChallenge":
            self._handshake.on_challenge(msg)
            return
        if msg.name == "DeviceStatus":
            self._liveness.on_status(msg, now)
        self._listeners.tell_telemetry(msg, now)

    def run(self, stop: threading.Event) -> None:
        """The receiver thread, until ``stop``."""
        while not stop.is_set():
            try:
                frame = self._transport.recv(0.02)
            except OSError:
                self._counters.bump(Count.RX_ERRORS)
                self._rx_guard.failed()
                stop.wait(0.05)
                continue
            except Exception:
                # Whatever a transport raises, the receiver lives on.
                self._counters.bump(Count.RX_ERRORS)
                self._log.exception("host link: the transport's receive raised")
                continue
            if frame is None:
                # The line is idle: a frame whose tag never came is judged now.
                self._listeners.guarded(self.release_held)
                continue
            # At most RX_FRAMES_PER_PASS before looking at stop again: a flood
            # from the device side must not keep the receiver from closing.
            handled = 0
            while frame is not None and handled < RX_FRAMES_PER_PASS:
                self._listeners.guarded(lambda frame=frame: self.receive(*frame))  # type: ignore[misc]
                handled += 1
                try:
                    frame = self._transport.recv(0.0)
                except Exception:
                    self._counters.bump(Count.RX_ERRORS)
                    self._log.exception("host link: the transport's receive raised")
                    frame = None
            if frame is not None:
                self._listeners.guarded(lambda frame=frame: self.receive(*frame))  # type: ignore[misc]
