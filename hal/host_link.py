"""The host end of the link session: connect, sequence-numbered commands with
a bounded wait for the ack and bounded retries, the host heartbeat, device-loss
detection from the device's periodic status, and dispatch of telemetry.

Threads: one receiver, one heartbeat. Neither does any CPU-heavy work, so they
coexist with a real-time loop in the same process (the GIL cost the blueprint
measures comes from CPU-bound threads)."""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from hal.catalog import Decoded
from hal.endpoint import MessageEndpoint
from hal.errors import CommandRejected, CommandTimeout
from hal.protocol import DEVICE_TO_HOST, PROTOCOL_VERSION, Field, NackCode
from hal.sequence import CounterTracker, Verdict
from hal.transport import FrameTransport

Listener = Callable[[Decoded, int], None]
LinkListener = Callable[[bool], None]


@dataclass(frozen=True)
class CommandRecord:
    """One command exchange as the session record keeps it."""

    name: str
    signals: dict[str, float | int]
    seq: int
    outcome: str  # "ack", "nack", "timeout"
    code: str  # NackCode name ("ACK" for an ack, "" for a timeout)
    field: str  # Field name a NACK is about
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


@dataclass
class _Pending:
    frame_id: int
    seq: int
    done: threading.Event
    ack: Decoded | None = None


