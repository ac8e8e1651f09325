"""The host end of a ScienceMode2 link over any pyserial port (or ByteStream).

* The device speaks first: it sends Init (repeatedly until answered, and
  again after its watchdog expired); the link answers InitAck, echoing the
  packet number. ``connected`` is set then, cleared by the next Init.
* One command at a time: ``command`` sends a packet and waits for the ack
  of that command number; a result other than 0 raises ``ScienceModeRejected``
  naming the result, no ack in ``ack_timeout_s`` raises ``CommandTimeout``.
* Keep-alive: a thread sends Watchdog every ``watchdog_period_s`` (the device
  stops all outputs after 1.2 s without a valid packet) and asks
  GetStimulationMode, so ``device_alive`` means "answered lately" and
  ``device_mode`` is the device's own word on its mode.
* StimulationError (the emergency switch, an electrode, a module) goes to
  ``on_stimulation_error`` listeners: the device has stopped by itself."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from hal.counters import Count, LinkCounters
from hal.enums import member_or_none
from hal.errors import CommandError, CommandTimeout, DeviceLost
from hal.guard_log import GuardLog
from hal.host_link import CommandRecord
from hal.sciencemode2.commands import (
    ACK_OF,
    PROTOCOL_VERSION,
    WATCHDOG_PERIOD_S,
    Command,
    Result,
    StimulationMode,
    signed,
    unsigned,
)
from hal.sciencemode2.packet import Packet, PacketDecoder, encode
from hal.streams import ByteStream, read_available

log = logging.getLogger(__name__)

CommandListener = Callable[[CommandRecord], None]


class ScienceModeRejected(CommandError):
    def __init__(self, command: Command, result: int) -> None:
        self.command = command
        self.result = result
        try:
            why = Result(result).name
        except ValueError:
            why = f"result {result}"
        super().__init__(f"RehaStim 2 rejected {command.name}: {why}")


class ScienceModeLink:
    """The host end of a RehaStim 2's ScienceMode2 link over a byte stream:
    answers the device's Init, sends one command at a time and waits for its
    acknowledgement, and keeps the device's watchdog fed (it stops
    stimulating after about 1.2 s without a packet)."""

    def __init__(
        self,
        stream: ByteStream,
        description: str,
        watchdog_period_s: float = 0.4,
        ack_timeout_s: float = 0.2,
        alive_timeout_s: float = 1.0,
    ) -> None:
        if not 0 < watchdog_period_s <= WATCHDOG_PERIOD_S:
            raise ValueError(f"watchdog period {watchdog_period_s} s: 0–{WATCHDOG_PERIOD_S} s")
        self.stream = stream
        self.description = description
        self.watchdog_period_s = watchdog_period_s
        self.ack_timeout_s = ack_timeout_s
        self.alive_timeout_s = alive_timeout_s
        self.counters = LinkCounters()
        self.connected = threading.Event()
        self.device_mode: StimulationMode | None = None
        self._decoder = PacketDecoder()
        self._tx_lock = threading.Lock()
        self._cmd_lock = threading.Lock()
        self._number = 0
        self._waiting: Command | None = None
        self._answer: Packet | None = None
        self._answered = threading.Event()
        self._last_rx_s: float | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._command_listeners: list[CommandListener] = []
        self._command_guard = GuardLog(log, "a RehaStim 2 command listener")
        self._rx_guard = GuardLog(log, "reading the RehaStim 2's port")
        self._error_listeners: list[Callable[[int], None]] = []
        self._init_listeners: list[Callable[[], None]] = []

    # ----------------------------------------------------------------- life
    def start(self) -> ScienceModeLink:
        for target, name in ((self._rx_loop, "sm2-rx"), (self._keepalive_loop, "sm2-watchdog")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def wait_connected(self, timeout_s: float) -> None:
        if not self.connected.wait(timeout_s):
            raise DeviceLost(f"no Init from a RehaStim 2 on {self.description} in {timeout_s:g} s")

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=1.0)
        self.stream.close()

    @property
    def device_alive(self) -> bool:
        last = self._last_rx_s
        return (
            self.connected.is_set()
            and last is not None
            and time.monotonic() - last < self.alive_timeout_s
        )

    def on_command(self, listener: CommandListener) -> None:
        self._command_listeners.append(listener)

    def on_stimulation_error(self, listener: Callable[[int], None]) -> None:
        self._error_listeners.append(listener)

    def on_init(self, listener: Callable[[], None]) -> None:
        """Told when the device (re)sends Init: it has stopped and forgotten
        the channel list (after a restart or its watchdog)."""
        self._init_listeners.append(listener)

    # ----------------------------------------------------------------- send
    def _send(self, command: Command, data: bytes = b"", number: int | None = None) -> None:
        with self._tx_lock:
            if number is None:
                number = self._number
                self._number = (self._number + 1) & 0xFF
            wire = encode(number, int(command), data)
            written = self.stream.write(wire)
        self.counters.bump(Count.PACKETS_TX if written in (None, len(wire)) else Count.TX_DROPPED)

    def send_watchdog(self) -> None:
        self._send(Command.WATCHDOG)

    def send_now(self, command: Command, data: bytes = b"") -> None:
        """Out at once, not behind a command waiting for its ack (the
        emergency stop); its ack, if any, is counted as unexpected."""
        self._send(command, data)

    def command(self, command: Command, data: bytes = b"") -> Packet:
        """Send and wait for the ack; the ack's data after the result byte is returned."""
        with self._cmd_lock:
            sent_ns = time.monotonic_ns()
            self._answered.clear()
            self._answer = None
            self._waiting = ACK_OF[command]
            self._send(command, data)
            got = self._answered.wait(self.ack_timeout_s)
            self._waiting = None
            answer = self._answer
        if not got or answer is None:
            self.counters.bump(Count.ACK_TIMEOUTS)
            self._tell(command, data, sent_ns, "timeout", "")
            raise CommandTimeout(
                f"no answer to {command.name} from the RehaStim 2 in {self.ack_timeout_s:g} s"
            )
        if answer.command == Command.UNKNOWN_COMMAND:
            self._tell(command, data, sent_ns, "nack", "UNKNOWN_COMMAND")
            raise ScienceModeRejected(command, 0x100)
        result = signed(answer.data[0]) if answer.data else int(Result.TRANSFER_ERROR)
        if result != Result.OK:
            self.counters.bump(Count.NACKS)
            self._tell(command, data, sent_ns, "nack", _result_name(result))
            raise ScienceModeRejected(command, result)
        self._tell(command, data, sent_ns, "ack", "ACK")
        return answer

    def _tell(self, command: Command, data: bytes, sent_ns: int, outcome: str, code: str) -> None:
        record = CommandRecord(
            command.name,
            {f"byte{i}": b for i, b in enumerate(data)},
            -1,
            outcome,
            code,
            "",
            sent_ns,
            time.monotonic_ns(),
        )
        for listener in list(self._command_listeners):
            try:
                listener(record)
            except Exception:
                self.counters.bump(Count.COMMAND_LISTENER_ERRORS)
                self._command_guard.failed()

    # -------------------------------------------------------------- receive
    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            try:
                chunk = read_available(self.stream)
            except OSError:
                self.counters.bump(Count.RX_ERRORS)
                self._rx_guard.failed()
                time.sleep(0.01)
                continue
            if not chunk:
                continue
            for packet in self._decoder.feed(chunk):
                self._on_packet(packet)
            for kind, n in self._decoder.counters.items():
                if kind is not Count.PACKETS_RX and n:
                    self.counters.bump(kind, n)
            self._decoder.counters.clear()

    def _on_packet(self, packet: Packet) -> None:
        self._last_rx_s = time.monotonic()
        self.counters.bump(Count.PACKETS_RX)
        if packet.command == Command.INIT:
            version = packet.data[0] if packet.data else -1
            was_connected = self.connected.is_set()
            self.connected.clear()
            self.device_mode = None
            ok = version == PROTOCOL_VERSION
            result = Result.OK if ok else Result.VERSION_MISMATCH
            self._send(Command.INIT_ACK, bytes((unsigned(result),)), number=packet.number)
            if not ok:
                self.counters.bump(Count.VERSION_MISMATCH)
                return
            self.counters.bump(Count.INITS)
            self.connected.set()
            if was_connected:
                for init_listener in list(self._init_listeners):
                    init_listener()
            return
        if packet.command == Command.STIMULATION_ERROR:
            code = signed(packet.data[0]) if packet.data else 0
            self.counters.bump(Count.STIMULATION_ERRORS)
            self.device_mode = StimulationMode.START
            for listener in list(self._error_listeners):
                listener(code)
            return
        if (
            packet.command == Command.GET_STIMULATION_MODE_ACK
            and len(packet.data) >= 2
            and packet.data[0] == 0
            and member_or_none(StimulationMode, packet.data[1]) is not None
        ):
            self.device_mode = StimulationMode(packet.data[1])
        waiting = self._waiting
        if waiting is not None and packet.command in (waiting, Command.UNKNOWN_COMMAND):
            self._answer = packet
            self._answered.set()
        elif packet.command != Command.GET_STIMULATION_MODE_ACK:
            self.counters.bump(Count.UNEXPECTED_PACKETS)

    def require_liveness(self, max_age_s: float | None) -> None:
        """Feed the device's watchdog only while ``prove_alive`` comes within
        ``max_age_s`` (None: always): a stalled host loop lets it stop."""
        self._proof_ns = time.monotonic_ns()
        self._liveness_ns = None if max_age_s is None else int(max_age_s * 1e9)

    def prove_alive(self) -> None:
        self._proof_ns = time.monotonic_ns()

    _liveness_ns: int | None = None
    _proof_ns: int = 0

    def _keepalive_loop(self) -> None:
        while not self._stop.wait(self.watchdog_period_s):
            if not self.connected.is_set():
                continue
            liveness = self._liveness_ns
            if liveness is not None and time.monotonic_ns() - self._proof_ns > liveness:
                self.counters.bump(Count.WATCHDOG_WITHHELD)
                continue
            self.send_watchdog()
            # Liveness and the device's mode, without queueing behind a
            # command in progress (that command's ack proves liveness too).
            if self._cmd_lock.acquire(blocking=False):
                self._cmd_lock.release()
                try:
                    self.command(Command.GET_STIMULATION_MODE)
                except CommandError:
                    self.counters.bump(Count.MODE_PROBE_FAILURES)


def _result_name(result: int) -> str:
    try:
        return Result(result).name
    except ValueError:
        return f"RESULT_{result}"
