"""Runs the firmware against a transport and a clock, in a thread of its own.

The device clock is its own monotonic microsecond counter from power-on,
unrelated to the host's clock, as on real hardware. An exception in the
firmware acts like a watchdog reset: the firmware restarts from its
non-volatile store (DISARMED, every output 0, the reason reported) and the
device keeps answering, as a real one would after its watchdog fired.

Input can never starve the stimulation (issue 25, item 3): each iteration
of the loop runs the tick first (pulses, safety timers, status), then a
bounded amount of link work (``RX_BYTES_PER_TICK`` bytes read and decoded,
``RX_FRAMES_PER_TICK`` frames handed to the firmware); frames decoded beyond
that are dropped and counted (``rx_over_budget``), bytes beyond it stay in
the OS buffer until the next tick, and a loop whose budget was spent waits
out the rest of its millisecond instead of spinning. A byte flood, garbage
or valid frames, at a line's full rate or a pty's, moves no pulse by more
than one iteration (bench/link_flood.py, docs/reliability.md)."""

from __future__ import annotations

import json
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from typing import IO, TYPE_CHECKING

from hal.counters import Count
from hal.device_time import DeviceTimeUnwrapper
from hal.entropy import SYSTEM_ENTROPY, Entropy
from hal.framing import MAX_WIRE_BYTES, FrameReceiver
from hal.guard_log import GuardLog
from hal.latency_trace import mark
from hal.link_clock import sleep_on
from hal.profile import SERIAL_BAUDRATES, HardwareProfile, default_hardware_profile
from hal.protocol import Control, DeviceState, Handle, Mode, ResetReason, Role
from hal.transport import Frame, FrameTransport
from hal.walker import WalkerScript
from sim.battery import Pack
from sim.daq_tap import DaqTap
from sim.device.context import HardwareContext
from sim.device.data import Tx
from sim.device.firmware import Firmware, Outgoing
from sim.emg_device import DeviceEmg
from sim.handle_cells import HandleLoadCells
from sim.nv_store import MemoryStore
from sim.plant_bank import PlantBank
from sim.pty_link import nonblocking_reader
from sim.walker_units import ScriptPlayer

if TYPE_CHECKING:
    from sim.standing_model import DeviceStanding

log = logging.getLogger(__name__)

# The loop's idle wait for input: one nominal tick (sim.kernel.NOMINAL_TICK_US),
# cut short by input and by the next pulse due, so a pulse leaves within the
# loop's wake-up latency of its time, not within a tick of it.
POLL_S = 0.001
SENT_TWICE = frozenset({"WalkerInput"})

