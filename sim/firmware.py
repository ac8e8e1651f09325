"""The virtual stimulator's firmware (protocol 2): every rule a real device must
enforce on its own, whatever the host sends. Pure logic, bytes in and bytes
out: frames come in through ``receive_frame`` with the device time, sealed
frames go out from it and from ``tick``; ``sim.device_runner`` binds it to a
clock and a transport.

It holds the patient's safety configuration in its non-volatile store and
enforces it through ``sim.kernel`` on every command and every tick; it binds
every command and heartbeat to the session its challenge opened
(``sim.device_session``); it answers every command with an ACK or a NACK
naming the field, and a NACKed command changes nothing. Power-on state:
DISARMED, STANDBY, no session, every output 0, the stored configuration
loaded (or its fault reported), the reason for the restart reported.

Local mode (issue 18): a programme stored in a program slot (store regions
1..8, ``hal.program_image``) runs on the walker handle units plugged into the
device (``sim.program_executor``), under the same kernel; a host then only
monitors and can stop. The battery pack (``sim.battery``) is drained by what
the outputs deliver and by the electronics; a stand-up it cannot finish is
refused, and below its critical level a standing patient is sat down by the
device before the pack browns out."""

from __future__ import annotations

import contextlib
import logging
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from hal import hardware_limits as hw
from hal.catalog import Catalog, Decoded, load_catalog
from hal.crc import crc32c
from hal.e2e import Freshness, intact
from hal.emg_link import LinkKind, stream_problem, suppressor_problem
from hal.profile import HardwareProfile
from hal.program_image import MAX_PROGRAM_BYTES, SLOT_COUNT, ProgramImage, listed_crc
from hal.program_image import from_bytes as image_from_bytes
from hal.program_image import problems as image_problems
from hal.protocol import (
    HOST_TO_DEVICE,
    PROTOCOL_VERSION,
    RESET_CONFIRM,
    BatteryLevel,
    ConfigState,
    Control,
    DeviceState,
    ErrorFlag,
    EStopSource,
    Handle,
    Mode,
    NackCode,
    NackField,
    Phase,
    ProgramActivity,
    Region,
    ResetReason,
    Role,
    SlotState,
)
from hal.safety_config import (
    MAX_IMAGE_BYTES,
    ChannelSafety,
    ImageError,
    Problem,
    SafetyConfig,
    from_bytes,
    problems,
)
from hal.sequence import Verdict
from hal.swing_ledger import SwingLedger
from hal.walker_core import ProgramKind
from sim import kernel
from sim.battery import LOW_PCT, Pack
from sim.device_session import (
    COMMAND_STREAM,
    HEARTBEAT_STREAM,
    Challenge,
    DeviceSession,
    StoredCommand,
    new_challenge,
)
from sim.kernel import Nack, Setting
from sim.nv_store import MemoryStore, StoreHealth
from sim.program_executor import LocalExecutor

Outgoing = tuple[str, dict[str, float | int]]
log = logging.getLogger(__name__)

CATCH_UP_LIMIT_US = 500_000
EMG_TIMEBASE_PERIOD_US = 1_000_000
# Frame ids in the command range: an unknown one from the session owner is
# answered UNSUPPORTED instead of vanishing.
COMMAND_ID_RANGE = range(0x100, 0x180)
# Where the device keeps its mode and selected slot (not writable by a host:
# the protocol's region field has 4 bits).
SELECTION_REGION = 16
# Where the device keeps its e-stop latch, so that a reset (watchdog,
# brown-out) or a power cycle does not forget a stop (issue 25, item 7): one
# byte 1 (latched) or 0, the source and whether the owner sent it. Anything
# else read there is taken as latched: a latch is never guessed away.
LATCH_REGION = 17
# What a host may still send in local mode: it monitors and can stop; every
# command that would drive or reconfigure the outputs is refused.
LOCAL_MODE_ALLOWED = frozenset(
    {
        "CloseSession",
        "ResetEmergencyStop",
        "SelectProgram",
        "ListSlots",
        "SetEmgStream",
        "SetSuppressor",
    }
)
# Battery rules (docs/battery.md). A stand-up needs the charge to stand this
# long and still sit down; the longest stand-up ramp a programme may have is
# 10 s, and a stand-up worth making gives at least a minute upright.
STAND_UP_BUDGET_S = 10.0 + 60.0
# The critical level: twice what the sit-down at the standing load needs,
# and never below this share of the pack (coulomb counting drifts).
SIT_DOWN_RESERVE_FACTOR = 2.0
CRITICAL_FLOOR_PCT = 3.0
# A battery sit-down lands any swing (double stance this long) before the ramp.
BATTERY_SIT_GRACE_MS = 500


@dataclass(frozen=True, slots=True)
class Tx:
    """One sealed frame to send, with what it says (for logs and the bench)."""

    name: str
    signals: Mapping[str, float | int]
    frame: tuple[int, bytes]


@dataclass
class ChannelState:
    channel: int
    target_ma: float = 0.0  # the accepted demand
    output_ma: float = 0.0  # what the output stage delivers now (slewed)
    pulse_width_us: int = 200
    frequency_hz: float = 20.0
    offset_us: int = 0
    next_pulse_us: int | None = None
    last_pulse_us: int | None = None  # the last pulse delivered (amplitude > 0)
    safety: ChannelSafety | None = None
    pre_swing_ma: float = 0.0
    # At its stance minimum since it last sat (``kernel.still_stood``): only
    # such a quadriceps may go back to the floor at once (the landing leg).
    stood: bool = False
    ramp_from_ma: float = 0.0  # where a fallback's ramp starts (its hold level)

    @property
    def period_us(self) -> int:
        return round(1e6 / self.frequency_hz)

    @property
    def role(self) -> Role:
        return self.safety.role if self.safety is not None else Role.NONE

    @property
    def ceiling_ma(self) -> float:
        return self.safety.ceiling_ma if self.safety is not None else 0.0


@dataclass(frozen=True)
class LogEntry:
    t_us: int
    event: str
    detail: Mapping[str, float | int | str]


@dataclass
class DeviceFaults:
    """A faulty device, for benches and tests of the host's checks (never
    set in normal use): an output stage that delivers ``output_scale`` times
    the demand on a channel, a link-loss detection ``link_loss_delay_ms``
    late."""

    output_scale: dict[int, float] = field(default_factory=dict)
    link_loss_delay_ms: int = 0


@dataclass
class _Staging:
    region: int
    data: bytearray
    written: set[int] = field(default_factory=set)

    @property
    def chunks(self) -> int:
        return (len(self.data) + 3) // 4