class HostLink:
    def __init__(self, transport: FrameTransport, timing: LinkTiming | None = None) -> None:
        self.endpoint = MessageEndpoint(transport, accepts=DEVICE_TO_HOST)
        self.catalog = self.endpoint.catalog
        self.counters = transport.counters
        self.timing = timing or LinkTiming()
        self._tracker = CounterTracker()
        self._cmd_lock = threading.Lock()
        self._seq_lock = threading.Lock()
        self._seq = secrets.randbelow(256)
        self._pending: dict[int, _Pending] = {}
        self._pending_lock = threading.Lock()
        self._listeners: list[Listener] = []
        self._link_listeners: list[LinkListener] = []
        self._command_listeners: list[CommandListener] = []
        self._stop = threading.Event()
        self._heartbeat_paused = threading.Event()
        self._threads: list[threading.Thread] = []
        self._last_status_ns: int | None = None
        self.device_alive = False
        self.last_status: Decoded | None = None
        self.session_nonce = secrets.randbelow(1 << 16)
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

    def connect(self) -> Decoded:
        """Open a session: the device restarts its command sequence at ours."""
        return self.command(
            "Connect", {"session_nonce": self.session_nonce, "protocol_version": PROTOCOL_VERSION}
        )

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=1.0)
        self.endpoint.transport.close()

    # ------------------------------------------------------------ listeners
    def subscribe(self, listener: Listener) -> Callable[[], None]:
        self._listeners.append(listener)
        return lambda: self._listeners.remove(listener)

    def on_link_change(self, listener: LinkListener) -> None:
        self._link_listeners.append(listener)

    def on_command(self, listener: CommandListener) -> None:
        """Told of every command's outcome (ack, NACK or timeout), after it."""
        self._command_listeners.append(listener)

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
    def _next_seq(self) -> int:
        with self._seq_lock:
            self._seq = (self._seq + 1) & 0xFF
            return self._seq

    def command(self, name: str, signals: Mapping[str, float | int]) -> Decoded:
        """Send one command and wait for its ack. Raises CommandRejected on a
        NACK (nothing changed on the device) or CommandTimeout after the last
        retry (the device's state is then unknown)."""
        with self._cmd_lock:
            return self._exchange(name, signals, attempts=1 + self.timing.max_retries)

    def emergency_stop(self, source: int) -> Decoded:
        """Does not queue behind a command in progress: the device acts on an
        intact EmergencyStop whatever its sequence number."""
        return self._exchange(
            "EmergencyStop",
            {"source": source},
            attempts=1 + self.timing.max_retries,
            copies=self.timing.estop_copies,
        )

    def _exchange(
        self, name: str, signals: Mapping[str, float | int], attempts: int, copies: int = 1
    ) -> Decoded:
        seq = self._next_seq()
        sent_ns = time.monotonic_ns()
        try:
            ack = self._exchange_seq(name, signals, attempts, copies, seq)
        except (CommandRejected, CommandTimeout) as exc:
            self._tell(name, signals, seq, sent_ns, exc)
            raise
        self._tell(name, signals, seq, sent_ns, ack)
        return ack

    def _exchange_seq(
        self, name: str, signals: Mapping[str, float | int], attempts: int, copies: int, seq: int
    ) -> Decoded:
        frame = self.catalog.encode(name, signals, seq)
        pending = _Pending(frame[0], seq, threading.Event())
        with self._pending_lock:
            self._pending[seq] = pending
        try:
            for attempt in range(attempts):
                if attempt:
                    self.counters.bump("retries")
                for _ in range(copies):
                    try:
                        self.endpoint.send_frame(frame)
                    except OSError:
                        # The port went away (device unplugged or dead): an
                        # attempt that failed, like a lost frame; the caller
                        # gets CommandTimeout, never an OSError mid-loop.
                        self.counters.bump("tx_errors")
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
                self._pending.pop(seq, None)
        ack = pending.ack
        assert ack is not None
        code = int(ack.signals["code"])
        if code != NackCode.ACK:
            self.counters.bump("nacks")
            detail = int(ack.signals["detail"])
            channel = signals.get("channel")
            raise CommandRejected(
                name,
                NackCode(code) if code in NackCode._value2member_map_ else NackCode.BAD_VALUE,
                Field(detail) if detail in Field._value2member_map_ else Field.NONE,
                int(channel) if channel is not None else None,
            )
        return ack

    # ------------------------------------------------------------- heartbeat
    def pause_heartbeat(self) -> None:
        """Bench/test hook: behave like a hung host (stop heartbeats, keep listening)."""
        self._heartbeat_paused.set()

    def resume_heartbeat(self) -> None:
        self._heartbeat_paused.clear()

    def _heartbeat_loop(self) -> None:
        period_ns = int(self.timing.heartbeat_period_s * 1e9)
        timeout_ns = int(self.timing.device_timeout_s * 1e9)
        deadline = time.monotonic_ns()
        while not self._stop.is_set():
            now = time.monotonic_ns()
            if not self._heartbeat_paused.is_set():
                try:
                    self.endpoint.send(
                        "HostHeartbeat", {"host_time_ms": (now // 1_000_000) & 0xFFFFFFFF}
                    )
                except OSError:
                    self.counters.bump("tx_errors")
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
            # A device that comes back may have restarted its counters.
            self._tracker = CounterTracker()
            self.lost_events.append(now_ns)
            self.counters.bump("device_lost")
        for listener in list(self._link_listeners):
            listener(alive)

    # ------------------------------------------------------------- receive
    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.endpoint.receive(0.02)
            except OSError:
                self.counters.bump("rx_errors")
                self._stop.wait(0.05)
                continue
            if msg is None:
                continue
            now = time.monotonic_ns()
            lost_before = self._tracker.lost
            verdict = self._tracker.accept(msg.frame_id, msg.counter)
            if verdict is not Verdict.NEW:
                self.counters.bump(verdict.value)
                continue
            if self._tracker.lost != lost_before:
                self.counters.bump("lost_frames", self._tracker.lost - lost_before)
            if msg.name == "CommandAck":
                self._on_ack(msg)
                continue
            if msg.name == "DeviceStatus":
                self._last_status_ns = now
                self.last_status = msg
                if not self.device_alive:
                    self._set_alive(True, now)
            for listener in list(self._listeners):
                listener(msg, now)

    def _on_ack(self, msg: Decoded) -> None:
        self.counters.bump("acks_rx")
        seq = int(msg.signals["acked_seq"])
        with self._pending_lock:
            pending = self._pending.get(seq)
        if pending is None or pending.frame_id != int(msg.signals["acked_id"]):
            self.counters.bump("unmatched_acks")
            return
        pending.ack = msg
        pending.done.set()

    def wait_alive(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.device_alive:
                return True
            time.sleep(0.005)
        return self.device_alive