# The link's budget per loop iteration (a "tick", nominally 1 ms: the poll
# plus the tick's own work), chosen from the fastest line a hardware profile
# allows: serial at 1 Mbaud 8N1 (hal.profile.SERIAL_BAUDRATES) carries
# LINE_BYTES_PER_MS bytes a millisecond, 5.6 protocol frames of
# MAX_WIRE_BYTES (18); CAN at 1 Mbit/s about 7.4 frames.
LINE_BYTES_PER_MS = max(SERIAL_BAUDRATES) // 10 // 1000
# 2.5 ms of a saturated 1 Mbaud line: the device keeps up with a full real
# line even while an iteration takes 2.5 times its nominal length (so no
# real line ever backs up), and decoding it costs at most ~0.3 ms (1.0-1.2 us
# a byte for the worst input, measured on the 2-core machine). Beyond it the
# bytes wait in the OS buffer: a pty or a socket, faster than any line, is
# slowed to this rate (2.5 x the line) by back-pressure.
RX_BYTES_PER_TICK = 256
# Every protocol-size frame those bytes can hold (256 // 18 = 14), so no
# frame of the protocol's size is ever dropped for the budget while the line
# is within it, and 2 ms of a 1 Mbit/s CAN bus. Handing one to the firmware
# costs ~10 us when it is rejected (a flood: replayed, foreign, another
# session's), 50-100 us when it applies (only the session's owner can send
# those, one at a time behind its ack). Shorter frames (valid framing,
# payloads the protocol never uses) fit more per byte: those beyond the
# budget are dropped and counted.
RX_FRAMES_PER_TICK = 16
# Frames taken from the transport per tick, handed or dropped: every frame
# RX_BYTES_PER_TICK can decode (256 // 9 + 1 = 29) and the bound for
# transports without a byte budget (CAN: the rest waits in the bus's queue).
RX_PULLS_PER_TICK = 2 * RX_FRAMES_PER_TICK
# A loop whose link budget was spent (input left waiting) sleeps out the rest
# of its iteration (to the next pulse at most): a flood costs the device a
# bounded share of its CPU, and the tick keeps its 1 ms pace.
TICK_S = POLL_S
# How the loop waits for input on a pty (a stream on a descriptor): sleeps
# of at most this long between non-blocking reads, never select() or
# FIONREAD, which on a pty wait in the kernel for its tty flush worker and
# so for whatever holds that worker's CPU (measured: 65 and 100 ms on the
# shared machine; hal.framing.FrameReceiver, sim.pty_link). A sleep ends on
# time; a byte waits at most this much longer than with select.
RX_POLL_S = 0.00025
# The same wait on a device that can stimulate nothing (disarmed) and has
# heard nothing for QUIET_US (under the host's 50 ms heartbeat period, so
# a seated session is quiet between its heartbeats): one look a tick
# instead of four. Each look is
# a wake-up (~40 us of CPU with the tick's share): an idle device spent 19 %
# of a core on them, which every device process of a test suite, a bench and
# a console paid whether or not anyone was talking to it. The first frame
# after a quiet spell then waits up to a tick (as a UART's frame waits for
# the firmware's next tick); an armed device, and one in a burst of commands
# (a session's set-up, a round-trip bench), keep the 0.25 ms look.
RX_QUIET_POLL_S = 0.001
QUIET_US = 20_000
# At most one log line (and one firmware log entry) this often about input
# over budget, with the counts of the interval: a flood must not log a line
# per frame.
OVERLOAD_LOG_US = 1_000_000

assert RX_BYTES_PER_TICK >= 2 * LINE_BYTES_PER_MS * TICK_S * 1000
assert RX_FRAMES_PER_TICK * MAX_WIRE_BYTES >= RX_BYTES_PER_TICK


def stream_receivers(transport: object) -> list[FrameReceiver]:
    """The byte-stream receivers inside ``transport`` (through wrappers that
    keep theirs in ``inner``): each a bounded ``FrameReceiver`` that takes
    the loop's per-tick byte allowance."""
    found: list[FrameReceiver] = []
    node: object | None = transport
    seen: set[int] = set()
    while node is not None and id(node) not in seen:
        seen.add(id(node))
        rx = getattr(node, "receiver", None)
        if isinstance(rx, FrameReceiver):
            found.append(rx)
        node = getattr(node, "inner", None)
    return found