@dataclass
class Firmware:
    profile: HardwareProfile
    store: MemoryStore = field(default_factory=MemoryStore)
    reset_reason: ResetReason = ResetReason.POWER_ON
    catalog: Catalog = field(default_factory=load_catalog)
    channels: dict[int, ChannelState] = field(init=False)
    config: SafetyConfig | None = field(init=False, default=None)
    config_state: ConfigState = field(init=False, default=ConfigState.NONE)
    config_why: str = field(init=False, default="")
    state: DeviceState = DeviceState.DISARMED
    phase: Phase = Phase.STANDBY
    phase_since_us: int = 0
    estop_source: EStopSource = EStopSource.UNSPECIFIED
    estop_by_owner: bool = False
    session: DeviceSession | None = None
    fallback_started_us: int = 0
    # The fallback's own timer: bounded steps, not the clock's difference, so
    # a clock jump or a stalled loop cannot cut its hold short (item 8).
    fallback_elapsed_us: int = 0
    fallback_grace_ms: int = 0
    fallback_ramp_ms: int = 0
    swing_ended_by_device: bool = False
    swings: SwingLedger = field(default_factory=SwingLedger)
    battery: Pack = field(default_factory=Pack)
    train_epoch_us: int = 0
    log: deque[LogEntry] = field(default_factory=lambda: deque(maxlen=200_000))
    log_sink: Callable[[LogEntry], object] | None = None
    counts: dict[str, int] = field(default_factory=dict)
    # (channel, device time, mA) of pulses the output stage gave while the
    # loop stalled (_pulses): the bench's muscles get them, the host does not.
    unreported_pulses: list[tuple[int, int, float]] = field(default_factory=list)
    link_kind: LinkKind = "serial"
    emg_mask: int = 0
    emg_rate_hz: int = 0
    emg_t0_us: int = 0
    emg_stream_id: int = 0  # bumped at each (re)start, so the sampler restarts at index 0
    suppressor_blank_us: int = 1000
    suppressor_end_margin_us: int = 1450
    suppressor_enabled: bool = True
    _sessionless: Freshness = field(default_factory=Freshness)
    _challenge: Challenge | None = None
    _staging: _Staging | None = None
    _next_status_us: int = 0
    _status_round: int = 0
    _last_status_key: tuple[int, ...] | None = None
    _safety_changed: bool = True
    _last_tick_us: int | None = None
    # The device's own time: the caller's clock, except that it never runs
    # backwards (a step back counts as no time). In normal use the two are
    # equal; a clock that jumps back cannot freeze the pulses, the status or
    # the heartbeat timeout (item 8).
    _raw_high_us: int | None = None  # the highest clock reading so far
    _back_ticks: int = 0  # ticks in a row that read the clock below it
    _still_ticks: int = 0  # ticks in a row that read the same time
    _device_us: int = 0
    _step_us: int = 0  # this tick's bounded step (kernel.bounded_step_us)
    _timer_step_us: int = 0  # the fallback timers' bounded step
    _latch_unwritten: bool = False  # latched, but the store has not taken it yet
    _next_timebase_us: int = 0
    _closing: bool = False
    _standby_pending: bool = False
    faults: DeviceFaults = field(default_factory=DeviceFaults)
    # The exhaustive checker's model run (tests/exhaustive_local.py): every
    # rule runs, no frame is packed (nothing leaves a model).
    model_only: bool = False
    mode: Mode = Mode.REMOTE
    executor: LocalExecutor | None = None
    battery_level: BatteryLevel = BatteryLevel.OK
    battery_sit_down: bool = False  # the running fallback is the battery's sit-down
    # The handle units' warning (their LED and buzzer): the battery level they show.
    handle_indicator: BatteryLevel = BatteryLevel.OK
    powered: bool = True  # False after a brown-out, until a restart with a charged pack
    brown_out: bool = False  # set at a brown-out: the runner restarts the device
    local_refusals: int = 0  # demands of the local programme the kernel refused
    _walker_t0_us: int | None = None
    _after_ack: list[Tx] = field(default_factory=list)
    _program_key: tuple[int, ...] | None = None
    _battery_changed: bool = True
    _load_cache: tuple[tuple[object, ...], float] | None = None

    def __post_init__(self) -> None:
        ranges = self.profile.ranges
        self.channels = {
            c: ChannelState(
                c,
                pulse_width_us=max(200, int(ranges.pulse_width.min_us)),
                frequency_hz=max(20.0, ranges.frequency.min_hz),
            )
            for c in range(1, self.profile.channel_count + 1)
        }
        self._load_config()
        self._load_selection()
        self._load_latch()

    # ------------------------------------------------------------------ helpers
    def _count(self, kind: str, n: int = 1) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + n

    def _log(self, now_us: int, event: str, **detail: float | int | str) -> None:
        entry = LogEntry(now_us, event, detail)
        self.log.append(entry)
        if self.log_sink is not None:
            self.log_sink(entry)

    @property
    def battery_pct(self) -> float:
        return self.battery.pct

    @property
    def host_link_ok(self) -> bool:
        return self.session is not None

    @property
    def connected(self) -> bool:
        return self.session is not None

    @property
    def heartbeat_timeout_ms(self) -> int:
        if self.config is not None:
            return self.config.heartbeat_timeout_ms
        return self.profile.link.heartbeat_timeout_ms

    def _channel(self, value: float | int) -> ChannelState:
        ch = self.channels.get(int(value))
        if ch is None:
            raise Nack(NackCode.BAD_CHANNEL, NackField.CHANNEL)
        return ch

    def _targets(self) -> dict[int, float]:
        return {c: ch.target_ma for c, ch in self.channels.items()}

    def _zero_all(self) -> None:
        for ch in self.channels.values():
            ch.target_ma = ch.output_ma = 0.0
            ch.next_pulse_us = ch.last_pulse_us = None
            ch.stood = False

    def _set_phase(self, phase: Phase, now_us: int) -> None:
        if phase is not self.phase:
            if self.phase.swing_side:
                self.swings.end(now_us)
            if phase.swing_side:
                self.swings.start(phase.swing_side, now_us)
            if phase is Phase.STANDBY:
                self.swings.clear()
            self.phase, self.phase_since_us = phase, now_us

    def _power_down(self, state: DeviceState, now_us: int) -> None:
        """Outputs off at once (e-stop, disarm): the program starts from standby."""
        self._standby_pending = False
        self.state = state
        self._zero_all()
        self._set_phase(Phase.STANDBY, now_us)

    # -------------------------------------------------------------- the store
    def _load_config(self) -> None:
        self.config, self.config_why = None, ""
        if self.store.health is StoreHealth.CORRUPT:
            self.config_state, self.config_why = ConfigState.CORRUPT, self.store.why
        else:
            raw = self.store.read(Region.SAFETY_CONFIG)
            if raw is None:
                self.config_state = ConfigState.NONE
            else:
                self._adopt(raw)
        for ch in self.channels.values():
            ch.safety = self.config.channel(ch.channel) if self.config is not None else None
        self._safety_changed = True

    def _adopt(self, raw: bytes) -> None:
        try:
            config = from_bytes(raw)
        except ImageError as exc:
            version = exc.problem.field is NackField.IMAGE_VERSION
            self.config_state = ConfigState.UNSUPPORTED_VERSION if version else ConfigState.INVALID
            self.config_why = str(exc)
            return
        found = problems(config, self.profile.channel_count, self.profile.ranges.current.max_ma)
        if found:
            self.config_state, self.config_why = ConfigState.INVALID, str(found[0])
            return
        self.config, self.config_state = config, ConfigState.VALID

    def _store_config(self, config: SafetyConfig, now_us: int) -> None:
        self.store.write(Region.SAFETY_CONFIG, config.to_bytes())
        self._load_config()
        for ch in self.channels.values():
            ch.target_ma = min(ch.target_ma, ch.ceiling_ma)
            ch.output_ma = min(ch.output_ma, ch.ceiling_ma)
        self._log(now_us, "config_stored", crc=config.crc())

    # ------------------------------------------------------- program slots
    def slot_image(self, slot: int) -> tuple[SlotState, ProgramImage | None, Problem | None]:
        """What slot ``slot`` holds, judged against the configuration stored now."""
        raw = self.store.read(slot)
        if raw is None:
            return SlotState.EMPTY, None, None
        try:
            image = image_from_bytes(raw)
        except ImageError as exc:
            version = exc.problem.field is NackField.IMAGE_VERSION
            state = SlotState.UNSUPPORTED_VERSION if version else SlotState.CORRUPT
            return state, None, exc.problem
        found = self._image_problems(image)
        if found:
            return SlotState.INVALID, image, found[0]
        return SlotState.VALID, image, None

    def _image_problems(self, image: ProgramImage) -> list[Problem]:
        ranges = self.profile.ranges
        return image_problems(
            image,
            self.config if self.config_state is ConfigState.VALID else None,
            self.profile.channel_count,
            (ranges.pulse_width.min_us, ranges.pulse_width.max_us),
            (ranges.frequency.min_hz, ranges.frequency.max_hz),
        )

    def _load_selection(self) -> None:
        """At power-on: back in the mode and slot last selected, DISARMED (the
        first run press arms), if that slot still fits the stored configuration."""
        raw = self.store.read(SELECTION_REGION)
        if raw is None or len(raw) != 2 or raw[0] != Mode.LOCAL:
            return
        slot = raw[1]
        state, image, problem = (
            self.slot_image(slot)
            if 1 <= slot <= SLOT_COUNT
            else (
                SlotState.EMPTY,
                None,
                None,
            )
        )
        if state is not SlotState.VALID or image is None:
            self._log(0, "local_selection_dropped", slot=slot, state=state.name, why=str(problem))
            return
        self._enter_local(slot, image, 0)

    def _enter_local(self, slot: int, image: ProgramImage, now_us: int) -> None:
        ceilings = {c: ch.ceiling_ma for c, ch in self.channels.items()}
        self.mode = Mode.LOCAL
        self.executor = LocalExecutor(slot, image, ceilings)
        self.executor.core.armed = self.state is DeviceState.ARMED
        for rec in image.channels:
            ch = self.channels[rec.channel]
            ch.pulse_width_us, ch.frequency_hz, ch.offset_us = (
                rec.pulse_width_us,
                rec.frequency_hz,
                0,
            )
        self._log(
            now_us, "local_mode", slot=slot, program=image.core.name, kind=image.core.kind.label
        )

    def _load_latch(self) -> None:
        raw = self.store.read(LATCH_REGION)
        if self.store.health is StoreHealth.CORRUPT:
            # A store that cannot be read may hold a latch: never guessed
            # away. Latched, and written again as soon as the store takes it.
            raw, self._latch_unwritten = b"", True
        if raw is None or raw == b"\x00":
            return
        source, by_owner = EStopSource.UNSPECIFIED, False
        if len(raw) == 3 and raw[0] == 1:
            with contextlib.suppress(ValueError):
                source = EStopSource(raw[1])
            by_owner = raw[2] == 1
        self.state, self.estop_source, self.estop_by_owner = DeviceState.ESTOP, source, by_owner
        if self.executor is not None:
            self.executor.core.armed = False
            self.executor.core.emergency_stop(0.0, "e-stop latched before the restart")
        self._log(0, "estop_latch_kept", source=source.name, by_owner=int(by_owner))

    def _persist_latch(self, latched: bool) -> None:
        record = (
            bytes([1, int(self.estop_source) & 0xFF, int(self.estop_by_owner)])
            if latched
            else b"\x00"
        )
        try:
            self.store.write(LATCH_REGION, record)
            self._latch_unwritten = False
        except OSError as exc:
            # The outputs are off already; a store that cannot be written is
            # reported (error flag), retried every tick while latched, and the
            # latch holds in memory meanwhile.
            self._count("store_errors")
            if not self._latch_unwritten:
                log.error("e-stop latch not stored: %s", exc)
            self._latch_unwritten = latched

    def _persist_selection(self) -> None:
        slot = self.executor.slot if self.executor is not None else 0
        self.store.write(SELECTION_REGION, bytes([int(self.mode), slot]))

    # ------------------------------------------------------------ sealing
    def seal(self, name: str, signals: Mapping[str, float | int]) -> Tx:
        """Seal for the owner's session if there is one, else session-less."""
        if self.model_only:
            return Tx(name, signals, (0, b""))
        frame_id, packed = self.catalog.pack(name, signals)
        fresh = self.session.freshness if self.session is not None else self._sessionless
        return Tx(name, signals, (frame_id, fresh.seal(frame_id, packed)))

    def _sealed_sessionless(self, name: str, signals: Mapping[str, float | int]) -> Tx:
        if self.model_only:
            return Tx(name, signals, (0, b""))
        frame_id, packed = self.catalog.pack(name, signals)
        return Tx(name, signals, (frame_id, self._sessionless.seal(frame_id, packed)))

    def _ack(
        self,
        frame_id: int,
        seq: int,
        code: NackCode,
        fld: NackField = NackField.NONE,
        channel: int | None = None,
        sessionless: bool = False,
    ) -> Tx:
        signals = {
            "acked_id": frame_id,
            "acked_seq": seq & 0xFF,
            "code": int(code),
            "detail": int(fld),
            "detail_channel": channel or 0,
        }
        return (
            self._sealed_sessionless("CommandAck", signals)
            if sessionless
            else self.seal("CommandAck", signals)
        )

    # ------------------------------------------------------------ frame entry
    def device_time_us(self, raw_us: int, from_tick: bool = False) -> int:
        """The caller's clock reading as device time (see ``_device_us``).

        Only ticks move it, and only by progress past the highest reading so
        far, so a reading that goes back (one bad tick) counts as no time and
        its return is not counted again. Frames and walker events take the
        time of the last tick plus their lead on its reading, at most
        kernel.MAX_TIMER_STEP_US (stamped early or late, they move nothing).
        A tick that reads the clock back
        is a clock fault, and two in a row re-base it (the clock stays back:
        no time counted for the step). A clock that stops (the same reading
        for FROZEN_TICKS ticks in a row) is a clock fault too; each further
        tick then counts as the loop's nominal period, so the swing end, the
        heartbeat timeout and the fallback's timers still run."""
        high = self._raw_high_us
        if high is None:
            self._raw_high_us = self._device_us = raw_us
            return raw_us
        if not from_tick:
            # Frames and events never move the clock: they take the last
            # tick's time plus how far past its reading they came, at most
            # the longest step a timer takes (a stamp from the future cannot
            # keep a session alive for longer than that).
            return self._device_us + min(max(raw_us - high, 0), kernel.MAX_TIMER_STEP_US)
        if raw_us > high:
            self._device_us += raw_us - high
            self._raw_high_us = raw_us
            if from_tick:
                self._back_ticks = self._still_ticks = 0
        elif from_tick and raw_us < high:
            self._back_ticks += 1
            if self._back_ticks == 1:
                self._clock_fault(raw_us - high)
            else:
                self._raw_high_us = raw_us
        elif from_tick:
            self._still_ticks += 1
            if self._still_ticks == kernel.FROZEN_TICKS:
                self._clock_fault(0)
            if self._still_ticks >= kernel.FROZEN_TICKS:
                self._device_us += kernel.NOMINAL_TICK_US
        return self._device_us

    def link_dropped(self, n: int) -> None:
        """Frames the device loop dropped over its per-tick link budget
        (sim.device_runner): counted, and reported as rejected frames."""
        self._count("rx_over_budget", n)

    def _clock_fault(self, interval_us: int) -> None:
        self._count("clock_faults")
        if self.counts["clock_faults"] & (self.counts["clock_faults"] - 1) == 0:
            # 1st, 2nd, 4th, 8th ...: a loaded machine stalls often, and a
            # log line for each would bury the rest. A clock that went back is
            # a fault of the clock; a long interval is mostly the machine
            # stalling the loop (counted and flagged all the same).
            log.log(
                logging.WARNING if interval_us < 0 else logging.INFO,
                "device clock fault: tick interval %d us (%d so far)",
                interval_us,
                self.counts["clock_faults"],
            )
            self._log(self._device_us, "clock_fault", interval_us=interval_us)

    def receive_frame(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        """One frame that passed the transport's own check."""
        now_us = self.device_time_us(now_us)
        if not self.powered:
            return []
        if len(data) != 8:
            self._count("length_errors")
            return []
        if not self.catalog.is_known(frame_id):
            return self._unknown(frame_id, data, now_us)
        name = self.catalog.name_of(frame_id)
        if name not in HOST_TO_DEVICE:
            self._count("wrong_direction")
            return []
        if name == "EmergencyStop":
            return self._emergency_stop_frame(frame_id, data, now_us)
        if name == "Connect":
            return self._connect(frame_id, data, now_us)
        if name == "SessionOpen":
            return self._session_open(frame_id, data, now_us)
        if name == "HostHeartbeat":
            self._heartbeat(frame_id, data, now_us)
            return []
        return self._command(frame_id, data, now_us)

    def _unknown(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        session = self.session
        if session is not None and frame_id in COMMAND_ID_RANGE:
            check = session.freshness.check(frame_id, data, COMMAND_STREAM)
            if check.verdict is Verdict.NEW:
                self._log(now_us, "nack", command=f"0x{frame_id:03X}", code="UNSUPPORTED")
                return [self._remember(frame_id, data, self._unsupported(frame_id, data))]
        self._count("unknown_ids")
        return []

    def _unsupported(self, frame_id: int, data: bytes) -> Tx:
        self._count("nacks_sent")
        return self._ack(frame_id, data[1], NackCode.UNSUPPORTED, NackField.MESSAGE)

    def _remember(self, frame_id: int, data: bytes, ack: Tx) -> Tx:
        if self.session is not None:
            self.session.last_command = StoredCommand(frame_id, bytes(data), ack.frame)
        return ack

    def _emergency_stop_frame(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        # Honoured whenever intact, from anyone, duplicate or stale: stopping
        # twice is safe, and it never waits behind another command's retries.
        session = self.session
        owner = session is not None and intact(frame_id, data, session.session_id, data[1])
        if not owner and not intact(frame_id, data):
            self._count("e2e_crc_errors")
            return []
        msg = self.catalog.unpack(frame_id, data, data[1], owner)
        raw = int(msg.signals["source"])
        try:
            source = EStopSource(raw)
        except ValueError:
            source = EStopSource.UNSPECIFIED
        self._estop(source, now_us, by_owner=owner)
        return [self._ack(frame_id, data[1], NackCode.ACK, sessionless=not owner)]

    def _connect(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        if not intact(frame_id, data):
            self._count("e2e_crc_errors")
            return []
        msg = self.catalog.unpack(frame_id, data, data[1])
        version = int(msg.signals["protocol_version"])
        if version != PROTOCOL_VERSION:
            self._log(now_us, "nack", command="Connect", code="BAD_VALUE", version=version)
            self._count("nacks_sent")
            return [
                self._ack(
                    frame_id,
                    data[1],
                    NackCode.BAD_VALUE,
                    NackField.PROTOCOL_VERSION,
                    sessionless=True,
                )
            ]
        if self.session is not None:
            self._count("refused_connects")
            return [
                self._ack(
                    frame_id, data[1], NackCode.NOT_OWNER, NackField.MESSAGE, sessionless=True
                )
            ]
        nonce = int(msg.signals["host_nonce"])
        self._challenge = new_challenge(nonce, now_us)
        self._log(now_us, "challenge", host_nonce=nonce)
        return [
            self._sealed_sessionless(
                "SessionChallenge", {"host_nonce": nonce, "challenge": self._challenge.value}
            )
        ]

    def _session_open(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        challenge = int.from_bytes(data[2:6], "little")
        if data[1] != 0 or not intact(frame_id, data, challenge, 0):
            self._count("e2e_crc_errors")
            return []
        msg = self.catalog.unpack(frame_id, data, 0, True)

        def refuse(code: NackCode, fld: NackField) -> list[Tx]:
            self._count("nacks_sent")
            self._log(now_us, "nack", command="SessionOpen", code=code.name, field=fld.name)
            return [self._ack(frame_id, 0, code, fld, sessionless=True)]

        if int(msg.signals["protocol_version"]) != PROTOCOL_VERSION:
            return refuse(NackCode.BAD_VALUE, NackField.PROTOCOL_VERSION)
        if self.session is not None:
            if self.session.session_id == challenge:
                # The owner's retry of its own SessionOpen (the ack was lost).
                last = self.session.last_command
                if last is not None and last.data == bytes(data):
                    self._count("duplicates")
                    return [Tx("CommandAck", {}, last.ack_frame)]
            return refuse(NackCode.NOT_OWNER, NackField.MESSAGE)
        offered = self._challenge
        if offered is None or not offered.valid(challenge, now_us):
            return refuse(NackCode.BAD_SESSION, NackField.CHALLENGE)
        self._challenge = None  # single use
        self.session = DeviceSession(challenge, now_us, now_us)
        self.emg_mask = self.emg_rate_hz = 0  # a new session asks for its own stream
        self._log(now_us, "session_open", session=f"{challenge:08x}", state=self.state.name)
        ack = self._ack(frame_id, 0, NackCode.ACK)
        return [self._remember(frame_id, data, ack)]

    def _heartbeat(self, frame_id: int, data: bytes, now_us: int) -> None:
        session = self.session
        if session is None:
            self._count("heartbeats_without_session")
            return
        check = session.freshness.check(frame_id, data, HEARTBEAT_STREAM)
        if check.verdict is None:
            # Another session's, a corrupt one, or one from long ago: never alive.
            self._count("foreign_frames")
            return
        if check.verdict is not Verdict.NEW:
            self._count(f"heartbeat_{check.verdict.value}")
            return
        if check.lost:
            self._count("lost_heartbeats", check.lost)
        session.heard(now_us)

    def _command(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        session = self.session
        if session is not None:
            # A frame that verifies session-less too and would skip commands
            # is ambiguous: another host's session-less command that happens
            # to verify bound (1 in 256) must not run as the owner's, nor move
            # the owner's stream past its genuine commands.
            check = session.freshness.check(
                frame_id, data, COMMAND_STREAM, max_lost=0 if intact(frame_id, data) else None
            )
            if check.verdict is Verdict.NEW:
                ack = self._remember(
                    frame_id, data, self._execute(frame_id, data, check.freshness, now_us)
                )
                if self._closing:
                    # The ack went out sealed for the session; now it ends.
                    self._closing = False
                    self._end_session(now_us, "session_closed")
                after, self._after_ack = self._after_ack, []
                return [ack, *after]
            if check.verdict is Verdict.DUPLICATE:
                last = session.last_command
                if last is not None and last.frame_id == frame_id and last.data == bytes(data):
                    self._count("duplicates")
                    return [Tx("CommandAck", {}, last.ack_frame)]
                self._count("stale")  # same number, other content: not a retry
                return []
            if check.verdict is Verdict.STALE:
                self._count("stale")
                self._log(now_us, "stale_dropped", frame_id=frame_id, seq=check.freshness)
                return []
        if intact(frame_id, data):
            # A command without a session: refused in words a peer can read.
            code = NackCode.NOT_OWNER if session is not None else NackCode.NOT_CONNECTED
            self._count("nacks_sent")
            self._count("commands_without_session")
            name = self.catalog.name_of(frame_id)
            self._log(now_us, "nack", command=name, code=code.name, field="MESSAGE")
            return [self._ack(frame_id, data[1], code, NackField.MESSAGE, sessionless=True)]
        self._count("foreign_frames")
        return []

    def _execute(self, frame_id: int, data: bytes, freshness: int, now_us: int) -> Tx:
        try:
            msg = self.catalog.unpack(frame_id, data, freshness, True)
        except ValueError:
            self._count("decode_errors")
            return self._ack(frame_id, data[1], NackCode.BAD_VALUE, NackField.MESSAGE)
        try:
            self._apply(msg, now_us)
        except Nack as nack:
            self._count("nacks_sent")
            self._log(
                now_us,
                "nack",
                command=msg.name,
                code=nack.code.name,
                field=nack.field.name,
                channel=nack.channel or 0,
            )
            return self._ack(frame_id, data[1], nack.code, nack.field, nack.channel)
        self._count("commands_applied")
        return self._ack(frame_id, data[1], NackCode.ACK)

    # ---------------------------------------------------------------- commands
    def _apply(self, msg: Decoded, now_us: int) -> None:
        s = msg.signals
        handler: Callable[[Mapping[str, float | int], int], None] | None = {
            "SetChannel": self._set_channel,
            "SetCeiling": self._set_ceiling,
            "SetSequence": self._set_sequence,
            "Arm": self._arm,
            "SetPhase": self._set_phase_command,
            "ResetEmergencyStop": self._reset_estop,
            "SetEmgStream": self._set_emg_stream,
            "SetSuppressor": self._set_suppressor,
            "StoreBegin": self._store_begin,
            "StoreWrite": self._store_write,
            "StoreCommit": self._store_commit,
            "SelectProgram": self._select_program,
            "ListSlots": self._list_slots,
            "CloseSession": self._close_session,
        }.get(msg.name)
        if handler is None:
            raise Nack(NackCode.UNSUPPORTED, NackField.MESSAGE)
        if self.mode is Mode.LOCAL and msg.name not in LOCAL_MODE_ALLOWED:
            # The stored programme drives the outputs: a host monitors and stops.
            raise Nack(NackCode.LOCAL_MODE, NackField.MESSAGE)
        handler(s, now_us)
        self._log(now_us, msg.name, seq=msg.counter, **dict(s))

    def _set_channel(self, s: Mapping[str, float | int], now_us: int) -> None:
        ch = self._channel(s["channel"])
        ranges = self.profile.ranges
        current, pw, freq = (
            float(s["current_ma"]),
            int(s["pulse_width_us"]),
            float(s["frequency_hz"]),
        )
        if not ranges.current_ok(current):
            raise Nack(NackCode.OUT_OF_RANGE, NackField.CURRENT, ch.channel)
        if not ranges.pulse_width_ok(pw):
            raise Nack(NackCode.OUT_OF_RANGE, NackField.PULSE_WIDTH, ch.channel)
        if not ranges.frequency_ok(freq):
            raise Nack(NackCode.OUT_OF_RANGE, NackField.FREQUENCY, ch.channel)
        kernel.check_setting(ch.safety, self.state, self.phase, Setting(current, pw, freq))
        changed = freq != ch.frequency_hz
        ch.target_ma, ch.pulse_width_us, ch.frequency_hz = current, pw, freq
        if changed and ch.next_pulse_us is not None:
            # Keep the train continuous: next pulse one new period after the last.
            if ch.last_pulse_us is None:
                ch.next_pulse_us = self._first_pulse(ch, now_us)
            else:
                ch.next_pulse_us = max(ch.last_pulse_us + ch.period_us, now_us)

    def _first_pulse(self, ch: ChannelState, now_us: int) -> int:
        """Trains are aligned to the arm epoch plus the channel's programmed
        offset, so channels at one frequency fire in their programmed order."""
        origin = self.train_epoch_us + ch.offset_us
        if now_us <= origin:
            return origin
        k = -(-(now_us - origin) // ch.period_us)
        return origin + k * ch.period_us

    def _set_ceiling(self, s: Mapping[str, float | int], now_us: int) -> None:
        ch = self._channel(s["channel"])
        ceiling = float(s["ceiling_ma"])
        if not 0.0 <= ceiling <= self.profile.ranges.current.max_ma:
            raise Nack(NackCode.OUT_OF_RANGE, NackField.CEILING, ch.channel)
        kernel.check_ceiling(self.config, self.state, ch.channel, ceiling)
        assert self.config is not None
        if (
            self.phase.is_standing
            and ceiling < max(ch.output_ma, ch.target_ma) - kernel.TOLERANCE_MA
        ):
            # Lowering it would cut the output at once, past every stored
            # rate: standing, the demand comes down first (through the slew).
            raise Nack(NackCode.PHASE_RULE, NackField.CEILING, ch.channel)
        config = self.config.with_ceiling(ch.channel, ceiling)
        found = problems(config, self.profile.channel_count, self.profile.ranges.current.max_ma)
        if found:
            raise Nack(NackCode.BAD_VALUE, found[0].field, found[0].channel)
        self._store_config(config, now_us)

    def _set_sequence(self, s: Mapping[str, float | int], now_us: int) -> None:
        ch = self._channel(s["channel"])
        offset = int(s["offset_us"])
        if offset not in hw.SEQUENCE_OFFSET_US:
            raise Nack(NackCode.OUT_OF_RANGE, NackField.OFFSET, ch.channel)
        ch.offset_us = offset
        if ch.next_pulse_us is not None:
            ch.next_pulse_us = self._first_pulse(ch, now_us)

    def _arm(self, s: Mapping[str, float | int], now_us: int) -> None:
        if int(s["armed"]):
            if self.state is DeviceState.ESTOP:
                raise Nack(NackCode.ESTOP_LATCHED, NackField.MESSAGE)
            if self.config_state is not ConfigState.VALID:
                raise Nack(NackCode.NOT_CONFIGURED, NackField.STORE)
            if self.state.in_fallback:
                if self.battery_sit_down:
                    # The pack cannot keep him standing: no take-over.
                    raise Nack(NackCode.BATTERY, NackField.BATTERY)
                # The host takes over where the fallback is, without a jump;
                # upright, a quadriceps below its floor is still on its way
                # to it (at its rise rate: it has not stood).
                for ch in self.channels.values():
                    floor = kernel.stance_floor_ma(ch.safety, self.phase) if ch.safety else 0.0
                    ch.target_ma = min(max(ch.output_ma, floor), ch.ceiling_ma)
                self._log(now_us, "fallback_taken_over", phase=self.phase.name)
            elif self.state is DeviceState.DISARMED:
                self._arm_outputs(now_us)
            self.state = DeviceState.ARMED
            return
        if self.state.in_fallback:
            raise Nack(NackCode.BAD_STATE, NackField.MESSAGE)
        if self.phase.is_standing:
            # Disarming a standing patient drops him: sit down, or e-stop.
            raise Nack(NackCode.PHASE_RULE, NackField.PHASE)
        if self.state is not DeviceState.ESTOP:
            self._power_down(DeviceState.DISARMED, now_us)

    def _arm_outputs(self, now_us: int) -> None:
        """DISARMED -> ARMED: outputs from 0, pulse trains from this instant."""
        self._zero_all()
        self.train_epoch_us = now_us
        for ch in self.channels.values():
            ch.next_pulse_us = self._first_pulse(ch, now_us)
        self.state = DeviceState.ARMED

    def _set_phase_command(self, s: Mapping[str, float | int], now_us: int) -> None:
        try:
            new = Phase(int(s["phase"]))
        except ValueError:
            raise Nack(NackCode.BAD_VALUE, NackField.PHASE) from None
        self._change_phase(new, self._targets(), now_us)

    def _change_phase(self, new: Phase, targets: dict[int, float], now_us: int) -> None:
        """A phase change, by the host's SetPhase or the local programme: the
        kernel's phase rules, then the battery's (no stand-up it cannot finish)."""
        outputs = {c: ch.output_ma for c, ch in self.channels.items()}
        kernel.check_phase(self.config, self.state, self.phase, new, targets, outputs)
        side = new.swing_side
        if side and self.phase is not new:
            for ch in self.channels.values():
                if ch.role.is_quadriceps and not ch.stood:
                    # The stand-up is not over until both knees are held.
                    raise Nack(NackCode.PHASE_RULE, NackField.STANCE_MIN, ch.channel)
        if side and self.phase is not new and self.config is not None:
            refused = self.swings.refusal(side, now_us, self.config.swing_bounds)
            if refused is not None:
                kind, why = refused
                self._log(now_us, "swing_refused", side=side, why=why)
                fld = NackField.DOUBLE_STANCE if kind == "double_stance" else NackField.SWING_SHARE
                raise Nack(NackCode.PHASE_RULE, fld)
        starting = new is Phase.STAND_UP and self.phase is not Phase.STAND_UP
        if starting and self.stand_up_block() is not None:
            raise Nack(NackCode.BATTERY, NackField.BATTERY)
        old = self.phase
        self._standby_pending = False
        if old is Phase.SIT_DOWN and new is Phase.STANDBY and not self._sat_down():
            # Seated once the standing channels are at 0: the device finishes
            # the sit-down at its own rate first, however fast the host was.
            self._standby_pending = True
            return
        if new is Phase.STANCE and old is not Phase.STANCE:
            self._enter_stance(restore=False)
        if new.swing_side and old is not new:
            self.swing_ended_by_device = False
            quad = self._by_role(Role.QUAD_L if new is Phase.SWING_LEFT else Role.QUAD_R)
            if quad is not None:
                quad.pre_swing_ma = quad.target_ma
        self._set_phase(new, now_us)

    def _sat_down(self) -> bool:
        return all(
            ch.output_ma <= 0 and ch.target_ma <= 0
            for ch in self.channels.values()
            if ch.role.is_standing
        )

    def _finish_sit_down(self, now_us: int) -> None:
        if not self._standby_pending:
            return
        if any(ch.target_ma > 0 for ch in self.channels.values() if ch.role.is_standing):
            self._standby_pending = False  # the host changed its mind
            return
        if self._sat_down():
            self._standby_pending = False
            self._set_phase(Phase.STANDBY, now_us)
            self._log(now_us, "sit_down_complete")

    def now_in_phase_us(self, now_us: int) -> int:
        return now_us - self.phase_since_us

    def _by_role(self, role: Role) -> ChannelState | None:
        for ch in self.channels.values():
            if ch.role is role:
                return ch
        return None

    def _enter_stance(self, restore: bool) -> None:
        """End any swing (its peroneal off) and bring every quadriceps to at
        least its stance minimum: the safe direction, done by the device."""
        for ch in self.channels.values():
            cfg = ch.safety
            if cfg is None:
                continue
            if cfg.role.is_peroneal:
                ch.target_ma = 0.0
            elif cfg.role.is_quadriceps:
                level = max(ch.target_ma, ch.pre_swing_ma if restore else 0.0)
                ch.target_ma = min(max(level, cfg.stance_min_ma), cfg.ceiling_ma)

    def _reset_estop(self, s: Mapping[str, float | int], now_us: int) -> None:
        if int(s["confirm"]) != RESET_CONFIRM:
            raise Nack(NackCode.BAD_VALUE, NackField.CONFIRM)
        if self.state is not DeviceState.ESTOP:
            raise Nack(NackCode.BAD_STATE, NackField.MESSAGE)
        self._power_down(DeviceState.DISARMED, now_us)
        self.estop_source, self.estop_by_owner = EStopSource.UNSPECIFIED, False
        self._persist_latch(False)

    def _set_emg_stream(self, s: Mapping[str, float | int], now_us: int) -> None:
        mask, rate = int(s["channel_mask"]), int(s["sample_rate_hz"])
        problem = stream_problem(mask, rate, self.profile, self.link_kind)
        if problem is not None:
            fld, reason = problem
            self._log(now_us, "emg_stream_refused", reason=reason)
            if fld == "channels":
                raise Nack(NackCode.BAD_CHANNEL, NackField.EMG_CHANNELS)
            raise Nack(
                NackCode.OUT_OF_RANGE if fld == "rate" else NackCode.BAD_VALUE, NackField.EMG_RATE
            )
        if mask == 0 or rate == 0:
            self.emg_mask = self.emg_rate_hz = 0
            return
        self.emg_mask, self.emg_rate_hz = mask, rate
        self.emg_t0_us = now_us
        self.emg_stream_id += 1
        self._next_timebase_us = now_us  # at once, then every second

    def _set_suppressor(self, s: Mapping[str, float | int], now_us: int) -> None:
        blank, margin = int(s["blank_us"]), int(s["end_margin_us"])
        problem = suppressor_problem(blank, margin, self.profile)
        if problem is not None:
            self._log(now_us, "suppressor_refused", reason=problem[1])
            raise Nack(
                NackCode.OUT_OF_RANGE,
                NackField.BLANK if problem[0] == "blank" else NackField.END_MARGIN,
            )
        self.suppressor_blank_us, self.suppressor_end_margin_us = blank, margin
        self.suppressor_enabled = bool(s["enabled"])

    # ----------------------------------------------------------- the store
    def _store_region(self, s: Mapping[str, float | int]) -> int:
        region = int(s["region"])
        if not 0 <= region <= SLOT_COUNT:
            raise Nack(NackCode.STORE_ERROR, NackField.REGION)
        if self.state is not DeviceState.DISARMED:
            # The configuration that guards a session never changes under it.
            raise Nack(NackCode.BAD_STATE, NackField.REGION)
        return region

    def _store_begin(self, s: Mapping[str, float | int], now_us: int) -> None:
        region = self._store_region(s)
        length = int(s["length_bytes"])
        limit = MAX_IMAGE_BYTES if region == Region.SAFETY_CONFIG else MAX_PROGRAM_BYTES
        if not 1 <= length <= limit:
            raise Nack(NackCode.STORE_ERROR, NackField.LENGTH)
        self._staging = _Staging(region, bytearray(length))

    def _staged(self, s: Mapping[str, float | int]) -> _Staging:
        region = self._store_region(s)
        staging = self._staging
        if staging is None or staging.region != region:
            raise Nack(NackCode.STORE_ERROR, NackField.REGION)
        return staging

    def _store_write(self, s: Mapping[str, float | int], now_us: int) -> None:
        staging = self._staged(s)
        chunk = int(s["chunk"])
        if chunk >= staging.chunks:
            raise Nack(NackCode.STORE_ERROR, NackField.CHUNK)
        part = int(s["data"]).to_bytes(4, "little")
        start = chunk * 4
        end = min(start + 4, len(staging.data))
        staging.data[start:end] = part[: end - start]
        staging.written.add(chunk)

    def _store_commit(self, s: Mapping[str, float | int], now_us: int) -> None:
        staging = self._staged(s)
        self._staging = None  # a failed commit leaves the store, and the staging, empty
        if len(staging.written) != staging.chunks:
            raise Nack(NackCode.STORE_ERROR, NackField.IMAGE_INCOMPLETE)
        image = bytes(staging.data)
        if crc32c(image) != int(s["image_crc"]):
            raise Nack(NackCode.STORE_ERROR, NackField.IMAGE_CRC)
        if staging.region != Region.SAFETY_CONFIG:
            self._commit_program(staging.region, image, now_us)
            return
        try:
            config = from_bytes(image)
        except ImageError as exc:
            raise Nack(NackCode.STORE_ERROR, exc.problem.field, exc.problem.channel) from None
        found = problems(config, self.profile.channel_count, self.profile.ranges.current.max_ma)
        if found:
            raise Nack(NackCode.STORE_ERROR, found[0].field, found[0].channel)
        self._store_config(config, now_us)

    def _commit_program(self, slot: int, raw: bytes, now_us: int) -> None:
        """A program image, validated as a whole against the stored safety
        configuration; a refused one leaves the slot as it was."""
        try:
            image = image_from_bytes(raw)
        except ImageError as exc:
            raise Nack(NackCode.STORE_ERROR, exc.problem.field, exc.problem.channel) from None
        found = self._image_problems(image)
        if found:
            self._log(now_us, "program_refused", slot=slot, why=str(found[0]))
            raise Nack(NackCode.STORE_ERROR, found[0].field, found[0].channel)
        self.store.write(slot, raw)
        self._log(
            now_us,
            "program_stored",
            slot=slot,
            program=image.core.name,
            kind=image.core.kind.label,
            crc=listed_crc(raw),
        )

    # ----------------------------------------------------------- local mode
    def _seated(self) -> None:
        """Mode and slot change only with the patient seated, nothing on."""
        if self.state is DeviceState.ESTOP:
            raise Nack(NackCode.ESTOP_LATCHED, NackField.MODE)
        if self.state.in_fallback:
            raise Nack(NackCode.BAD_STATE, NackField.MODE)
        if self.phase is not Phase.STANDBY:
            raise Nack(NackCode.PHASE_RULE, NackField.PHASE)
        for ch in self.channels.values():
            if ch.target_ma > 0 or ch.output_ma > 0:
                # A seated exercise still running: stop it first.
                raise Nack(NackCode.PHASE_RULE, NackField.CURRENT, ch.channel)

    def _select_program(self, s: Mapping[str, float | int], now_us: int) -> None:
        slot, mode = int(s["slot"]), Mode(int(s["mode"]))
        if mode is Mode.LOCAL and not 1 <= slot <= SLOT_COUNT:
            raise Nack(NackCode.BAD_VALUE, NackField.SLOT)
        self._seated()
        if mode is Mode.REMOTE:
            if self.mode is Mode.LOCAL:
                self._power_down(DeviceState.DISARMED, now_us)
                self.mode, self.executor = Mode.REMOTE, None
                self._persist_selection()
                self._log(now_us, "remote_mode")
            return
        if self.config_state is not ConfigState.VALID:
            raise Nack(NackCode.NOT_CONFIGURED, NackField.STORE)
        state, image, problem = self.slot_image(slot)
        if state is SlotState.EMPTY:
            raise Nack(NackCode.STORE_ERROR, NackField.SLOT)
        if image is None or problem is not None:
            assert problem is not None
            self._log(now_us, "select_refused", slot=slot, state=state.name, why=str(problem))
            raise Nack(NackCode.STORE_ERROR, problem.field, problem.channel)
        self._enter_local(slot, image, now_us)
        self._persist_selection()
        if self.state is DeviceState.DISARMED:
            # Selected by a host, seated: ready for the run button.
            self._arm_outputs(now_us)

    def _list_slots(self, s: Mapping[str, float | int], now_us: int) -> None:
        wanted = int(s["slot"])
        if not 0 <= wanted <= SLOT_COUNT:
            raise Nack(NackCode.BAD_VALUE, NackField.SLOT)
        for slot in range(1, SLOT_COUNT + 1) if wanted == 0 else (wanted,):
            self._after_ack.extend(self._slot_frames(slot))

    def _slot_frames(self, slot: int) -> list[Tx]:
        raw = self.store.read(slot) or b""
        state, image, _ = self.slot_image(slot)
        version = raw[0] if raw else 0
        kind = raw[1] if len(raw) > 1 else 0
        out = [
            self.seal(
                "SlotStatus",
                {
                    "slot": slot,
                    "state": int(state),
                    "kind": min(kind, 15),
                    "version": min(version, 15),
                    "image_crc": listed_crc(raw),
                },
            ),
            self.seal(
                "SlotInfo",
                {
                    "slot": slot,
                    "size_bytes": min(len(raw), 4095),
                    "created_s": image.created_s if image is not None else 0,
                },
            ),
        ]
        name = image.core.name.encode("utf-8") if image is not None else b""
        name = name.ljust(20, b"\0")
        for part in range(4):
            chars = int.from_bytes(name[5 * part : 5 * part + 5], "little")
            out.append(self.seal("SlotName", {"slot": slot, "part": part, "chars": chars}))
        return out

    def _close_session(self, s: Mapping[str, float | int], now_us: int) -> None:
        # Ended once its ack is sealed (``_command``), so the host can read it.
        self._closing = True

    # ------------------------------------------------------------ safe stops
    def _estop(self, source: EStopSource, now_us: int, by_owner: bool) -> None:
        if self.state is not DeviceState.ESTOP:
            self._log(now_us, "estop", source=source.name, by_owner=int(by_owner))
            # The stop that entered ESTOP is the one reported: a later copy
            # (the host's session-less one) must not rewrite whose it was.
            self.estop_source, self.estop_by_owner = source, by_owner
            self._power_down(DeviceState.ESTOP, now_us)
            self._persist_latch(True)
        self._power_down(DeviceState.ESTOP, now_us)
        self.battery_sit_down = False
        if self.executor is not None:
            self.executor.core.armed = False
            self.executor.core.emergency_stop(now_us / 1e6, f"emergency stop ({source.name})")

    def press_device_estop(self, now_us: int) -> None:
        now_us = self.device_time_us(now_us)
        self._estop(EStopSource.DEVICE_BUTTON, now_us, by_owner=False)

    def _end_session(self, now_us: int, reason: str) -> None:
        """No owner any more: a standing patient gets the fallback, a seated one
        has every output off; a new session is needed to command again."""
        ended = self.session
        self.session = None
        self.emg_mask = self.emg_rate_hz = 0
        self._count(reason)
        self._log(now_us, reason, state=self.state.name, phase=self.phase.name)
        if ended is not None:
            self._log(
                now_us,
                "heartbeat_stats",
                heartbeats=ended.heartbeats,
                max_gap_ms=round(ended.max_gap_us / 1000, 2),
            )
        if self.mode is Mode.LOCAL:
            # The device is not driven by a host: losing one changes nothing.
            self._log(now_us, "local_mode_unaffected", phase=self.phase.name)
            return
        if self.state is not DeviceState.ARMED:
            return
        if not self.phase.is_standing:
            self._power_down(DeviceState.DISARMED, now_us)
            self._log(now_us, "fallback_outputs_off")
            return
        self._start_fallback(now_us)

    def _start_fallback(
        self, now_us: int, grace_ms: int | None = None, never_raise: bool = False
    ) -> None:
        """``never_raise``: a patient already on his way down (SIT_DOWN) is
        held and ramped from where he is, never pushed back up to the hold."""
        config = self.config
        assert config is not None  # armed implies a valid configuration
        self.battery_sit_down = False
        # End any swing: peroneal off, standing channels to their hold level.
        for ch in self.channels.values():
            cfg = ch.safety
            level = cfg.hold_ma if cfg is not None and cfg.role.is_standing else 0.0
            ch.ramp_from_ma = min(level, ch.output_ma) if never_raise else level
            ch.target_ma = ch.ramp_from_ma
        grace = config.grace_ms if grace_ms is None else grace_ms
        self.fallback_grace_ms, self.fallback_ramp_ms = grace, config.ramp_down_ms
        self.fallback_started_us = now_us
        self.fallback_elapsed_us = 0
        if self.phase is Phase.SIT_DOWN:
            # On his way down: no hold (it would push him back up), the
            # sit-down goes on at the fallback's ramp from where he is.
            for ch in self.channels.values():
                ch.ramp_from_ma = min(ch.ramp_from_ma, ch.output_ma)
            self.state = DeviceState.FALLBACK_RAMP
            self.fallback_elapsed_us = grace * 1000
            self._log(now_us, "fallback_ramp", ramp_down_ms=self.fallback_ramp_ms, sitting=1)
            return
        self.state = DeviceState.FALLBACK_HOLD
        self._set_phase(Phase.STANCE, now_us)
        self._log(now_us, "fallback_hold", grace_ms=grace)

    def _fallback_progress(self, now_us: int) -> None:
        elapsed_us = self.fallback_elapsed_us
        grace_us, ramp_us = self.fallback_grace_ms * 1000, self.fallback_ramp_ms * 1000
        if self.state is DeviceState.FALLBACK_HOLD and elapsed_us >= grace_us:
            self.state = DeviceState.FALLBACK_RAMP
            self._set_phase(Phase.SIT_DOWN, now_us)
            self._log(now_us, "fallback_ramp", ramp_down_ms=self.fallback_ramp_ms)
        if self.state is DeviceState.FALLBACK_RAMP:
            frac = min(max(1.0 - (elapsed_us - grace_us) / ramp_us, 0.0), 1.0)
            for ch in self.channels.values():
                cfg = ch.safety
                ch.target_ma = (
                    round(ch.ramp_from_ma * frac, 1)
                    if cfg is not None and cfg.role.is_standing
                    else 0
                )
            settled = all(ch.output_ma <= 0 for ch in self.channels.values())
            if elapsed_us >= grace_us + ramp_us and settled:
                # Disarmed once the outputs have come down at their own rate:
                # the ramp never ends in a step.
                self._power_down(DeviceState.DISARMED, now_us)
                self._log(now_us, "fallback_done", battery=int(self.battery_sit_down))
                self.battery_sit_down = False

    def _end_swing_if_due(self, now_us: int) -> None:
        config = self.config
        if config is None or not self.phase.swing_side or self.state is not DeviceState.ARMED:
            return
        too_long = now_us - self.phase_since_us >= config.max_swing_ms * 1000
        over_share = self.swings.over_budget(now_us, config.swing_bounds)
        if not too_long and not over_share:
            return
        self._enter_stance(restore=True)
        self.swing_ended_by_device = True
        self._count("swings_ended_by_device")
        self._log(
            now_us,
            "swing_ended_by_device",
            max_swing_ms=config.max_swing_ms,
            why="max_swing" if too_long else "swing_share",
        )
        self._set_phase(Phase.STANCE, now_us)

    # ---------------------------------------------------------------- battery
    def standing_load_ma(self) -> float:
        """The pack current with every standing channel at its hold level
        (their present pulse width and frequency): what standing costs."""
        pack = self.battery
        volts = round(max(pack.voltage_v, pack.spec.cut_off_v), 1)
        key = (
            self.config,
            volts,
            *((ch.pulse_width_us, ch.frequency_hz) for ch in self.channels.values()),
        )
        if self._load_cache is not None and self._load_cache[0] == key:
            return self._load_cache[1]
        load = pack.spec.electronics_ma
        for ch in self.channels.values():
            cfg = ch.safety
            if cfg is not None and cfg.role.is_standing:
                load += pack.spec.stimulation_ma(
                    cfg.hold_ma, ch.pulse_width_us, ch.frequency_hz, volts
                )
        self._load_cache = (key, load)
        return load

    def critical_mas(self) -> float:
        """Below this much usable charge a standing patient is sat down."""
        config = self.config
        grace_ramp_s = (config.grace_ms + config.ramp_down_ms) / 1000 if config else 13.0
        reserve = SIT_DOWN_RESERVE_FACTOR * self.standing_load_ma() * grace_ramp_s
        return max(reserve, CRITICAL_FLOOR_PCT / 100 * self.battery.spec.capacity_mas)

    def stand_up_block(self) -> str | None:
        """Why a stand-up may not start on this charge (None: it may)."""
        load = self.standing_load_ma()
        needed = self.critical_mas() + load * STAND_UP_BUDGET_S
        usable = self.battery.usable_mas(load)
        if usable >= needed:
            return None
        return (
            f"battery: {usable / 3600:.1f} mAh left, a stand-up and its sit-down need "
            f"{needed / 3600:.1f} mAh"
        )

    def _battery_rules(self, now_us: int) -> None:
        pack = self.battery
        level = pack.level(self.critical_mas())
        if level is not self.battery_level:
            self._log(
                now_us,
                "battery_level",
                level=level.name,
                voltage_v=round(pack.voltage_v, 2),
                pct=round(pack.pct, 2),
            )
            self.battery_level = level
            self._battery_changed = True
        indicator = min(level, BatteryLevel.CRITICAL)
        if indicator is not self.handle_indicator:
            # The handle units' LED and buzzer (their only way to tell him).
            self.handle_indicator = BatteryLevel(indicator)
            self._log(now_us, "handle_warning", level=self.handle_indicator.name)
        if level is BatteryLevel.CUT_OFF:
            self._brown_out(now_us)
            return
        if (
            level is BatteryLevel.CRITICAL
            and self.state is DeviceState.ARMED
            and self.phase.is_standing
        ):
            # Every armed standing phase, a sit-down included: a host that
            # took over a fallback's ramp (SIT_DOWN) could hold him there
            # until the pack browns out (issue 25, item 6).
            self._start_battery_sit_down(now_us)

    def _start_battery_sit_down(self, now_us: int) -> None:
        self._log(
            now_us,
            "battery_sit_down",
            phase=self.phase.name,
            usable_mah=round(self.battery.usable_mas() / 3600, 2),
        )
        # On the way up or down, he is sat down from where he is: never pushed
        # up to the hold level first only to be ramped back down.
        between = self.phase in (Phase.STAND_UP, Phase.SIT_DOWN)
        self._start_fallback(now_us, grace_ms=BATTERY_SIT_GRACE_MS, never_raise=between)
        self.battery_sit_down = True
        if self.executor is not None:
            self.executor.core.emergency_stop(
                now_us / 1e6, "battery critical: the device sits the patient down"
            )

    def _brown_out(self, now_us: int) -> None:
        """Below the pack's end voltage the electronics stop: outputs off,
        nothing answers; a restart reports BROWN_OUT."""
        self._log(
            now_us,
            "brown_out",
            phase=self.phase.name,
            state=self.state.name,
            voltage_v=round(self.battery.voltage_v, 2),
        )
        self._zero_all()
        self.state, self.powered, self.brown_out = DeviceState.DISARMED, False, True
        self._set_phase(Phase.STANDBY, now_us)
        self.session = None

    # ------------------------------------------------------------- local tick
    def _local_tick(self, now_us: int) -> None:
        ex = self.executor
        assert ex is not None
        t_s = now_us / 1e6
        ex.core.armed = self.state is DeviceState.ARMED
        critical = self.battery_level >= BatteryLevel.CRITICAL
        if ex.kind is ProgramKind.SIT:
            # Seated: a brown-out would only stop the exercise, but end it
            # ramped down first, and start none on a critical pack.
            ex.core.start_block = "battery critical" if critical else None
            if critical:
                ex.core.stop_exercise(t_s, "battery critical")
        elif ex.core.state.phase is Phase.STANDBY:
            ex.core.start_block = self.stand_up_block()
        step = ex.tick(t_s)
        for ev in step.demand.events:
            self._log(now_us, f"local_{ev.kind}", detail=ev.detail)
        if step.estop and self.state.in_fallback and self.phase.is_standing:
            # The device is sitting him down already (its battery or link
            # fallback, which stopped the programme): the walker's chord is
            # a category-1 stop, and that is what is happening.
            self._log(now_us, "walker_stop_during_sit_down", phase=self.phase.name)
        elif step.estop:
            self._estop(EStopSource.WALKER, now_us, by_owner=False)
            return
        if step.arm and self.state is DeviceState.DISARMED:
            if self.config_state is not ConfigState.VALID:
                self._log(now_us, "local_refused", detail="no valid safety configuration")
            else:
                self._arm_outputs(now_us)
                ex.core.armed = True
                self._log(now_us, "local_armed", detail="press run again to start")
        if self.state is not DeviceState.ARMED:
            return  # stopped, disarmed or the device's own sit-down: nothing to apply
        self._apply_local(step.demand.phase, step.demand.currents_ma, now_us)

    def _apply_local(self, phase: Phase, demand_ma: Mapping[int, float], now_us: int) -> None:
        """The programme's demand through the kernel, as a careful host would
        send it: the phase first on the way up, last on the way down."""
        targets = {c: float(demand_ma.get(c, 0.0)) for c in self.channels}
        down = phase in (Phase.STANDBY, Phase.SIT_DOWN)
        if down:
            self._apply_local_targets(targets, now_us)
        if phase is not self.phase:
            try:
                self._change_phase(phase, targets if not down else self._targets(), now_us)
            except Nack as nack:
                self._local_refused(now_us, f"{phase.name}: {nack}")
                return
        if not down:
            self._apply_local_targets(targets, now_us)

    def _apply_local_targets(self, targets: dict[int, float], now_us: int) -> None:
        for c, ch in self.channels.items():
            current = round(targets[c], 1)
            if current == ch.target_ma:
                continue
            try:
                kernel.check_setting(
                    ch.safety,
                    self.state,
                    self.phase,
                    Setting(current, ch.pulse_width_us, ch.frequency_hz),
                )
            except Nack as nack:
                # The channel keeps its last accepted demand.
                self._local_refused(now_us, f"channel {c} {current:g} mA: {nack}", phase=False)
                continue
            ch.target_ma = current

    def _local_refused(self, now_us: int, why: str, phase: bool = True) -> None:
        """Never expected of an image the device accepted (the exhaustive
        check counts them); the programme follows the device, not the reverse."""
        self.local_refusals += 1
        self._count("local_refusals")
        self._log(now_us, "local_kernel_refused", detail=why)
        if phase:
            ex = self.executor
            assert ex is not None
            ex.refused(now_us / 1e6, why)

    # ------------------------------------------------------------------- tick
    def tick(self, now_us: int) -> list[Tx]:
        out: list[Tx] = []
        now_us = self.device_time_us(now_us, from_tick=True)
        if not self.powered:
            return out  # browned out: nothing runs until a charged restart
        last = self._last_tick_us
        interval_us = 0 if last is None else now_us - last
        if kernel.clock_fault(interval_us):
            self._clock_fault(interval_us)
        self._step_us = kernel.bounded_step_us(interval_us)
        self._timer_step_us = kernel.bounded_step_us(interval_us, kernel.MAX_TIMER_STEP_US)
        if self._latch_unwritten and self.state is DeviceState.ESTOP:
            self._persist_latch(True)
        session = self.session
        timeout_ms = self.heartbeat_timeout_ms + self.faults.link_loss_delay_ms
        if session is not None and session.expired(now_us, timeout_ms):
            self._end_session(now_us, "host_link_lost")
        if self._challenge is not None and not self._challenge.valid(self._challenge.value, now_us):
            self._challenge = None
        self._battery_rules(now_us)
        if not self.powered:
            return out
        if self.state.in_fallback:
            self.fallback_elapsed_us += self._timer_step_us
            self._fallback_progress(now_us)
        if self.executor is not None:
            self._local_tick(now_us)
        self._end_swing_if_due(now_us)
        self._slew_outputs(now_us)
        if self.phase is Phase.SIT_DOWN and self.state is DeviceState.ARMED:
            self._finish_sit_down(now_us)
        out.extend(self._pulses(now_us))
        if self.emg_mask and now_us >= self._next_timebase_us:
            out.append(
                self.seal(
                    "EmgTimebase",
                    {
                        "stream_t0_us": self.emg_t0_us & 0xFFFFFFFF,
                        "sample_rate_hz": self.emg_rate_hz,
                        "channel_mask": self.emg_mask,
                    },
                )
            )
            self._next_timebase_us = now_us + EMG_TIMEBASE_PERIOD_US
        self._drain_battery(now_us)
        out.extend(self._status(now_us))
        self._last_tick_us = now_us
        return out

    def _slew_outputs(self, now_us: int) -> None:
        dt_s = self._step_us / 1e6
        outputs_on = self.state is DeviceState.ARMED or self.state.in_fallback
        sit_ms = self.config.min_sit_down_ms if self.config is not None else 1
        for ch in self.channels.values():
            if not outputs_on or ch.safety is None:
                ch.output_ma, ch.stood = 0.0, False
                continue
            target = ch.target_ma * self.faults.output_scale.get(ch.channel, 1.0)
            ch.output_ma = round(
                kernel.slew(ch.output_ma, target, dt_s, ch.safety, self.phase, sit_ms, ch.stood),
                3,
            )
            ch.stood = kernel.still_stood(ch.stood, ch.output_ma, ch.safety, self.phase)

    def _pulses(self, now_us: int) -> list[Tx]:
        out: list[Tx] = []
        for ch in self.channels.values():
            if ch.next_pulse_us is None:
                continue
            if now_us - ch.next_pulse_us > CATCH_UP_LIMIT_US:
                # The loop stalled (a starved virtual device): the output
                # stage's timer kept pulsing at the last output, as a real
                # one does, so the muscle got those pulses; the host hears
                # of the last CATCH_UP_LIMIT_US of them only.
                self._count("pulse_overruns")
                amplitude = round(ch.output_ma, 1)
                while ch.next_pulse_us < now_us - CATCH_UP_LIMIT_US:
                    if amplitude > 0:
                        self.battery.pulse(amplitude, ch.pulse_width_us)
                        self.unreported_pulses.append((ch.channel, ch.next_pulse_us, amplitude))
                    ch.next_pulse_us += ch.period_us
            while ch.next_pulse_us <= now_us:
                amplitude = round(ch.output_ma, 1)
                if amplitude > 0:
                    ch.last_pulse_us = ch.next_pulse_us
                    self.battery.pulse(amplitude, ch.pulse_width_us)
                    out.append(
                        self.seal(
                            "PulseSync",
                            {
                                "channel": ch.channel,
                                "current_ma": amplitude,
                                "device_time_us": ch.next_pulse_us & 0xFFFFFFFF,
                            },
                        )
                    )
                ch.next_pulse_us += ch.period_us
        return out

    def _drain_battery(self, now_us: int) -> None:
        last = self._last_tick_us
        if last is None or now_us <= last:
            return
        self.battery.draw((now_us - last) / 1e6)

    def error_flags(self) -> int:
        flags = 0
        if self.counts.get("host_link_lost"):  # since power-on, as documented
            flags |= ErrorFlag.HOST_LINK_LOST
        rejected = ("nacks_sent", "stale", "rx_over_budget")
        if any(self.counts.get(kind, 0) for kind in rejected):
            flags |= ErrorFlag.REJECTED_FRAMES
        if self.battery.pct < LOW_PCT:
            flags |= ErrorFlag.LOW_BATTERY
        if self.battery_level >= BatteryLevel.CRITICAL:
            flags |= ErrorFlag.BATTERY_CRITICAL
        if self.mode is Mode.LOCAL:
            flags |= ErrorFlag.LOCAL_MODE
        if self.counts.get("clock_faults"):  # since power-on, like the link loss
            flags |= ErrorFlag.CLOCK_FAULT
        if self.counts.get("store_errors"):
            flags |= ErrorFlag.STORE_FAULT
        if self.state is DeviceState.ESTOP:
            flags |= ErrorFlag.ESTOP_LATCHED
        if self.config_state is not ConfigState.VALID:
            flags |= ErrorFlag.NOT_CONFIGURED
        if self.swing_ended_by_device:
            flags |= ErrorFlag.SWING_ENDED_BY_DEVICE
        if self.counts.get("foreign_frames", 0) or self.counts.get("commands_without_session"):
            flags |= ErrorFlag.FOREIGN_FRAMES
        return flags

    def _status(self, now_us: int) -> list[Tx]:
        """DeviceStatus every status period and at once on a change; channel,
        suppressor and safety detail every second period (safety at once on a
        change too)."""
        if self.model_only:
            return []  # reports change nothing the device does
        key = (
            int(self.state),
            int(self.phase),
            int(self.host_link_ok),
            int(self.estop_source),
            self.error_flags(),
        )
        due = now_us >= self._next_status_us
        out: list[Tx] = []
        program = self._program_signals(now_us)
        program_key = tuple(program.values())
        if program_key != self._program_key:
            # The monitor sees local-mode progress as it happens.
            out.append(self.seal("ProgramStatus", program))
            self._program_key = program_key
            program = {}
        if self._battery_changed:
            out.append(self._battery_status())
        if due or key != self._last_status_key:
            out.append(
                self.seal(
                    "DeviceStatus",
                    {
                        "state": int(self.state),
                        "phase": int(self.phase),
                        "error_flags": self.error_flags(),
                        "battery_pct": int(self.battery.pct),
                        "estop_source": int(self.estop_source),
                        "host_link_ok": int(self.host_link_ok),
                    },
                )
            )
            self._last_status_key = key
        if not due:
            if self._safety_changed:
                out.append(self._safety_status())
            return out
        self._next_status_us = now_us + self.profile.link.status_period_ms * 1000
        self._status_round += 1
        if self._status_round % 2 == 1:  # detail at half the status rate
            for ch in self.channels.values():
                out.append(
                    self.seal(
                        "ChannelStatus",
                        {
                            "channel": ch.channel,
                            "current_ma": round(ch.output_ma, 1),
                            "ceiling_ma": ch.ceiling_ma,
                            "pulse_width_us": ch.pulse_width_us,
                            "frequency_hz": ch.frequency_hz,
                        },
                    )
                )
            out.append(
                self.seal(
                    "SuppressorStatus",
                    {
                        "blank_us": self.suppressor_blank_us,
                        "end_margin_us": self.suppressor_end_margin_us,
                        "enabled": int(self.suppressor_enabled),
                    },
                )
            )
            out.append(self._safety_status())
            if not self._battery_changed:
                out.append(self._battery_status())
            if program:
                out.append(self.seal("ProgramStatus", program))
        elif self._safety_changed:
            out.append(self._safety_status())
        return out

    def _battery_status(self) -> Tx:
        self._battery_changed = False
        pack = self.battery
        return self.seal(
            "BatteryStatus",
            {
                "voltage_v": round(min(max(pack.voltage_v, 0.0), 40.95), 2),
                "load_ma": min(round(pack.estimate_ma), 4095),
                "time_left_min": min(int(pack.time_left_s() / 60), 4095),
                "remaining_mah": min(int(pack.usable_mas() / 3600), 1023),
                "level": int(self.battery_level),
            },
        )

    def _program_signals(self, now_us: int) -> dict[str, int]:
        ex = self.executor
        if ex is None:
            return {
                "mode": int(self.mode),
                "slot": 0,
                "kind": 0,
                "activity": int(ProgramActivity.READY),
                "steps": 0,
                "count_done": 0,
                "count_total": 0,
            }
        return {
            "mode": int(self.mode),
            "slot": ex.slot,
            "kind": int(ex.kind),
            "activity": int(ex.activity(now_us / 1e6)),
            "steps": min(ex.core.steps, 0xFFFF),
            "count_done": min(ex.count_done, 1023),
            "count_total": min(ex.count_total, 1023),
        }

    def _safety_status(self) -> Tx:
        self._safety_changed = False
        config = self.config
        return self.seal(
            "SafetyStatus",
            {
                "config_crc": config.crc() if config is not None else 0,
                "config_state": int(self.config_state),
                "reset_reason": int(self.reset_reason),
                "standing_ready": int(config is not None and config.standing_ready),
                "estop_by_owner": int(self.estop_by_owner),
            },
        )

    def walker_event(self, handle: Handle, control: Control, pressed: bool, now_us: int) -> Tx:
        """A walker handle unit plugged into the device reports an input (to
        a host, and in local mode to the programme)."""
        now_us = self.device_time_us(now_us)
        self._log(
            now_us, "walker_input", handle=handle.name, control=control.name, pressed=int(pressed)
        )
        if self.executor is not None and self.powered:
            self.executor.feed(handle, control, pressed, now_us / 1e6)
        return self.seal(
            "WalkerInput",
            {
                "handle": int(handle),
                "control": int(control),
                "pressed": int(pressed),
                "device_time_us": now_us & 0xFFFFFFFF,
            },
        )
