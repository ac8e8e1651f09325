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

Shape: a thin shell around a pure verifier. The receiver thread reads frames
and hands each to ``receive``: ``hal.link_verifier`` judges it (single
threaded, no I/O), the link counts and logs what it drops and dispatches
what it accepts. The session's state (the verifier's receive side, the
counters this end seals with, the commands waiting for acks) is swapped and
read under one lock; a second one only queues commands behind each other.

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
from dataclasses import dataclass

from hal.auth import (
    CONNECT_NONCE_BITS,
    STREAM_COMMANDS,
    STREAM_HEARTBEATS,
    SessionKey,
    check_key,
    new_host_nonce,
    split_nonce,
)
from hal.catalog import Decoded, load_catalog
from hal.counters import Count
from hal.device_tags import Release, TagHold
from hal.e2e import Freshness, intact, seal
from hal.entropy import SYSTEM_ENTROPY, Entropy
from hal.errors import CommandRejected, CommandTimeout, DeviceFrameNotAuthentic, NotPaired
from hal.guard_log import GuardLog
from hal.link_clock import NsClock, wait_event, wait_until_on
from hal.link_verifier import Accepted, Dropped, DropReason, LinkVerifier, ReceiveView
from hal.protocol import PROTOCOL_VERSION, NackCode, NackField
from hal.transport import FrameTransport

Listener = Callable[[Decoded, int], None]
LinkListener = Callable[[bool], None]
SessionListener = Callable[[bool], None]
COMMAND_STREAM = "commands"
log = logging.getLogger(__name__)
# Frames handled per pass of the receive loop before it looks at its stop
# flag again (a device-side flood cannot keep it from closing).
RX_FRAMES_PER_PASS = 64
HEARTBEAT_STREAM = "heartbeats"


@dataclass(frozen=True)
class CommandRecord:
    """One command exchange as the session record keeps it."""

    name: str
    signals: dict[str, float | int]
    seq: int
    outcome: str  # "ack", "nack", "timeout"
    code: str  # NackCode name ("ACK" for an ack, "" for a timeout)
    field: str  # NackField name a NACK is about
    sent_ns: int  # host monotonic clock
    done_ns: int


CommandListener = Callable[[CommandRecord], None]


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


@dataclass
class _Pending:
    frame_id: int
    seq: int
    done: threading.Event
    ack: Decoded | None = None
    # The frame verifies session-less too: a bound BAD_SESSION may be the
    # device's answer that it is ambiguous (a frame that does not can never
    # be, so such an ack is another frame's: a stranger's with our number).
    may_be_ambiguous: bool = False