class DeviceRunner:
    def __init__(
        self,
        transport: FrameTransport,
        profile: HardwareProfile | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        plants: PlantBank | None = None,
        store: MemoryStore | None = None,
        battery: Pack | None = None,
        entropy: Entropy = SYSTEM_ENTROPY,
    ) -> None:
        """``entropy``: the device's random source (its challenges); a
        simulated-time test passes a seeded one (hal/entropy.py)."""
        self.transport = transport
        self.profile = profile or default_hardware_profile()
        self.store = store if store is not None else MemoryStore()
        # The pack is hardware: it keeps its charge across firmware restarts.
        self.battery = battery if battery is not None else Pack()
        # The hardware outlives every firmware restart: store, pack, fault
        # settings, counters (the bench keeps counting across resets), log sink.
        self.context = HardwareContext(
            self.profile,
            self.store,
            self.battery,
            # By the transport's kind, not its class: an SLCAN adapter's
            # device is on a CAN bus too (and python-can stays unimported
            # by a serial device).
            link_kind="can" if getattr(transport, "kind", "serial") == "can" else "serial",
            entropy=entropy,
        )
        self.firmware = Firmware(context=self.context)
        self.faults = self.context.faults
        self.restarts = 0
        self._clock_ns = clock_ns
        self._t0_ns = clock_ns()
        self._lock = threading.Lock()
        self._injected: queue.SimpleQueue[Callable[[int], list[Tx]]] = queue.SimpleQueue()
        self._script: ScriptPlayer | None = None  # the handle units' script, if any
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.loop_errors = 0
        self.plants = plants
        self.fault: Exception | None = None
        # Made now, not at the first tick: its knee compiles on creation.
        self.standing: DeviceStanding | None = None
        if plants is not None:
            # Imported only for a device with a plant: the knee's numba is
            # 0.2 s of CPU at import, which no plain device needs.
            from sim.standing_model import StandingModel

            self.standing = StandingModel(plants)
        # Load cells in the walker's handle units (None: units without
        # cells, or none plugged in: no HandleLoad is sent).
        self.handle_cells: HandleLoadCells | None = None
        # Who gets the plant's forces as they are logged (sim.plant_feed):
        # called on the device's thread, so each must return at once.
        self.plant_force_listeners: list[Callable[[int, dict[int, float]], None]] = []
        self._plant_guard = GuardLog(log, "a plant force listener")
        self._pulse_clock = DeviceTimeUnwrapper()
        self.emg = DeviceEmg(self.firmware, plants)
        self.daq: DaqTap | None = None  # a bench's capture of the outputs
        self._receivers = stream_receivers(transport)
        self._polled: list[FrameReceiver] = []
        for rx in self._receivers:
            read_nowait = nonblocking_reader(rx.stream)
            if read_nowait is not None:
                rx.read_nowait, rx.poll_s = read_nowait, RX_POLL_S
                self._polled.append(rx)
        self._heard_us = 0  # the last time a frame came in (QUIET_US)
        self._estop_id = self.firmware.catalog.frame_id("EmergencyStop")
        self._tick_now_us = 0
        # The standing model's role names, by the channels' roles (``_stand``).
        self._roles_of: tuple[tuple[tuple[int, Role], ...], dict[str, int]] = ((), {})
        # Pulse lateness: a pulse leaves at the tick that finds it due; how
        # far after its scheduled time (the loop's lateness as the patient
        # feels it), the largest since start and in the current log window.
        self.max_pulse_late_us = 0
        self._window_late_us = 0
        self._window_dropped = 0
        self._window_backlog = 0
        self._overload_logged_us: int | None = None

    @property
    def counters(self) -> dict[str, int]:
        merged = self.transport.counters.snapshot()
        for key, value in (*self.firmware.counts.items(), *self.emg.counts.items()):
            merged[key] = merged.get(key, 0) + value
        return merged

    def now_us(self) -> int:
        return (self._clock_ns() - self._t0_ns) // 1000

    def start(self) -> DeviceRunner:
        self._thread = threading.Thread(target=self._run, name="virtual-stimulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def close(self) -> None:
        self.stop()
        self.transport.close()

    def run_forever(self) -> None:
        self._run()

    # Thread-safe injection of device-side events (walker handles, the
    # device's own stop button), applied by the device loop.
    def inject_walker(self, handle: Handle, control: Control, pressed: bool) -> None:
        self._injected.put(lambda now: [self.firmware.walker_event(handle, control, pressed, now)])

    def _stand(self, now: int) -> None:
        """The standing model every tick (it runs its own periods, so the
        handle loads sent every 20 ms are never more than one period old)."""
        if self.standing is None:
            return
        fw = self.firmware
        assigned = tuple((c, ch.role) for c, ch in fw.channels.items())
        if assigned != self._roles_of[0]:
            # Named again only when the channels' roles changed (a new
            # configuration): not every tick of a stand.
            roles = {role.name.lower(): c for c, role in assigned if role is not Role.NONE}
            self._roles_of = (assigned, roles)
        roles = dict(self._roles_of[1])
        outputs_on = fw.state in (
            DeviceState.ARMED,
            DeviceState.FALLBACK_HOLD,
            DeviceState.FALLBACK_RAMP,
        )
        self.standing.step(now, fw.phase.name, roles, outputs_on)

    def _log_forces(self, now: int) -> None:
        """Bench record of what the simulated patient does (every 100 ms)."""
        if self.plants is None or now - getattr(self, "_forces_logged_us", -(10**9)) < 100_000:
            return
        self._forces_logged_us = now
        fw = self.firmware
        if self.standing is None:
            return
        force_n = {c: round(self.plants.force_n(c), 1) for c in self.plants.plants}
        forces = {f"ch{c}": f for c, f in force_n.items()}
        fw.log_event(now, "plant_force_n", **forces, **self.standing.snapshot())
        for listener in list(self.plant_force_listeners):
            try:
                listener(now, force_n)
            except Exception:
                self._plant_guard.failed()  # a listener's bug never stops the device

    def _send_handle_loads(self, now: int) -> None:
        """HandleLoad every 20 ms from the cells standing on the device's
        standing model; nothing in local mode (no controller there reads
        it) or with nothing to stand on."""
        cells, standing = self.handle_cells, self.standing
        if cells is None or standing is None or self.firmware.mode is Mode.LOCAL:
            return
        signals = cells.sample(now, standing)
        if signals is not None:
            self._send([self.firmware.seal("HandleLoad", signals)])

    def log_to(self, path: str) -> IO[str]:
        """Append the firmware's log to ``path`` as JSON lines, each flushed as
        it happens (a kill -9 loses at most a partial last line)."""
        log_file = open(path, "a", buffering=1)  # noqa: SIM115 - closed by the owner
        self.context.log_sink = lambda e: log_file.write(
            json.dumps({"t_us": e.t_us, "event": e.event, **e.detail}) + "\n"
        )
        return log_file

    def play_walker_script(self, script: WalkerScript) -> None:
        """The handle units press the script's controls, timed from the
        first Arm the device accepts (so the host has set everything up)."""
        self._script = ScriptPlayer(script)

    def _script_due(self, now: int) -> list[Tx]:
        if self._script is None:
            return []
        out: list[Tx] = []
        for edge in self._script.due(now, self.firmware.state is DeviceState.ARMED):
            if edge.pressed:
                mark("dev_press")
            out.append(self.firmware.walker_event(edge.handle, edge.control, edge.pressed, now))
        return out

    def press_pairing_button(self) -> None:
        """The device's pairing button: it takes a pairing key for 30 s
        (``fes pair``; sim/device/pairing.py)."""

        def press(now: int) -> list[Tx]:
            self.firmware.press_pairing_button(now)
            return []

        self._injected.put(press)

    def press_estop_button(self) -> None:
        def press(now: int) -> list[Tx]:
            self.firmware.press_device_estop(now)
            return []

        self._injected.put(press)

    def _seal(self, outgoing: list[Outgoing]) -> list[Tx]:
        return [self.firmware.seal(name, signals) for name, signals in outgoing]

    def _send(self, outgoing: list[Tx]) -> None:
        if not outgoing:
            return  # most of a tick's calls
        frames: list[Frame] = []
        for tx in outgoing:
            name, signals = tx.name, tx.signals
            if name == "PulseSync":
                ch = int(signals["channel"])
                pulse = (
                    ch,
                    self._pulse_clock.unwrap(int(signals["device_time_us"])),
                    float(signals["current_ma"]),
                    float(self.firmware.channels[ch].pulse_width_us),
                )
                late = self._tick_now_us - pulse[1]
                if late > self._window_late_us:
                    self._window_late_us = late
                    self.max_pulse_late_us = max(self.max_pulse_late_us, late)
                if self.plants is not None:
                    self.plants.on_pulse(*pulse)
                if self.daq is not None:
                    self.daq.on_pulse(*pulse)
                self.emg.on_pulse(*pulse)
            for _ in range(2 if name in SENT_TWICE else 1):
                # A press is an event, not a state the next status repeats:
                # a second copy with the same alive counter costs one frame,
                # and the host drops it as a duplicate unless the first was
                # lost (fault campaigns: a lost press was a lost step).
                frames.append(tx.frame)
                if tx.tag_frame is not None:
                    # Right after its frame: the host holds the frame for it.
                    frames.append(tx.tag_frame)
        # One write for a tick's frames where the line takes it (a frame and
        # its tag arrive together: hal.transport.SerialFrameTransport).
        send_frames = getattr(self.transport, "send_frames", None)
        if send_frames is not None and len(frames) > 1:
            send_frames(frames)
        else:
            for frame in frames:
                self.transport.send(*frame)
        if frames:
            mark("dev_tx", frames[0][0])

    def _deliver_unreported(self) -> None:
        fw = self.firmware
        for ch, t_us, current_ma in fw.unreported_pulses:
            pulse = (ch, t_us, current_ma, float(fw.channels[ch].pulse_width_us))
            if self.plants is not None:
                self.plants.on_pulse(*pulse)
            if self.daq is not None:
                self.daq.on_pulse(*pulse)
            self.emg.on_pulse(*pulse)
        fw.unreported_pulses.clear()

    def _handle(self, frame_id: int, data: bytes) -> None:
        mark("dev_rx", frame_id)
        with self._lock:
            self._send(self.firmware.receive_frame(frame_id, data, self.now_us()))
        mark("dev_handled", frame_id)

    def restart(self, reason: ResetReason) -> None:
        """A device reset: the firmware starts again from its store, as after
        power-on (DISARMED, no session, outputs 0), and reports ``reason``."""
        with self._lock:
            self.firmware = self.firmware.restart(reason)
            self.emg.fw = self.firmware
            self.restarts += 1
            self.firmware.log_event(self.now_us(), "device_reset", reason=reason.name)

    def step(self, wait_s: float = 0.0) -> bool:
        """One iteration of the device loop: the tick first (injected events,
        the walker script, pulses, safety timers, status, plants, EMG), then
        the link's bounded work, waiting up to ``wait_s`` for input when
        there is none. True when the link budget was spent (input may be
        left waiting). Tests drive this with an injected clock."""
        self._tick()
        # No wait asked (a simulated clock's step): no look at the pulses.
        wait_s = wait_s if wait_s <= 0 else min(wait_s, self._until_next_pulse_s())
        return self._service_link(wait_s)

    def next_pulse_in_s(self) -> float:
        """Seconds until the next pulse is due (0: due; inf: none): how far
        a simulated-time driver may move the clock before the next step."""
        return self._until_next_pulse_s()

    def next_due_in_s(self) -> float:
        """Seconds until the firmware next has timed work that leaves the
        device (a pulse, its status round, the EMG timebase and samples),
        inf if none: how far a simulated-time driver may jump when no
        input waits (its other timers run on ticks it bounds itself)."""
        fw = self.firmware
        now = self.now_us()
        due_us = fw.status.next_status_us
        if fw.emg_mask:
            due_us = min(due_us, fw.status.next_timebase_us, self.emg.next_due_us())
        return min(self._until_next_pulse_s(), max(0.0, (due_us - now) / 1e6))

    def input_waiting(self) -> bool:
        """Frames on the transport the device has not read (True when the
        transport cannot say): the next step should come at once."""
        pending = getattr(self.transport, "pending", None)
        return True if pending is None else bool(pending())

    def _until_next_pulse_s(self) -> float:
        """Seconds until the firmware's next pulse is due (0 if it is)."""
        soonest: int | None = None
        for ch in self.firmware.channels.values():
            due = ch.next_pulse_us
            if due is not None and (soonest is None or due < soonest):
                soonest = due
        if soonest is None:
            return math.inf
        return max(0.0, (soonest - self.now_us()) / 1e6)

    def _tick(self) -> None:
        with self._lock:
            while not self._injected.empty():
                self._send(self._injected.get_nowait()(self.now_us()))
            # One clock reading for the tick and the plants: a later
            # reading for the plants would move them past pulses that
            # the next tick still has to emit.
            now = self.now_us()
            self._tick_now_us = now
            self._send(self._script_due(now))
            out = self.firmware.tick(now)
            self._deliver_unreported()  # older than the tick's reported pulses
            self._send(out)
            if self.plants is not None:
                self.plants.advance(now)
                self._stand(now)
                self._log_forces(now)
            self._send_handle_loads(now)
            if self.daq is not None:
                self.daq.advance(now)
            self._send(self._seal(self.emg.produce(now)))

    def _service_link(self, wait_s: float) -> bool:
        """At most RX_PULLS_PER_TICK frames from the transport (its byte
        receivers granted RX_BYTES_PER_TICK), at most RX_FRAMES_PER_TICK of
        them handed to the firmware; the rest dropped and counted. An
        EmergencyStop is never dropped (it is one of the pulls, so this
        stays bounded)."""
        for rx in self._receivers:
            rx.grant(RX_BYTES_PER_TICK)
        if self._polled:
            poll_s = RX_POLL_S if self._listening() else RX_QUIET_POLL_S
            for rx in self._polled:
                rx.poll_s = poll_s
        pulls = handed = dropped = 0
        timeout = wait_s
        while pulls < RX_PULLS_PER_TICK:
            frame = self.transport.recv(timeout)
            timeout = 0.0
            if frame is None:
                break
            pulls += 1
            self._heard_us = self._tick_now_us
            if handed < RX_FRAMES_PER_TICK or frame[0] == self._estop_id:
                self._handle(*frame)
                handed += 1
            else:
                dropped += 1
        spent = dropped > 0 or pulls >= RX_PULLS_PER_TICK or any(rx.spent for rx in self._receivers)
        if dropped:
            # The firmware counts them, so the host sees them (REJECTED_FRAMES).
            with self._lock:
                self.firmware.link_dropped(dropped)
        if spent:
            self.transport.counters.bump(Count.RX_BACKLOG_TICKS)
        self._note_overload(dropped, spent)
        return spent

    def _listening(self) -> bool:
        """Look for input at the fast rate (RX_POLL_S): the device is armed
        (it may be stimulating: every frame is the patient's) or it heard a
        frame within QUIET_US."""
        if self.firmware.state is not DeviceState.DISARMED:
            return True
        return self._tick_now_us - self._heard_us < QUIET_US

    def _note_overload(self, dropped: int, spent: bool) -> None:
        """Rate-limited report of input over budget: the first at once, then
        one line per OVERLOAD_LOG_US with the interval's counts (and one more
        when a flood has ended, with its last counts)."""
        self._window_dropped += dropped
        self._window_backlog += int(spent)
        if not (self._window_dropped or self._window_backlog):
            self._window_late_us = 0
            return
        now = self._tick_now_us
        last = self._overload_logged_us
        if last is not None and now - last < OVERLOAD_LOG_US:
            return
        since_ms = 0 if last is None else (now - last) // 1000
        # Dropped frames are a warning; input merely left waiting for the
        # next tick (a burst faster than any line: back-pressure) is not.
        log.log(
            logging.WARNING if self._window_dropped else logging.INFO,
            "link input over budget: %d frames dropped, %d ticks left input waiting "
            "(in %d ms; pulses at most %d us late); %d dropped since start",
            self._window_dropped,
            self._window_backlog,
            since_ms,
            self._window_late_us,
            self.firmware.counts.get("rx_over_budget", 0),
        )
        with self._lock:
            self.firmware.log_event(
                now,
                "link_over_budget",
                dropped=self._window_dropped,
                backlog_ticks=self._window_backlog,
                window_ms=since_ms,
                max_pulse_late_us=self._window_late_us,
            )
        self._overload_logged_us = now
        self._window_dropped = self._window_backlog = self._window_late_us = 0

    def _run(self) -> None:
        # Its pauses are on the runner's clock (the wall clock unless one was
        # injected); a simulated-time driver never runs this loop, it calls
        # ``step`` itself (stimulator/runtime/sim_time.py), so it never sleeps at all.
        while not self._stop.is_set():
            # A pulse due within the next tick: this tick waits for it, so
            # whatever work is due now (the status round: the costliest
            # tick) comes after that pulse in the same tick, not before it.
            soon = self._until_next_pulse_s()
            if 0 < soon < TICK_S:
                sleep_on(self._clock_ns, soon)
            started = self._clock_ns()
            try:
                spent = self.step(POLL_S)
            except OSError:
                if self._stop.is_set():
                    return
                self.loop_errors += 1
                sleep_on(self._clock_ns, 0.01)
                continue
            except Exception as exc:
                # A firmware bug: the watchdog resets the device (outputs off,
                # restart from the store, the reason reported); the cause is
                # kept for whoever looks.
                self.fault = exc
                self.restart(ResetReason.WATCHDOG)
                continue
            if spent:
                elapsed_s = (self._clock_ns() - started) / 1e9
                rest = min(TICK_S - elapsed_s, self._until_next_pulse_s())
                if rest > 0:
                    sleep_on(self._clock_ns, rest)
