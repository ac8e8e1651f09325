"""The host end of a protocol-3 link session: the challenge handshake, commands
bound to the session with a bounded wait for the ack and bounded retries, the
host heartbeat, device-loss detection from the device's periodic status, and
dispatch of telemetry.

Session: ``connect`` sends Connect (session-less), takes the device's
single-use challenge and opens the session with SessionOpen sealed for it;
from then on every command and heartbeat is bound to the session
(``hal.e2e``) and followed by its Authenticator, the AES-CMAC tag under the
session key derived from the pairing key (``hal.auth``). A device that
ends the session (our heartbeat timed out, it reset) says so by sending its
status session-less: ``session_lost`` is set and the listeners are told; a
new ``connect`` opens a new session.

Shape: ``HostLink`` is a facade over parts with one job each, wired here:

- ``hal.link_session``: the session's state (the verifier's receive side, the
  tag hold, the counters this end seals with), read and swapped under one lock;
- ``hal.link_handshake``: Connect, the challenge, SessionOpen;
- ``hal.link_commands``: the command pipeline (seal, tag, retries, re-seal,
  the commands waiting for acks), one exchange at a time;
- ``hal.link_receiver``: the receive path around the pure verifier
  (``hal.link_verifier``) and the dispatch of what it accepts;
- ``hal.link_heartbeat`` and ``hal.device_liveness``: the heartbeat and the
  device's liveness, one step;
- ``hal.link_listeners``: who is told, each call guarded;
- ``hal.link_sender``: the send that survives a lost port, the Authenticator.

Time: everything the link times (ack waits, the heartbeat period, the
device's liveness, the stamps it records) is read from ``clock`` (monotonic
ns; ``time.monotonic_ns`` unless injected). The heartbeat is a step,
``heartbeat_due(now)`` / ``tick(now)``, that the heartbeat thread calls, or a
single-threaded simulated-time driver instead (``start(heartbeat_thread=False)``),
which also hands it the frames itself (``receiver_thread=False``, ``receive``).
On a driven clock (``hal.link_clock.DrivenClock``) a wait for an ack makes
the clock's time pass instead of blocking.

Threads: one receiver, one heartbeat. Neither does any CPU-heavy work, so they
coexist with a real-time loop in the same process (the GIL cost the blueprint
measures comes from CPU-bound threads). A listener that raises is counted
(``listener_errors``) and never stops the receiver."""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping

from hal.auth import SessionKey, check_key
from hal.catalog import Decoded, load_catalog
from hal.counters import Count
from hal.device_liveness import DeviceLiveness
from hal.e2e import Freshness
from hal.entropy import SYSTEM_ENTROPY, Entropy
from hal.errors import CommandRejected, CommandTimeout
from hal.link_clock import NsClock
from hal.link_commands import CommandPipeline
from hal.link_handshake import Handshake
from hal.link_heartbeat import Heartbeat
from hal.link_listeners import (
    CommandListener,
    CommandRecord,
    LinkListener,
    LinkListeners,
    Listener,
    SessionListener,
)
from hal.link_parts import LinkParts
from hal.link_receiver import LinkReceiver
from hal.link_sender import FrameSender, authenticator
from hal.link_session import LinkSession
from hal.link_timing import LinkTiming
from hal.link_verifier import ReceiveView
from hal.transport import FrameTransport

log = logging.getLogger(__name__)

__all__ = [
    "CommandListener",
    "CommandRecord",
    "HostLink",
    "LinkListener",
    "LinkTiming",
    "Listener",
    "SessionListener",
]


