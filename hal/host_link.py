"""The host end of a protocol-2 link session: the challenge handshake, commands
bound to the session with a bounded wait for the ack and bounded retries, the
host heartbeat, device-loss detection from the device's periodic status, and
dispatch of telemetry.

Session: ``connect`` sends Connect (session-less), takes the device's
single-use challenge and opens the session with SessionOpen sealed for it;
from then on every command and heartbeat is bound to the session
(``hal.e2e``). A device that ends the session (our heartbeat timed out, it
reset) says so by sending its status session-less: ``session_lost`` is set
and the listeners are told; a new ``connect`` opens a new session.

Threads: one receiver, one heartbeat. Neither does any CPU-heavy work, so they
coexist with a real-time loop in the same process (the GIL cost the blueprint
measures comes from CPU-bound threads). A listener that raises is counted
(``listener_errors``) and never stops the receiver."""

from __future__ import annotations

import logging
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from hal.catalog import Decoded, load_catalog
from hal.deadline import wait_until
from hal.e2e import Check, Freshness, intact, seal
from hal.errors import CommandRejected, CommandTimeout
from hal.protocol import (
    DEVICE_TO_HOST,
    PROTOCOL_VERSION,
    SESSIONLESS,
    NackCode,
    NackField,
)
from hal.sequence import Verdict
from hal.stream_pace import StreamPace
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
# A one-way outage longer than 127 frames of one stream (PulseSync at 300/s:
# 0.4 s) would lose its place; look this many times 256 frames ahead.
TELEMETRY_RESYNC_EPOCHS = 4
# Session-less statuses (host link down) in a row that mean the device ended
# our session; one could be a corrupt bound frame.
SESSION_END_EVIDENCE = 2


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

    def __init__(self, transport: FrameTransport, timing: LinkTiming | None = None) -> None:
        self.transport = transport
        self.catalog = load_catalog()
        self.counters = transport.counters
        self.timing = timing or LinkTiming()
        self._session: Freshness | None = None
        self._opening: Freshness | None = None
        self._sessionless = Freshness()
        # session-less statuses with the host link down heard in this session
        self._evidence = Freshness()
        self._unbound_status = 0
        self._estop_id = self.catalog.frame_id("EmergencyStop")
        # per device stream of this session: how fast it came (the catch-up's bound)
        self._pace: dict[int, StreamPace] = {}
        self._session_start_ns = time.monotonic_ns()
        self._closing = False
        self.session_id: int | None = None
        self.session_lost = False
        # when the device last ended our session (monotonic ns; None: never)
        self.session_ended_ns: int | None = None
        self._cmd_lock = threading.Lock()
        self._seal_lock = threading.Lock()
        self._pending: dict[tuple[int, int], _Pending] = {}
        self._pending_lock = threading.Lock()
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
        self._proof_ns = time.monotonic_ns()
        self._last_hb_sent_ns: int | None = None
        self.heartbeat_intervals_ns: deque[int] = deque(maxlen=20_000)
        self.device_alive = False
        self.last_status: Decoded | None = None
        self.lost_events: list[int] = []

    # ----------------------------------------------------------------- life
    def start(self, connect: bool = True) -> HostLink:
        for target, name in ((self._rx_loop, "link-rx"), (self._heartbeat_loop, "link-hb")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        if connect:
            self.connect()
        return self

    @property
    def has_session(self) -> bool:
        return self._session is not None

    @property
    def next_command_freshness(self) -> int:
        """The freshness the next command will carry (benches and tests that
        replay frames need it)."""
        session = self._session
        if session is None:
            return 0
        return session.peek_tx(COMMAND_STREAM)

    def connect(self) -> Decoded:
        """Open a session: hello, the device's challenge, SessionOpen bound to
        it. Raises CommandRejected (e.g. NOT_OWNER: another host's session is
        live; BAD_VALUE/protocol_version: the device speaks another version)
        or CommandTimeout."""
        with self._cmd_lock:
            challenge = self._hello()
            session = Freshness(challenge)
            signals = {"challenge": challenge, "protocol_version": PROTOCOL_VERSION}
            # The device's ack is sealed for the session it opens: check
            # frames against it while it is being opened.
            self._opening = session
            try:
                ack = self._exchange_sealed(
                    "SessionOpen", signals, 1 + self.timing.max_retries, 1, session
                )
            finally:
                self._opening = None
            with self._seal_lock:
                self._session, self.session_id, self.session_lost = session, challenge, False
                self._unbound_status = 0
                self._evidence = Freshness()
                # Whatever the device sent session-less before is history.
                self._sessionless.forget_rx()
                self._pace, self._session_start_ns = {}, time.monotonic_ns()
        self._tell_session(True)
        return ack

    def _hello(self) -> int:
        """Connect until the device answers with a challenge for our nonce."""
        attempts = 1 + self.timing.max_retries
        for attempt in range(attempts):
            if attempt:
                self.counters.bump("retries")
            wait = _ChallengeWait(secrets.randbelow(1 << 16), threading.Event())
            frame_id, packed = self.catalog.pack(
                "Connect", {"host_nonce": wait.nonce, "protocol_version": PROTOCOL_VERSION}
            )
            with self._seal_lock:
                frame = frame_id, self._sessionless.seal(frame_id, packed)
            wait.counter = frame[1][1]
            self._challenge_wait = wait
            self._send_frame(frame)
            answered = wait.done.wait(self.timing.ack_timeout_s)
            self._challenge_wait = None
            # A challenge for our nonce wins over a refusal: on a shared bus
            # another node's refused Connect may carry our counter byte too.
            if answered and wait.challenge is not None:
                return wait.challenge
            if wait.refusal is not None:
                raise _rejection("Connect", wait.refusal, None)
        self.counters.bump("ack_timeouts")
        raise CommandTimeout(f"Connect: no challenge after {attempts} attempt(s)")

    def close(self) -> None:
        """End the session (the device then needs no heartbeat timeout to
        free itself for the next host) and the link."""
        if self._session is not None and self.device_alive:
            self._closing = True  # what follows the ack comes session-less
            try:
                self.command("CloseSession", {"reason": 0})
            except (CommandRejected, CommandTimeout):
                self.counters.bump("close_errors")
            with self._seal_lock:
                # Ended by us: what follows comes session-less, as it should.
                self._session, self.session_id = None, None
        self.abandon()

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
            # Notifier and canopen do the same).
            self.counters.bump("listener_errors")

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
        record = CommandRecord(
            name, dict(signals), seq, outcome, code, fld, sent_ns, time.monotonic_ns()
        )
        for listener in list(self._command_listeners):
            try:
                listener(record)
            except Exception:
                self.counters.bump("command_listener_errors")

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
                name, signals, 1 + self.timing.max_retries, 1, self._session, strict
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
        return self._exchange_sealed(name, signals, attempts, copies, self._session)

    def _seal_command(
        self,
        name: str,
        signals: Mapping[str, float | int],
        session: Freshness | None,
        strict: bool = True,
    ) -> tuple[int, bytes, int]:
        frame_id, packed = self.catalog.pack(name, signals, strict)
        with self._seal_lock:
            if name == "EmergencyStop":
                # Its own alive counter (never judged) and, with a session,
                # the session bound in: the device reports whose stop it was.
                counter = self._sessionless.next_tx(frame_id)
                sid = session.session_id if session is not None else None
                return frame_id, seal(frame_id, packed, counter, sid), counter
            if session is None:
                counter = self._sessionless.next_tx(frame_id)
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
    ) -> Decoded:
        frame_id, data, counter = self._seal_command(name, signals, session, strict)
        frames = [(frame_id, data)] * copies
        if name == "EmergencyStop" and session is not None:
            # Every other copy session-less: the device honours that one from
            # anyone, so the stop still lands when the device has already
            # ended the session we believe we hold (a stalled host, before
            # two session-less statuses told it so) or another host owns it.
            unbound = frame_id, seal(frame_id, data, counter)
            frames = [(frame_id, data) if i % 2 == 0 else unbound for i in range(max(copies, 2))]
        sent_ns = time.monotonic_ns()
        try:
            ack = self._await_ack(name, signals, frames, counter, attempts)
        except (CommandRejected, CommandTimeout) as exc:
            self._tell(name, signals, counter, sent_ns, exc)
            raise
        self._tell(name, signals, counter, sent_ns, ack)
        return ack

    def _send_frame(self, frame: tuple[int, bytes]) -> None:
        try:
            self.transport.send(*frame)
        except OSError:
            # The port went away (device unplugged or dead): an attempt that
            # failed, like a lost frame; the caller gets CommandTimeout, never
            # an OSError mid-loop.
            self.counters.bump("tx_errors")

    def _await_ack(
        self,
        name: str,
        signals: Mapping[str, float | int],
        frames: list[tuple[int, bytes]],
        counter: int,
        attempts: int,
    ) -> Decoded:
        frame_id = frames[0][0]
        key = (frame_id, counter & 0xFF)
        pending = _Pending(frame_id, counter, threading.Event())
        with self._pending_lock:
            self._pending[key] = pending
        try:
            for attempt in range(attempts):
                if attempt:
                    self.counters.bump("retries")
                for frame in frames:
                    self._send_frame(frame)
                if pending.done.wait(self.timing.ack_timeout_s):
                    break
            else:
                self.counters.bump("ack_timeouts")
                raise CommandTimeout(
                    f"{name}: no ack after {attempts} attempt(s) of "
                    f"{self.timing.ack_timeout_s * 1000:.0f} ms"
                )
        finally:
            with self._pending_lock:
                self._pending.pop(key, None)
        ack = pending.ack
        assert ack is not None
        if int(ack.signals["code"]) != NackCode.ACK:
            self.counters.bump("nacks")
            channel = signals.get("channel")
            raise _rejection(name, ack, int(channel) if channel is not None else None)
        return ack

    # ------------------------------------------------------------- heartbeat
    def require_liveness(self, max_age_s: float | None) -> None:
        """From now on a heartbeat goes out only if ``prove_alive`` was called
        within ``max_age_s`` (None: always, for tools without a loop): the
        heartbeat says the host's control loop runs, not just this thread."""
        self._proof_ns = time.monotonic_ns()
        self._liveness_ns = None if max_age_s is None else int(max_age_s * 1e9)

    def prove_alive(self) -> None:
        self._proof_ns = time.monotonic_ns()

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
        if self._session is None:
            return
        self._closing = True
        try:
            self.command("CloseSession", {"reason": 1})
        finally:
            with self._seal_lock:
                self._session, self.session_id = None, None
                self.session_lost = True
            self._closing = False

    def pause_heartbeat(self) -> None:
        """Bench/test hook: behave like a hung host (stop heartbeats, keep listening)."""
        self._heartbeat_paused.set()

    def resume_heartbeat(self) -> None:
        self._heartbeat_paused.clear()

    def send_heartbeat(self) -> None:
        """One heartbeat bound to the session (none without a session: the
        device would not count it)."""
        session = self._session
        if session is None:
            return
        now = time.monotonic_ns()
        frame_id, packed = self.catalog.pack(
            "HostHeartbeat", {"host_time_ms": (now // 1_000_000) & 0xFFFFFFFF}
        )
        with self._seal_lock:
            data = session.seal(frame_id, packed, HEARTBEAT_STREAM)
        self._send_frame((frame_id, data))
        if self._last_hb_sent_ns is not None:
            self.heartbeat_intervals_ns.append(now - self._last_hb_sent_ns)
        self._last_hb_sent_ns = now

    def _heartbeat_loop(self) -> None:
        period_ns = int(self.timing.heartbeat_period_s * 1e9)
        timeout_ns = int(self.timing.device_timeout_s * 1e9)
        deadline = time.monotonic_ns()
        while not self._stop.is_set():
            now = time.monotonic_ns()
            liveness = self._liveness_ns
            stalled = liveness is not None and now - self._proof_ns > liveness
            if stalled:
                self.counters.bump("heartbeats_withheld")
                self._last_hb_sent_ns = None  # a withheld beat is not jitter
            elif not self._heartbeat_paused.is_set():
                self.send_heartbeat()
            last = self._last_status_ns
            if self.device_alive and (last is None or now - last > timeout_ns):
                self._set_alive(False, now)
            deadline += period_ns
            if deadline < now:  # we fell behind (suspended): do not burst
                deadline = now + period_ns
            self._stop.wait(max(deadline - time.monotonic_ns(), 0) / 1e9)

    def _set_alive(self, alive: bool, now_ns: int) -> None:
        self.device_alive = alive
        if not alive:
            self.lost_events.append(now_ns)
            self.counters.bump("device_lost")
        for listener in list(self._link_listeners):
            self._guarded(lambda listener=listener: listener(alive))  # type: ignore[misc]

    # ------------------------------------------------------------- receive
    def _accept(self, frame_id: int, data: bytes, now_ns: int | None = None) -> Decoded | None:
        """The frame as a message if it passes its end-to-end check and is new;
        otherwise counted under why it was dropped. ``now_ns``: when it
        arrived (monotonic; tests pass their own clock)."""
        now = time.monotonic_ns() if now_ns is None else now_ns
        if not self.catalog.is_known(frame_id):
            self.counters.bump("unknown_ids")
            return None
        name = self.catalog.name_of(frame_id)
        if name not in DEVICE_TO_HOST:
            self.counters.bump("wrong_direction")
            return None
        if len(data) != 8:
            self.counters.bump("length_errors")
            return None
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
                return self._unbound(frame_id, data, name, session if in_session else None)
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
            )
            if caught_up.verdict is not None:
                self.counters.bump("resyncs")
                return self._bound(frame_id, data, name, caught_up, now)
            if caught_up.held:
                self.counters.bump("resyncs_held")
                return None
        self.counters.bump("e2e_crc_errors")
        return None

    def _pace_of(self, frame_id: int) -> StreamPace:
        pace = self._pace.get(frame_id)
        if pace is None:
            pace = self._pace[frame_id] = StreamPace(self.timing.max_stream_rate_hz)
        return pace

    def _unbound(
        self, frame_id: int, data: bytes, name: str, session: Freshness | None
    ) -> Decoded | None:
        """A session-less frame whose CRC verified, judged without its counter
        (``session``: the one the host held when the frame arrived)."""
        if session is None:  # a SessionChallenge before a session
            return self._judged(frame_id, data, Verdict.NEW, data[1], 0, False)
        try:
            msg = self.catalog.unpack(frame_id, data, data[1], False)
        except ValueError:
            self.counters.bump("decode_errors")
            return None
        if name == "DeviceStatus" and not int(msg.signals["host_link_ok"]):
            # The device saying it ended the session (heartbeat timeout, a
            # reset): two in a row, the second newer than the first, with no
            # new bound status between, end it. Counted from this session's
            # first such status, so a device that reset and restarted its
            # counters at 0 is believed within two status periods.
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
                    self._device_ended_session(session)
                    self._sessionless.accept(frame_id, check.freshness)
                    self.counters.bump("frames_rx")
                    return msg
            elif check.verdict is not None:
                self.counters.bump(check.verdict.value)
        elif name == "CommandAck" and int(msg.signals["acked_id"]) == self._estop_id:
            # The ack of an EmergencyStop copy sent session-less (the device
            # had ended our session): the stop must not look unanswered.
            self.counters.bump("frames_rx")
            return msg
        self.counters.bump("unbound_in_session")
        return None

    def _bound(
        self, frame_id: int, data: bytes, name: str, check: Check, now_ns: int
    ) -> Decoded | None:
        if check.verdict is Verdict.NEW:
            self._pace_of(frame_id).heard(now_ns, check.freshness)
            if name == "DeviceStatus":
                # Only a new status proves the session lives: a duplicate or
                # a replayed old one between the device's session-less
                # statuses must not hide the session's end.
                self._unbound_status = 0
                self._evidence = Freshness()
        return self._judged(frame_id, data, check.verdict, check.freshness, check.lost, True)

    def _judged(
        self,
        frame_id: int,
        data: bytes,
        verdict: Verdict | None,
        freshness: int,
        lost: int,
        bound: bool,
    ) -> Decoded | None:
        if verdict is not Verdict.NEW:
            self.counters.bump(verdict.value if verdict is not None else "e2e_crc_errors")
            return None
        if lost:
            self.counters.bump("lost_frames", lost)
        try:
            msg = self.catalog.unpack(frame_id, data, freshness, bound)
        except ValueError:
            self.counters.bump("decode_errors")
            return None
        self.counters.bump("frames_rx")
        return msg

    def _device_ended_session(self, session: Freshness) -> None:
        with self._seal_lock:
            # Only the session the evidence was heard in: a connect() that
            # opened a new one meanwhile (another thread) keeps it.
            if self._session is not session:
                return
            self._session, self.session_id, self.session_lost = None, None, True
            self.session_ended_ns = time.monotonic_ns()
        self.counters.bump("sessions_lost")
        self._tell_session(False)

    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.transport.recv(0.02)
            except OSError:
                self.counters.bump("rx_errors")
                self._stop.wait(0.05)
                continue
            except Exception:
                # Whatever a transport raises, the receiver lives on: losing it
                # would look like a dead device.
                self.counters.bump("rx_errors")
                log.exception("host link: the transport's receive raised")
                continue
            # At most RX_FRAMES_PER_PASS before looking at _stop again: a flood
            # from the device side must not keep the receiver from closing.
            handled = 0
            while frame is not None and handled < RX_FRAMES_PER_PASS:
                self._guarded(lambda frame=frame: self._on_frame(*frame))  # type: ignore[misc]
                handled += 1
                try:
                    frame = self.transport.recv(0.0)
                except Exception:
                    self.counters.bump("rx_errors")
                    log.exception("host link: the transport's receive raised")
                    frame = None
            if frame is not None:
                self._guarded(lambda frame=frame: self._on_frame(*frame))  # type: ignore[misc]

    def _on_frame(self, frame_id: int, data: bytes) -> None:
        now = time.monotonic_ns()
        msg = self._accept(frame_id, data, now)
        if msg is None:
            return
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
        self.counters.bump("acks_rx")
        acked_id = int(msg.signals["acked_id"])
        wait = self._challenge_wait
        if wait is not None and acked_id == self.catalog.frame_id("Connect"):
            if int(msg.signals["acked_seq"]) != wait.counter:
                # another node's Connect refused (a second host, a v1 peer)
                self.counters.bump("unmatched_acks")
                return
            wait.refusal = msg
            wait.done.set()
            return
        key = (acked_id, int(msg.signals["acked_seq"]))
        with self._pending_lock:
            pending = self._pending.get(key)
        if pending is None:
            self.counters.bump("unmatched_acks")
            return
        pending.ack = msg
        pending.done.set()

    def wait_alive(self, timeout_s: float) -> bool:
        return wait_until(lambda: self.device_alive, timeout_s, 0.005)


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