@dataclass
class _ChallengeWait:
    nonce: int
    done: threading.Event
    challenge: int | None = None
    refusal: Decoded | None = None
    counter: int = -1  # our Connect's alive counter: a refusal must name it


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
        self._entropy = entropy
        self.send_tags = send_tags
        self.check_device_tags = check_device_tags
        self.pairing_key = check_key(pairing_key) if pairing_key is not None else None
        self._session_key: SessionKey | None = None
        self.catalog = load_catalog()
        self.counters = transport.counters
        self._listener_guard = GuardLog(log, "a link listener")
        # Device frames whose tag failed or never came: logged, rate-limited
        # (a forger's flood must not flood the log).
        self._tag_guard = GuardLog(log, "device frame authentication")
        self._command_guard = GuardLog(log, "a command listener")
        self.timing = timing or LinkTiming()
        self._clock = clock
        # The session's state, read and swapped under this one lock: the
        # verifier (what the receiver has heard), the counters this end
        # seals with (session-less and the session's) and the commands that
        # wait for acks.
        self._lock = threading.Lock()
        self._verifier = LinkVerifier(self.catalog, self.timing.max_stream_rate_hz, clock())
        # Bound device frames wait here for their tags (hal/device_tags.py).
        self._tag_hold = TagHold(self.catalog)
        self._tx_sessionless = Freshness()
        self._tx_session: Freshness | None = None
        self._pending: dict[tuple[int, int], _Pending] = {}
        self.session_id: int | None = None
        self.session_lost = False
        # when the device last ended our session (monotonic ns; None: never)
        self.session_ended_ns: int | None = None
        # One command exchange at a time (emergency_stop does not queue here).
        self._cmd_lock = threading.Lock()
        self._challenge_wait: _ChallengeWait | None = None
        self._listeners: list[Listener] = []
        self._link_listeners: list[LinkListener] = []
        self._session_listeners: list[SessionListener] = []
        self._command_listeners: list[CommandListener] = []
        self._stop = threading.Event()
        self._heartbeat_paused = threading.Event()
        self._threads: list[threading.Thread] = []
        self._last_status_ns: int | None = None
        self._liveness_ns: int | None = None
        self._proof_ns = clock()
        self._last_hb_sent_ns: int | None = None
        self._next_beat_ns: int | None = None  # None: the first tick beats at once
        self.heartbeat_intervals_ns: deque[int] = deque(maxlen=20_000)
        self.device_alive = False
        self.last_status: Decoded | None = None
        self.lost_events: list[int] = []

    # ----------------------------------------------------------------- life
    def start(
        self, connect: bool = True, heartbeat_thread: bool = True, receiver_thread: bool = True
    ) -> HostLink:
        """Start the receiver and (``heartbeat_thread``) the heartbeat thread;
        without it the owner calls ``tick`` when ``heartbeat_due``, and
        without the receiver it hands each frame to ``receive``."""
        loops = []
        if receiver_thread:
            loops.append((self._rx_loop, "link-rx"))
        if heartbeat_thread:
            loops.append((self._heartbeat_loop, "link-hb"))
        for target, name in loops:
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        if connect:
            self.connect()
        return self

    @property
    def clock(self) -> NsClock:
        """The clock everything on this link is timed on (monotonic ns)."""
        return self._clock

    @property
    def has_session(self) -> bool:
        return self._tx_session is not None

    @property
    def next_command_freshness(self) -> int:
        """The freshness the next command will carry (benches and tests that
        replay frames need it)."""
        session = self._tx_session
        if session is None:
            return 0
        return session.peek_tx(COMMAND_STREAM)

    def connect(self) -> Decoded:
        """Open a session: hello, the device's challenge, SessionOpen bound to
        it. Raises CommandRejected (e.g. NOT_OWNER: another host's session is
        live; BAD_VALUE/protocol_version: the device speaks another version)
        or CommandTimeout."""
        if self.pairing_key is None:
            raise NotPaired(
                f"this host is not paired with the device on {self.transport.description}"
            )
        with self._cmd_lock:
            nonce = new_host_nonce(self._entropy)
            challenge, nonce = self._hello(nonce)
            session = Freshness(challenge)
            key = SessionKey.derive(self.pairing_key, challenge, nonce)
            signals = {"host_nonce_hi": split_nonce(nonce)[1]}
            # The device's ack is sealed for the session it opens: check
            # frames against it while it is being opened.
            with self._lock:
                self._verifier.begin_opening(challenge, key if self._checks_tags else None)
            try:
                ack = self._exchange_sealed(
                    "SessionOpen", signals, 1 + self.timing.max_retries, 1, session, key=key
                )
            except CommandRejected as exc:
                with self._lock:
                    self._verifier.end_opening()
                if exc.code is NackCode.NOT_PAIRED:
                    raise NotPaired(
                        f"the device on {self.transport.description} refused this host's "
                        "pairing key (not paired with it, or re-keyed since)"
                    ) from exc
                raise
            except BaseException:
                with self._lock:
                    self._verifier.end_opening()
                raise
            with self._lock:
                self._open(session, key=key)
        self._tell_session(True)
        return ack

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
        with self._lock:
            self._open(Freshness(session_id), started_ns, positions, key)

    def _open(
        self,
        session: Freshness,
        started_ns: int | None = None,
        positions: Mapping[int, int] | None = None,
        key: SessionKey | None = None,
    ) -> None:
        """Under the lock: the session this end seals for and reads for, at once."""
        assert session.session_id is not None
        self._session_key = key
        started = self._clock() if started_ns is None else started_ns
        self._verifier.open_session(
            session.session_id, started, positions, key if self._checks_tags else None
        )
        self._tx_session, self.session_id, self.session_lost = session, session.session_id, False

    @property
    def _checks_tags(self) -> bool:
        return self.send_tags and self.check_device_tags

    def _hello(self, nonce: int) -> tuple[int, int]:
        """Connect until the device answers with a challenge for our nonce
        (its low 16 bits travel in Connect; each retry draws them afresh,
        so the nonce the key is derived from is the answered one's)."""
        attempts = 1 + self.timing.max_retries
        for attempt in range(attempts):
            if attempt:
                self.counters.bump(Count.RETRIES)
            if attempt:
                nonce = (nonce & ~0xFFFF) | self._entropy.randbits(CONNECT_NONCE_BITS)
            wait = _ChallengeWait(split_nonce(nonce)[0], threading.Event())
            frame_id, packed = self.catalog.pack(
                "Connect", {"host_nonce": wait.nonce, "protocol_version": PROTOCOL_VERSION}
            )
            with self._lock:
                frame = frame_id, self._tx_sessionless.seal(frame_id, packed)
            wait.counter = frame[1][1]
            self._challenge_wait = wait
            self._send_frame(frame)
            answered = wait_event(wait.done, self.timing.ack_timeout_s, self._clock)
            self._challenge_wait = None
            # A challenge for our nonce wins over a refusal: on a shared bus
            # another node's refused Connect may carry our counter byte too.
            if answered and wait.challenge is not None:
                return wait.challenge, nonce
            if wait.refusal is not None:
                raise _rejection("Connect", wait.refusal, None)
        self.counters.bump(Count.ACK_TIMEOUTS)
        raise CommandTimeout(f"Connect: no challenge after {attempts} attempt(s)")

    def close(self) -> None:
        """End the session (the device then needs no heartbeat timeout to
        free itself for the next host) and the link."""
        if self._tx_session is not None and self.device_alive:
            with self._lock:
                self._verifier.set_closing(True)  # what follows the ack comes session-less
            try:
                self.command("CloseSession", {"reason": 0})
            except (CommandRejected, CommandTimeout):
                self.counters.bump(Count.CLOSE_ERRORS)
            with self._lock:
                # Ended by us: what follows comes session-less, as it should.
                self._end_session()
        self.abandon()

    def _end_session(self) -> None:
        """Under the lock: no session to seal for or read for."""
        self._verifier.end_session()
        self._tx_session, self.session_id, self._session_key = None, None, None

    def abandon(self) -> None:
        """Stop and close without telling the device: what a host that dies
        does (bench and test hook; the device must notice on its own)."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=1.0)
        self.transport.close()

    # ------------------------------------------------------------ listeners
    def subscribe(self, listener: Listener) -> Callable[[], None]:
        self._listeners.append(listener)
        return lambda: self._listeners.remove(listener)

    def on_link_change(self, listener: LinkListener) -> None:
        self._link_listeners.append(listener)

    def on_session_change(self, listener: SessionListener) -> None:
        """Told True when a session opens, False when the device ended it."""
        self._session_listeners.append(listener)

    def on_command(self, listener: CommandListener) -> None:
        """Told of every command's outcome (ack, NACK or timeout), after it."""
        self._command_listeners.append(listener)

    def _guarded(self, call: Callable[[], object]) -> None:
        try:
            call()
        except Exception:
            # One subscriber's bug must not cost the link (python-can's
            # Notifier and canopen do the same), and is logged, not only
            # counted.
            self.counters.bump(Count.LISTENER_ERRORS)
            self._listener_guard.failed()

    def _tell_session(self, open_: bool) -> None:
        for listener in list(self._session_listeners):
            self._guarded(lambda listener=listener: listener(open_))  # type: ignore[misc]

    def _tell(
        self, name: str, signals: Mapping[str, float | int], seq: int, sent_ns: int, result: object
    ) -> None:
        if not self._command_listeners:
            return
        if isinstance(result, CommandRejected):
            outcome, code, fld = "nack", result.code.name, result.field.name
        elif isinstance(result, CommandTimeout):
            outcome, code, fld = "timeout", "", ""
        else:
            outcome, code, fld = "ack", "ACK", ""
        record = CommandRecord(name, dict(signals), seq, outcome, code, fld, sent_ns, self._clock())
        for listener in list(self._command_listeners):
            try:
                listener(record)
            except Exception:
                self.counters.bump(Count.COMMAND_LISTENER_ERRORS)
                self._command_guard.failed(name)

    # ------------------------------------------------------------- commands
    def command(
        self, name: str, signals: Mapping[str, float | int], strict: bool = True
    ) -> Decoded:
        """Send one command and wait for its ack. Raises CommandRejected on a
        NACK (nothing changed on the device) or CommandTimeout after the last
        retry (the device's state is then unknown). ``strict`` False lets a
        value outside its catalog range through (bench and test use only)."""
        with self._cmd_lock:
            return self._exchange_sealed(
                name, signals, 1 + self.timing.max_retries, 1, self._tx_session, strict
            )

    def emergency_stop(self, source: int) -> Decoded:
        """Does not queue behind a command in progress: the device acts on an
        intact EmergencyStop whatever its counter, from anyone. In a session
        the copies alternate bound and session-less (``_exchange_sealed``)."""
        return self._exchange(
            "EmergencyStop",
            {"source": source},
            attempts=1 + self.timing.max_retries,
            copies=self.timing.estop_copies,
        )

    def _exchange(
        self, name: str, signals: Mapping[str, float | int], attempts: int, copies: int = 1
    ) -> Decoded:
        return self._exchange_sealed(name, signals, attempts, copies, self._tx_session)

    def _seal_command(
        self,
        name: str,
        signals: Mapping[str, float | int],
        session: Freshness | None,
        strict: bool = True,
    ) -> tuple[int, bytes, int]:
        frame_id, packed = self.catalog.pack(name, signals, strict)
        with self._lock:
            if name == "EmergencyStop":
                # Its own alive counter (never judged) and, with a session,
                # the session bound in: the device reports whose stop it was.
                counter = self._tx_sessionless.next_tx(frame_id)
                sid = session.session_id if session is not None else None
                return frame_id, seal(frame_id, packed, counter, sid), counter
            if session is None:
                counter = self._tx_sessionless.next_tx(frame_id)
                return frame_id, seal(frame_id, packed, counter), counter
            counter = session.next_tx(COMMAND_STREAM)
            return frame_id, seal(frame_id, packed, counter, session.session_id), counter

    def _exchange_sealed(
        self,
        name: str,
        signals: Mapping[str, float | int],
        attempts: int,
        copies: int,
        session: Freshness | None,
        strict: bool = True,
        key: SessionKey | None = None,
    ) -> Decoded:
        key = key if key is not None else (self._session_key if self.send_tags else None)
        sent_ns = self._clock()
        counter = -1
        try:
            # A command the device found ambiguous (it verifies session-less
            # too and skips commands: earlier ones were lost) was not applied
            # and never will be under this freshness: re-seal it under the
            # next one, as the page says, at most ``attempts`` times.
            for _ in range(attempts if resealable(name, session) else 1):
                frame_id, data, counter = self._seal_command(name, signals, session, strict)
                frames = [(frame_id, data)] * copies
                if name != "EmergencyStop" and session is not None and key is not None:
                    # The device uses a bound frame only once its tag
                    # verifies: a retry re-sends both, identical.
                    tagged = self.authenticator(frame_id, data, STREAM_COMMANDS, counter, key)
                    frames = [(frame_id, data), tagged] * copies
                if name == "EmergencyStop" and session is not None:
                    # Every other copy session-less: the device honours that
                    # one from anyone, so the stop still lands when the device
                    # has already ended the session we believe we hold (a
                    # stalled host, before two session-less statuses told it
                    # so) or another host owns it.
                    unbound = frame_id, seal(frame_id, data, counter)
                    frames = [
                        (frame_id, data) if i % 2 == 0 else unbound for i in range(max(copies, 2))
                    ]
                ambiguous = resealable(name, session) and intact(frame_id, data)
                ack = self._await_ack(name, frames, counter, attempts, ambiguous)
                if not (ambiguous and int(ack.signals["code"]) == NackCode.BAD_SESSION):
                    break
                self.counters.bump(Count.RESEALS)
            self._raise_nack(name, signals, ack)
        except (CommandRejected, CommandTimeout) as exc:
            self._tell(name, signals, counter, sent_ns, exc)
            raise
        self._tell(name, signals, counter, sent_ns, ack)
        return ack

    def authenticator(
        self, frame_id: int, data: bytes, stream: int, freshness: int, key: SessionKey
    ) -> tuple[int, bytes]:
        """The Authenticator frame for one bound frame: its id, its counter
        byte and the tag over it at its full freshness (hal/auth.py)."""
        auth_id, packed = self.catalog.pack(
            "Authenticator",
            {"tagged_id": frame_id, "tag": key.tag(frame_id, data, stream, freshness)},
        )
        return auth_id, seal(auth_id, packed, data[1])

    def _send_frame(self, frame: tuple[int, bytes]) -> None:
        try:
            self.transport.send(*frame)
        except OSError:
            # The port went away (device unplugged or dead): an attempt that
            # failed, like a lost frame; the caller gets CommandTimeout, never
            # an OSError mid-loop.
            self.counters.bump(Count.TX_ERRORS)

    def _await_ack(
        self,
        name: str,
        frames: list[tuple[int, bytes]],
        counter: int,
        attempts: int,
        may_be_ambiguous: bool = False,
    ) -> Decoded:
        frame_id = frames[0][0]
        key = (frame_id, counter & 0xFF)
        pending = _Pending(frame_id, counter, threading.Event(), None, may_be_ambiguous)
        with self._lock:
            self._pending[key] = pending
        try:
            for attempt in range(attempts):
                if attempt:
                    self.counters.bump(Count.RETRIES)
                for frame in frames:
                    self._send_frame(frame)
                if wait_event(pending.done, self.timing.ack_timeout_s, self._clock):
                    break
            else:
                self.counters.bump(Count.ACK_TIMEOUTS)
                raise CommandTimeout(
                    f"{name}: no ack after {attempts} attempt(s) of "
                    f"{self.timing.ack_timeout_s * 1000:.0f} ms"
                )
        finally:
            with self._lock:
                self._pending.pop(key, None)
        ack = pending.ack
        assert ack is not None
        return ack

    def _raise_nack(self, name: str, signals: Mapping[str, float | int], ack: Decoded) -> None:
        if int(ack.signals["code"]) != NackCode.ACK:
            self.counters.bump(Count.NACKS)
            channel = signals.get("channel")
            raise _rejection(name, ack, int(channel) if channel is not None else None)

    # ------------------------------------------------------------- heartbeat
    def require_liveness(self, max_age_s: float | None) -> None:
        """From now on a heartbeat goes out only if ``prove_alive`` was called
        within ``max_age_s`` (None: always, for tools without a loop): the
        heartbeat says the host's control loop runs, not just this thread."""
        self._proof_ns = self._clock()
        self._liveness_ns = None if max_age_s is None else int(max_age_s * 1e9)

    def prove_alive(self) -> None:
        self._proof_ns = self._clock()

    def heartbeat_summary(self) -> dict[str, float]:
        """Intervals between heartbeats sent (the sender's jitter, not the link's losses)."""
        ordered = sorted(self.heartbeat_intervals_ns) or [0]
        return {
            "heartbeats": len(ordered),
            "heartbeat_p99_ms": ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))] / 1e6,
            "heartbeat_max_ms": ordered[-1] / 1e6,
        }

    def close_session(self) -> None:
        """End the session and keep listening (a host that hands a standing
        patient over to the device's fallback)."""
        if self._tx_session is None:
            return
        with self._lock:
            self._verifier.set_closing(True)
        try:
            self.command("CloseSession", {"reason": 1})
        finally:
            with self._lock:
                self._end_session()
                self.session_lost = True
                self._verifier.set_closing(False)

    def pause_heartbeat(self) -> None:
        """Bench/test hook: behave like a hung host (stop heartbeats, keep listening)."""
        self._heartbeat_paused.set()

    def resume_heartbeat(self) -> None:
        self._heartbeat_paused.clear()

    def send_heartbeat(self, now_ns: int | None = None) -> None:
        """One heartbeat bound to the session (none without a session: the
        device would not count it)."""
        session = self._tx_session
        if session is None:
            return
        now = self._clock() if now_ns is None else now_ns
        frame_id, packed = self.catalog.pack(
            "HostHeartbeat", {"host_time_ms": (now // 1_000_000) & 0xFFFFFFFF}
        )
        with self._lock:
            freshness = session.peek_tx(HEARTBEAT_STREAM)
            data = session.seal(frame_id, packed, HEARTBEAT_STREAM)
            key = self._session_key if self.send_tags else None
        self._send_frame((frame_id, data))
        if key is not None:
            self._send_frame(self.authenticator(frame_id, data, STREAM_HEARTBEATS, freshness, key))
        if self._last_hb_sent_ns is not None:
            self.heartbeat_intervals_ns.append(now - self._last_hb_sent_ns)
        self._last_hb_sent_ns = now

    def heartbeat_due(self, now_ns: int) -> bool:
        """Whether ``tick`` is due at ``now_ns`` (the link's clock)."""
        return self._next_beat_ns is None or now_ns >= self._next_beat_ns

    def next_heartbeat_ns(self, now_ns: int) -> int:
        """When ``tick`` is next due on the link's clock (``now_ns`` if it
        is due now): how far a simulated-time driver may jump."""
        nxt = self._next_beat_ns
        return now_ns if nxt is None else max(nxt, now_ns)

    def tick(self, now_ns: int) -> None:
        """One heartbeat period's step at ``now_ns``: the heartbeat (withheld
        while the owner does not prove it is alive, none while paused) and
        the device's liveness (lost once its status is older than the
        device timeout). The heartbeat thread calls it each period; a
        simulated-time driver may call it instead, when ``heartbeat_due``."""
        period_ns = int(self.timing.heartbeat_period_s * 1e9)
        timeout_ns = int(self.timing.device_timeout_s * 1e9)
        now = now_ns
        if self._next_beat_ns is None:
            self._next_beat_ns = now
        liveness = self._liveness_ns
        stalled = liveness is not None and now - self._proof_ns > liveness
        if stalled:
            self.counters.bump(Count.HEARTBEATS_WITHHELD)
            self._last_hb_sent_ns = None  # a withheld beat is not jitter
        elif not self._heartbeat_paused.is_set():
            self.send_heartbeat(now)
        last = self._last_status_ns
        if self.device_alive and (last is None or now - last > timeout_ns):
            self._set_alive(False, now)
        self._next_beat_ns += period_ns
        if self._next_beat_ns < now:  # we fell behind (suspended): do not burst
            self._next_beat_ns = now + period_ns

    def _heartbeat_loop(self) -> None:
        self._next_beat_ns = None
        while not self._stop.is_set():
            self.tick(self._clock())
            assert self._next_beat_ns is not None
            self._stop.wait(max(self._next_beat_ns - self._clock(), 0) / 1e9)

    def _set_alive(self, alive: bool, now_ns: int) -> None:
        self.device_alive = alive
        if not alive:
            self.lost_events.append(now_ns)
            self.counters.bump(Count.DEVICE_LOST)
        for listener in list(self._link_listeners):
            self._guarded(lambda listener=listener: listener(alive))  # type: ignore[misc]

    # ------------------------------------------------------------- receive
    def receive(self, frame_id: int, data: bytes, now_ns: int | None = None) -> Decoded | None:
        """One frame from the device, as the receiver thread hands it on: a
        bound one is held until its DeviceAuthenticator (hal/device_tags.py),
        then judged by the verifier (hal/link_verifier.py) with its tag,
        counted under why it was dropped, or dispatched (acks to the command
        waiting for them, telemetry to the listeners). The message used, of
        this frame or of the one its tag released. ``now_ns``: when it
        arrived (the link's clock unless given)."""
        now = self._clock() if now_ns is None else now_ns
        with self._lock:
            offered = self._tag_hold.offer(frame_id, data, now, self._verifier.holds(frame_id))
        for name in offered.counts:
            self.counters.bump(name)
        used: Decoded | None = None
        for release in offered.releases:
            used = self._judge(release)
        return used

    def release_held(self, now_ns: int | None = None) -> None:
        """Judge the device frames whose tag did not come in time (the
        receiver calls it whenever the line is idle)."""
        now = self._clock() if now_ns is None else now_ns
        with self._lock:
            releases = self._tag_hold.expire(now)
        for release in releases:
            self._judge(release)

    def _judge(self, release: Release) -> Decoded | None:
        frame_id, data, now = release.frame_id, release.data, release.arrived_ns
        with self._lock:
            verdict = self._verifier.accept(frame_id, data, now, release.tag)
            ended = isinstance(verdict, Accepted) and verdict.ended_session is not None
            if ended:
                # The verifier dropped the session the frame was judged in:
                # stop sealing for it in the same step.
                self._tx_session, self.session_id, self.session_lost = None, None, True
                self._session_key = None
                self.session_ended_ns = self._clock()
        if isinstance(verdict, Dropped):
            self._count_drop(frame_id, verdict)
            return None
        if ended:
            self.counters.bump(Count.SESSIONS_LOST)
            self._tell_session(False)
        if verdict.resynced:
            self.counters.bump(Count.RESYNCS)
        if verdict.lost:
            self.counters.bump(Count.LOST_FRAMES, verdict.lost)
        self.counters.bump(Count.FRAMES_RX)
        self._dispatch(verdict.message, now)
        return verdict.message

    def _count_drop(self, frame_id: int, dropped: Dropped) -> None:
        if dropped.resynced:
            self.counters.bump(Count.RESYNCS)
        if dropped.lost:
            self.counters.bump(Count.LOST_FRAMES, dropped.lost)
        if dropped.also is not None:
            self.counters.bump(dropped.also.value)
        self.counters.bump(dropped.reason.value)
        if dropped.reason in (DropReason.TAG, DropReason.TAG_MISSING):
            try:
                raise DeviceFrameNotAuthentic(
                    f"device frame 0x{frame_id:03X}: "
                    + ("tag does not verify" if dropped.reason is DropReason.TAG else "no tag")
                )
            except DeviceFrameNotAuthentic:
                self._tag_guard.failed()
            return
        log.debug("host link: frame 0x%03X dropped (%s)", frame_id, dropped.reason.name)

    def receive_view(self) -> ReceiveView:
        """The receive state, frozen: the session and where each stream was
        last read (benches and tests)."""
        with self._lock:
            return self._verifier.view()

    def stream_rate_hz(self, frame_id: int) -> float | None:
        """How fast the session's stream of ``frame_id`` arrived (None: not known)."""
        with self._lock:
            return self._verifier.stream_rate_hz(frame_id)

    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.transport.recv(0.02)
            except OSError:
                self.counters.bump(Count.RX_ERRORS)
                self._stop.wait(0.05)
                continue
            except Exception:
                # Whatever a transport raises, the receiver lives on: losing it
                # would look like a dead device.
                self.counters.bump(Count.RX_ERRORS)
                log.exception("host link: the transport's receive raised")
                continue
            if frame is None:
                # The line is idle: a frame whose tag never came is judged now.
                self._guarded(self.release_held)
                continue
            # At most RX_FRAMES_PER_PASS before looking at _stop again: a flood
            # from the device side must not keep the receiver from closing.
            handled = 0
            while frame is not None and handled < RX_FRAMES_PER_PASS:
                self._guarded(lambda frame=frame: self.receive(*frame))  # type: ignore[misc]
                handled += 1
                try:
                    frame = self.transport.recv(0.0)
                except Exception:
                    self.counters.bump(Count.RX_ERRORS)
                    log.exception("host link: the transport's receive raised")
                    frame = None
            if frame is not None:
                self._guarded(lambda frame=frame: self.receive(*frame))  # type: ignore[misc]

    def _dispatch(self, msg: Decoded, now: int) -> None:
        if msg.name == "CommandAck":
            self._on_ack(msg)
            return
        if msg.name == "SessionChallenge":
            wait = self._challenge_wait
            if wait is not None and int(msg.signals["host_nonce"]) == wait.nonce:
                wait.challenge = int(msg.signals["challenge"])
                wait.done.set()
            return
        if msg.name == "DeviceStatus":
            self._last_status_ns = now
            self.last_status = msg
            if not self.device_alive:
                self._set_alive(True, now)
        for listener in list(self._listeners):
            self._guarded(lambda listener=listener: listener(msg, now))  # type: ignore[misc]

    def _on_ack(self, msg: Decoded) -> None:
        self.counters.bump(Count.ACKS_RX)
        acked_id = int(msg.signals["acked_id"])
        wait = self._challenge_wait
        if wait is not None and acked_id == self.catalog.frame_id("Connect"):
            if int(msg.signals["acked_seq"]) != wait.counter:
                # another node's Connect refused (a second host, a v1 peer)
                self.counters.bump(Count.UNMATCHED_ACKS)
                return
            wait.refusal = msg
            wait.done.set()
            return
        key = (acked_id, int(msg.signals["acked_seq"]))
        with self._lock:
            pending = self._pending.get(key)
        if pending is None or (
            int(msg.signals["code"]) == NackCode.BAD_SESSION
            and msg.bound
            and not pending.may_be_ambiguous
            and pending.frame_id != self.catalog.frame_id("SessionOpen")
        ):
            self.counters.bump(Count.UNMATCHED_ACKS)
            return
        pending.ack = msg
        pending.done.set()

    def wait_alive(self, timeout_s: float) -> bool:
        return wait_until_on(lambda: self.device_alive, timeout_s, self._clock, 0.005)


def resealable(name: str, session: Freshness | None) -> bool:
    """A command bound to a session on the command stream (not SessionOpen,
    whose freshness is 0, nor EmergencyStop, honoured whatever it carries)."""
    return session is not None and name not in ("SessionOpen", "EmergencyStop")


def _rejection(command: str, ack: Decoded, channel: int | None) -> CommandRejected:
    code = int(ack.signals["code"])
    detail = int(ack.signals["detail"])
    detail_channel = int(ack.signals.get("detail_channel", 0)) or None
    try:
        nack = NackCode(code)
    except ValueError:
        nack = NackCode.BAD_VALUE
    try:
        fld = NackField(detail)
    except ValueError:
        fld = NackField.NONE
    return CommandRejected(command, nack, fld, channel if channel is not None else detail_channel)