class HostLink:
    """One host session with one device over one transport (protocol v2).

    ``connect`` opens a session on the device's challenge; ``command`` sends
    one command bound to the session (E2E data ID, implicit 32-bit freshness)
    and waits for its ack, retrying on timeout, raising ``CommandRejected`` on
    a NACK and ``CommandTimeout`` when no ack comes; ``emergency_stop`` never
    queues behind a command in progress. A receiver thread checks every frame (CRC,
    session, freshness) before any listener sees it, counts what it drops in
    ``counters``, and tracks the device's liveness from its status; a
    heartbeat thread keeps the session alive only while the owner proves it
    is alive (``require_liveness`` / ``prove_alive``)."""

    def __init__(
        self,
        transport: FrameTransport,
        timing: LinkTiming | None = None,
        clock: NsClock = time.monotonic_ns,
        pairing_key: bytes | None = None,
        send_tags: bool = True,
        check_device_tags: bool = True,
        entropy: Entropy = SYSTEM_ENTROPY,
    ) -> None:
        """``pairing_key``: the key this host shares with the device (None:
        not paired, ``connect`` raises NotPaired). ``send_tags`` False: no
        Authenticator after commands and heartbeats (bench/auth_cost.py's
        baseline, against ``fes device --accept-untagged``; SessionOpen
        keeps its tag). ``check_device_tags``: read a bound device frame only
        with its DeviceAuthenticator (hal/device_tags.py): on by default in
        every protocol 3 session (one with a key); False only for a bench's
        baseline that reads device frames by their CRC, as protocol 2 did.
        ``entropy``: where the session nonces come from (hal/entropy.py; a
        simulated-time test passes a seeded one)."""
        self.transport = transport
        self.send_tags = send_tags
        self.check_device_tags = check_device_tags
        self.pairing_key = check_key(pairing_key) if pairing_key is not None else None
        self.catalog = load_catalog()
        self.counters = transport.counters
        self.timing = timing or LinkTiming()
        self._clock = clock
        self._session = LinkSession(
            self.catalog,
            self.timing.max_stream_rate_hz,
            clock,
            send_tags=send_tags,
            check_tags=send_tags and check_device_tags,
            status_timeout_ns=int(self.timing.device_timeout_s * 1e9),
        )
        self._listeners = LinkListeners(self.counters, clock, log)
        sender = FrameSender(transport, self.counters)
        parts = LinkParts(
            self.catalog, self.timing, clock, self._session, sender, self.counters, self._listeners
        )
        self._commands = CommandPipeline(parts)
        self._handshake = Handshake(parts, self._commands, entropy)
        self._liveness = DeviceLiveness(
            self.timing.device_timeout_s, clock, self.counters, self._listeners
        )
        self._heartbeat = Heartbeat(
            self.catalog,
            self.timing.heartbeat_period_s,
            clock,
            self._session,
            sender,
            self.counters,
            self._liveness,
        )
        self._receiver = LinkReceiver(
            transport,
            clock,
            self._session,
            self._handshake,
            self._commands,
            self._liveness,
            self._listeners,
            self.counters,
            log,
        )
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.heartbeat_intervals_ns: deque[int] = self._heartbeat.intervals_ns
        self.lost_events: list[int] = self._liveness.lost_events

    # ----------------------------------------------------------------- life
    def start(
        self, connect: bool = True, heartbeat_thread: bool = True, receiver_thread: bool = True
    ) -> HostLink:
        """Start the receiver and (``heartbeat_thread``) the heartbeat thread;
        without it the owner calls ``tick`` when ``heartbeat_due``, and
        without the receiver it hands each frame to ``receive``."""
        loops = []
        if receiver_thread:
            loops.append((self._receiver.run, "link-rx"))
        if heartbeat_thread:
            loops.append((self._heartbeat.run, "link-hb"))
        for target, name in loops:
            thread = threading.Thread(target=target, args=(self._stop,), name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        if connect:
            self.connect()
        return self

    def connect(self) -> Decoded:
        """Open a session: hello, the device's challenge, SessionOpen bound to
        it. Raises NotPaired, CommandRejected (e.g. NOT_OWNER: another host's
        session is live; BAD_VALUE/protocol_version: the device speaks another
        version) or CommandTimeout."""
        return self._handshake.connect(self.pairing_key, self.transport.description)

    def adopt_session(
        self,
        session_id: int,
        started_ns: int | None = None,
        positions: Mapping[int, int] | None = None,
        key: SessionKey | None = None,
    ) -> None:
        """Bench and test hook: take a session opened by other means (a test
        that drove the handshake itself, a replayed capture) as this link's,
        as ``connect`` does once the device acked SessionOpen. ``started_ns``:
        when it opened (the link's clock; the catch-up's bound counts from
        it); ``positions``: frame id -> the freshness each device stream was
        last heard at. No listener is told. ``key``: the session key (the
        bench's tagged commands)."""
        self._session.open(Freshness(session_id), started_ns, positions, key)

    def close(self) -> None:
        """End the session (the device then needs no heartbeat timeout to
        free itself for the next host) and the link."""
        if self._session.tx is not None and self.device_alive:
            self._session.set_closing(True)  # what follows the ack comes session-less
            try:
                self.command("CloseSession", {"reason": 0})
            except (CommandRejected, CommandTimeout):
                self.counters.bump(Count.CLOSE_ERRORS)
            # Ended by us: what follows comes session-less, as it should.
            self._session.end()
        self.abandon()

    def close_session(self) -> None:
        """End the session and keep listening (a host that hands a standing
        patient over to the device's fallback)."""
        if self._session.tx is None:
            return
        self._session.set_closing(True)
        try:
            self.command("CloseSession", {"reason": 1})
        finally:
            self._session.end(lost=True, closing_done=True)

    def abandon(self) -> None:
        """Stop and close without telling the device: what a host that dies
        does (bench and test hook; the device must notice on its own)."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=1.0)
        self.transport.close()

    # ---------------------------------------------------------------- state
    @property
    def clock(self) -> NsClock:
        """The clock everything on this link is timed on (monotonic ns)."""
        return self._clock

    @property
    def has_session(self) -> bool:
        return self._session.tx is not None

    @property
    def session_id(self) -> int | None:
        return self._session.session_id

    @property
    def session_lost(self) -> bool:
        """The device ended our session (or we handed it over): until the next ``connect``."""
        return self._session.session_lost

    @property
    def session_ended_ns(self) -> int | None:
        """When the device last ended our session (monotonic ns; None: never)."""
        return self._session.session_ended_ns

    @property
    def next_command_freshness(self) -> int:
        """The freshness the next command will carry (benches and tests that
        replay frames need it)."""
        return self._session.next_command_freshness

    @property
    def device_alive(self) -> bool:
        return self._liveness.device_alive

    @property
    def last_status(self) -> Decoded | None:
        return self._liveness.last_status

    def wait_alive(self, timeout_s: float) -> bool:
        return self._liveness.wait_alive(timeout_s)

    def receive_view(self) -> ReceiveView:
        """The receive state, frozen: the session and where each stream was
        last read (benches and tests)."""
        return self._session.view()

    def stream_rate_hz(self, frame_id: int) -> float | None:
        """How fast the session's stream of ``frame_id`` arrived (None: not known)."""
        return self._session.stream_rate_hz(frame_id)

    # ------------------------------------------------------------ listeners
    def subscribe(self, listener: Listener) -> Callable[[], None]:
        return self._listeners.subscribe(listener)

    def on_link_change(self, listener: LinkListener) -> None:
        self._listeners.on_link_change(listener)

    def on_session_change(self, listener: SessionListener) -> None:
        """Told True when a session opens, False when the device ended it."""
        self._listeners.on_session_change(listener)

    def on_command(self, listener: CommandListener) -> None:
        """Told of every command's outcome (ack, NACK or timeout), after it."""
        self._listeners.on_command(listener)

    # ------------------------------------------------------------- commands
    def command(
        self, name: str, signals: Mapping[str, float | int], strict: bool = True
    ) -> Decoded:
        """Send one command and wait for its ack. Raises CommandRejected on a
        NACK (nothing changed on the device) or CommandTimeout after the last
        retry (the device's state is then unknown). ``strict`` False lets a
        value outside its catalog range through (bench and test use only)."""
        return self._commands.command(name, signals, strict)

    def emergency_stop(self, source: int) -> Decoded:
        """Does not queue behind a command in progress: the device acts on an
        intact EmergencyStop whatever its counter, from anyone. In a session
        the copies alternate bound and session-less (hal/link_commands.py)."""
        return self._commands.emergency_stop(source)

    def authenticator(
        self, frame_id: int, data: bytes, stream: int, freshness: int, key: SessionKey
    ) -> tuple[int, bytes]:
        """The Authenticator frame for one bound frame: its id, its counter
        byte and the tag over it at its full freshness (hal/auth.py)."""
        return authenticator(self.catalog, frame_id, data, stream, freshness, key)

    # ------------------------------------------------------------- heartbeat
    def require_liveness(self, max_age_s: float | None) -> None:
        """From now on a heartbeat goes out only if ``prove_alive`` was called
        within ``max_age_s`` (None: always, for tools without a loop): the
        heartbeat says the host's control loop runs, not just this thread."""
        self._heartbeat.require_liveness(max_age_s)

    def prove_alive(self) -> None:
        self._heartbeat.prove_alive()

    def heartbeat_summary(self) -> dict[str, float]:
        """Intervals between heartbeats sent (the sender's jitter, not the link's losses)."""
        return self._heartbeat.summary()

    def pause_heartbeat(self) -> None:
        """Bench/test hook: behave like a hung host (stop heartbeats, keep listening)."""
        self._heartbeat.pause()

    def resume_heartbeat(self) -> None:
        self._heartbeat.resume()

    def send_heartbeat(self, now_ns: int | None = None) -> None:
        """One heartbeat bound to the session (none without a session: the
        device would not count it)."""
        self._heartbeat.send(now_ns)

    def heartbeat_due(self, now_ns: int) -> bool:
        """Whether ``tick`` is due at ``now_ns`` (the link's clock)."""
        return self._heartbeat.due(now_ns)

    def next_heartbeat_ns(self, now_ns: int) -> int:
        """When ``tick`` is next due on the link's clock (``now_ns`` if it
        is due now): how far a simulated-time driver may jump."""
        return self._heartbeat.next_ns(now_ns)

    def tick(self, now_ns: int) -> None:
        """One heartbeat period's step at ``now_ns``: the heartbeat (withheld
        while the owner does not prove it is alive, none while paused) and
        the device's liveness (lost once its status is older than the
        device timeout). The heartbeat thread calls it each period; a
        simulated-time driver may call it instead, when ``heartbeat_due``."""
        self._heartbeat.tick(now_ns)

    # ------------------------------------------------------------- receive
    def receive(self, frame_id: int, data: bytes, now_ns: int | None = None) -> Decoded | None:
        """One frame from the device, as the receiver thread hands it on: a
        bound one is held until its DeviceAuthenticator (hal/device_tags.py),
        then judged by the verifier (hal/link_verifier.py) with its tag,
        counted under why it was dropped, or dispatched (acks to the command
        waiting for them, telemetry to the listeners). The message used, of
        this frame or of the one its tag released. ``now_ns``: when it
        arrived (the link's clock unless given)."""
        return self._receiver.receive(frame_id, data, now_ns)

    def release_held(self, now_ns: int | None = None) -> None:
        """Judge the device frames whose tag did not come in time (the
        receiver calls it whenever the line is idle)."""
        self._receiver.release_held(now_ns)
