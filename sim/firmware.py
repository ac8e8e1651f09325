"""The virtual stimulator's firmware: every rule a real device must enforce on
its own, whatever the host sends. Pure logic: time comes in as ``now_us`` so
tests can drive it deterministically; ``sim.device_runner`` binds it to a clock
and a transport.

The firmware never trusts the host: it re-checks the absolute range, its stored
per-channel ceilings, the arm state and the e-stop latch for every command, and
answers each with an ACK or a NACK naming the field. A NACKed command changes
nothing."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from hal.catalog import Decoded
from hal.emg_link import LinkKind, stream_problem, suppressor_problem
from hal.profile import HardwareProfile
from hal.protocol import (
    HOST_TO_DEVICE,
    PROTOCOL_VERSION,
    RESET_CONFIRM,
    Control,
    DeviceState,
    ErrorFlag,
    EStopSource,
    Field,
    Handle,
    NackCode,
    Phase,
    Role,
)
from hal.sequence import Verdict, judge

Outgoing = tuple[str, dict[str, float | int]]

MAX_OFFSET_US = 99_999  # below one period at the lowest frequency (10 Hz)
HEARTBEAT_TIMEOUT_RANGE_MS = (50, 1000)
GRACE_RANGE_MS = (0, 10_000)
RAMP_RANGE_MS = (500, 10_000)
# Spec (seed 2.1): 1.5 h run time at 200 mA on each of four channels.
BATTERY_MA_S_FULL = 200.0 * 4 * 5400.0
LOW_BATTERY_PCT = 15.0
CATCH_UP_LIMIT_US = 500_000
STANDING_ROLES = (Role.QUAD_L, Role.QUAD_R, Role.GLUTEAL_L, Role.GLUTEAL_R)
EMG_TIMEBASE_PERIOD_US = 1_000_000


class Nack(Exception):
    def __init__(self, code: NackCode, field: Field = Field.NONE) -> None:
        self.code = code
        self.field = field


@dataclass
class ChannelState:
    channel: int
    current_ma: float = 0.0
    pulse_width_us: int = 200
    frequency_hz: float = 20.0
    ceiling_ma: float = 0.0
    offset_us: int = 0
    role: Role = Role.NONE
    hold_current_ma: float = 0.0
    stance_current_ma: float = 0.0
    fallback_from_ma: float = 0.0
    next_pulse_us: int | None = None

    @property
    def period_us(self) -> int:
        return round(1e6 / self.frequency_hz)


@dataclass(frozen=True)
class LogEntry:
    t_us: int
    event: str
    detail: Mapping[str, float | int | str]


@dataclass
class DeviceTiming:
    heartbeat_timeout_ms: int
    grace_ms: int
    ramp_down_ms: int
    status_period_ms: int


@dataclass
class _LastCommand:
    seq: int
    frame_id: int
    signals: Mapping[str, float | int]
    ack: dict[str, float | int]


@dataclass
class Firmware:
    profile: HardwareProfile
    channels: dict[int, ChannelState] = field(init=False)
    timing: DeviceTiming = field(init=False)
    state: DeviceState = DeviceState.DISARMED
    phase: Phase = Phase.STANDBY
    estop_source: EStopSource = EStopSource.UNSPECIFIED
    connected: bool = False
    session_nonce: int | None = None
    last_heartbeat_us: int | None = None
    host_link_ok: bool = False
    fallback_started_us: int = 0
    fallback_grace_ms: int = 0
    fallback_ramp_ms: int = 0
    battery_pct: float = 100.0
    train_epoch_us: int = 0
    log: deque[LogEntry] = field(default_factory=lambda: deque(maxlen=200_000))
    log_sink: Callable[[LogEntry], object] | None = None
    counts: dict[str, int] = field(default_factory=dict)
    _last_cmd: _LastCommand | None = None
    _last_hb_counter: int | None = None
    _next_status_us: int = 0
    _status_round: int = 0
    _last_tick_us: int | None = None
    link_kind: LinkKind = "serial"
    emg_mask: int = 0
    emg_rate_hz: int = 0
    emg_t0_us: int = 0
    emg_stream_id: int = 0  # bumped at each (re)start, so the sampler restarts at index 0
    _next_timebase_us: int = 0
    suppressor_blank_us: int = 1000
    suppressor_end_margin_us: int = 1450
    suppressor_enabled: bool = True

    def __post_init__(self) -> None:
        self.channels = {c: ChannelState(c) for c in range(1, self.profile.channel_count + 1)}
        link, safe = self.profile.link, self.profile.safe_behaviour
        self.timing = DeviceTiming(
            link.heartbeat_timeout_ms, safe.grace_ms, safe.ramp_down_ms, link.status_period_ms
        )
        ranges = self.profile.ranges
        for ch in self.channels.values():
            ch.pulse_width_us = max(ch.pulse_width_us, ranges.pulse_width.min_us)
            ch.frequency_hz = max(ch.frequency_hz, ranges.frequency.min_hz)

    # ------------------------------------------------------------------ helpers
    def _count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def _log(self, now_us: int, event: str, **detail: float | int | str) -> None:
        entry = LogEntry(now_us, event, detail)
        self.log.append(entry)
        if self.log_sink is not None:
            self.log_sink(entry)

    def output_ma(self, ch: ChannelState, now_us: int) -> float:
        """What the output stage delivers now, whatever was commanded."""
        if self.state is DeviceState.ARMED:
            return ch.current_ma
        if self.state is DeviceState.FALLBACK_HOLD:
            return ch.fallback_from_ma
        if self.state is DeviceState.FALLBACK_RAMP:
            ramp_start = self.fallback_started_us + self.fallback_grace_ms * 1000
            frac = 1.0 - (now_us - ramp_start) / (self.fallback_ramp_ms * 1000)
            return round(ch.fallback_from_ma * min(max(frac, 0.0), 1.0), 1)
        return 0.0

    def _zero_all(self) -> None:
        for ch in self.channels.values():
            ch.current_ma = 0.0
            ch.fallback_from_ma = 0.0
            ch.next_pulse_us = None

    def _channel(self, value: float | int) -> ChannelState:
        ch = self.channels.get(int(value))
        if ch is None:
            raise Nack(NackCode.BAD_CHANNEL, Field.CHANNEL)
        return ch

    # ------------------------------------------------------------ message entry
    def receive(self, msg: Decoded, now_us: int) -> list[Outgoing]:
        """One message that passed the transport and E2E checks."""
        if msg.name not in HOST_TO_DEVICE:
            self._count("wrong_direction")
            return []
        if msg.name == "HostHeartbeat":
            self._heartbeat(msg, now_us)
            return []
        if msg.name == "EmergencyStop":
            # Acted on whenever it is intact, duplicate or stale: stopping twice
            # is safe, and it bypasses the command sequence so that a stop is
            # never held up behind another command's retries.
            raw = int(msg.signals["source"])
            source = (
                EStopSource(raw)
                if raw in EStopSource._value2member_map_
                else (EStopSource.UNSPECIFIED)
            )
            self._estop(source, now_us)
            return [self._ack(msg, NackCode.ACK, Field.NONE)]
        last = self._last_cmd
        verdict = judge(last.seq if last else None, msg.counter)
        retry = (
            verdict is Verdict.DUPLICATE
            and last is not None
            and last.frame_id == msg.frame_id
            and dict(last.signals) == dict(msg.signals)
        )
        if retry and last is not None:
            self._count("duplicates")
            return [("CommandAck", dict(last.ack))]
        if msg.name == "Connect":
            # A new host session restarts the sequence wherever its number falls.
            verdict = Verdict.NEW
        if verdict is Verdict.DUPLICATE:
            self._count("stale")  # same number, other content: not a retry
            return []
        if verdict is Verdict.STALE:
            self._count("stale")
            self._log(now_us, "stale_dropped", command=msg.name, seq=msg.counter)
            return []
        try:
            self._apply(msg, now_us)
            code, fld = NackCode.ACK, Field.NONE
            self._count("commands_applied")
        except Nack as nack:
            code, fld = nack.code, nack.field
            self._count("nacks_sent")
            self._log(now_us, "nack", command=msg.name, code=code.name, field=fld.name)
        out = self._ack(msg, code, fld)
        self._last_cmd = _LastCommand(msg.counter, msg.frame_id, dict(msg.signals), out[1])
        return [out]

    def _ack(self, msg: Decoded, code: NackCode, fld: Field) -> Outgoing:
        return (
            "CommandAck",
            {
                "acked_id": msg.frame_id,
                "acked_seq": msg.counter,
                "code": int(code),
                "detail": int(fld),
            },
        )

    def _heartbeat(self, msg: Decoded, now_us: int) -> None:
        verdict = judge(self._last_hb_counter, msg.counter)
        if verdict is not Verdict.NEW:
            self._count(verdict.value)
            return
        if self._last_hb_counter is not None:
            gap = ((msg.counter - self._last_hb_counter) & 0xFF) - 1
            if gap:
                self.counts["lost_heartbeats"] = self.counts.get("lost_heartbeats", 0) + gap
        self._last_hb_counter = msg.counter
        if self.last_heartbeat_us is None:
            self._log(now_us, "heartbeat_monitoring_started")
        if not self.host_link_ok:
            self._log(now_us, "host_link_up")
        self.last_heartbeat_us = now_us
        self.host_link_ok = True

    # ---------------------------------------------------------------- commands
    def _apply(self, msg: Decoded, now_us: int) -> None:
        s = msg.signals
        name = msg.name
        if name == "Connect":
            if int(s["protocol_version"]) != PROTOCOL_VERSION:
                raise Nack(NackCode.BAD_VALUE, Field.PROTOCOL_VERSION)
            nonce = int(s["session_nonce"])
            replaced = self.connected and nonce != self.session_nonce
            self.connected = True
            self.session_nonce = nonce
            self._last_hb_counter = None  # a new host counts its heartbeats afresh
            self.emg_mask = self.emg_rate_hz = 0  # a new session asks for its own stream
            self._log(now_us, "connect", session_nonce=nonce)
            if replaced:
                # The old host's intent is unknown to the new one: treat it as
                # a loss of the old session (fallback if standing, else off).
                self._start_fallback(now_us, "session_replaced")
            return
        if not self.connected:
            raise Nack(NackCode.NOT_CONNECTED, Field.MESSAGE)
        handler = {
            "SetChannel": self._set_channel,
            "SetCeiling": self._set_ceiling,
            "SetSequence": self._set_sequence,
            "Arm": self._arm,
            "SetPhase": self._set_phase,
            "ResetEmergencyStop": self._reset_estop,
            "SetSafetyTiming": self._set_timing,
            "SetFallback": self._set_fallback,
            "SetEmgStream": self._set_emg_stream,
            "SetSuppressor": self._set_suppressor,
        }.get(name)
        if handler is None:
            raise Nack(NackCode.UNSUPPORTED, Field.MESSAGE)
        handler(s, now_us)
        self._log(now_us, name, seq=msg.counter, **dict(s))

    def _set_channel(self, s: Mapping[str, float | int], now_us: int) -> None:
        ch = self._channel(s["channel"])
        ranges = self.profile.ranges
        current, pw, freq = (
            float(s["current_ma"]),
            int(s["pulse_width_us"]),
            float(s["frequency_hz"]),
        )
        if not ranges.current_ok(current):
            raise Nack(NackCode.OUT_OF_RANGE, Field.CURRENT)
        if not ranges.pulse_width_ok(pw):
            raise Nack(NackCode.OUT_OF_RANGE, Field.PULSE_WIDTH)
        if not ranges.frequency_ok(freq):
            raise Nack(NackCode.OUT_OF_RANGE, Field.FREQUENCY)
        if current > ch.ceiling_ma:
            raise Nack(NackCode.ABOVE_CEILING, Field.CURRENT)
        if current > 0:
            if self.state is DeviceState.ESTOP:
                raise Nack(NackCode.ESTOP_LATCHED, Field.CURRENT)
            if self.state is DeviceState.DISARMED:
                raise Nack(NackCode.DISARMED, Field.CURRENT)
        if self.state in (DeviceState.FALLBACK_HOLD, DeviceState.FALLBACK_RAMP):
            raise Nack(NackCode.BAD_STATE, Field.MESSAGE)
        was_on = ch.current_ma > 0
        if freq != ch.frequency_hz and ch.next_pulse_us is not None:
            # Keep the train continuous: next pulse one new period after the last.
            ch.next_pulse_us = ch.next_pulse_us - ch.period_us + round(1e6 / freq)
        ch.current_ma, ch.pulse_width_us, ch.frequency_hz = current, pw, freq
        if current > 0 and not was_on:
            ch.next_pulse_us = self._first_pulse(ch, now_us)
        if self.phase is Phase.STANCE and current > 0:
            ch.stance_current_ma = current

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
            raise Nack(NackCode.OUT_OF_RANGE, Field.CEILING)
        ch.ceiling_ma = ceiling
        # A lowered ceiling pulls the output down with it, never the other way.
        ch.current_ma = min(ch.current_ma, ceiling)
        ch.hold_current_ma = min(ch.hold_current_ma, ceiling)
        ch.stance_current_ma = min(ch.stance_current_ma, ceiling)
        ch.fallback_from_ma = min(ch.fallback_from_ma, ceiling)

    def _set_sequence(self, s: Mapping[str, float | int], now_us: int) -> None:
        ch = self._channel(s["channel"])
        offset = int(s["offset_us"])
        if offset > MAX_OFFSET_US:
            raise Nack(NackCode.OUT_OF_RANGE, Field.OFFSET)
        ch.offset_us = offset
        if ch.next_pulse_us is not None:
            ch.next_pulse_us = self._first_pulse(ch, now_us)

    def _arm(self, s: Mapping[str, float | int], now_us: int) -> None:
        if int(s["armed"]):
            if self.state is DeviceState.ESTOP:
                raise Nack(NackCode.ESTOP_LATCHED, Field.MESSAGE)
            if not self.host_link_ok:
                # No output without link-loss protection running.
                raise Nack(NackCode.BAD_STATE, Field.MESSAGE)
            if self.state in (DeviceState.FALLBACK_HOLD, DeviceState.FALLBACK_RAMP):
                # The host takes over where the fallback is, without a jump.
                for ch in self.channels.values():
                    ch.current_ma = self.output_ma(ch, now_us)
                    if ch.current_ma <= 0:
                        ch.next_pulse_us = None
                self._log(now_us, "fallback_taken_over")
            elif self.state is DeviceState.DISARMED:
                self._zero_all()
                self.train_epoch_us = now_us
            self.state = DeviceState.ARMED
        elif self.state is not DeviceState.ESTOP:
            self.state = DeviceState.DISARMED
            self._zero_all()

    def _set_phase(self, s: Mapping[str, float | int], now_us: int) -> None:
        value = int(s["phase"])
        if value not in Phase._value2member_map_:
            raise Nack(NackCode.BAD_VALUE, Field.PHASE)
        self.phase = Phase(value)
        if self.phase is Phase.STANCE:
            for ch in self.channels.values():
                if ch.role in STANDING_ROLES and ch.current_ma > 0:
                    ch.stance_current_ma = ch.current_ma

    def _reset_estop(self, s: Mapping[str, float | int], now_us: int) -> None:
        if int(s["confirm"]) != RESET_CONFIRM:
            raise Nack(NackCode.BAD_VALUE, Field.CONFIRM)
        if self.state is not DeviceState.ESTOP:
            raise Nack(NackCode.BAD_STATE, Field.MESSAGE)
        self.state = DeviceState.DISARMED
        self.estop_source = EStopSource.UNSPECIFIED
        self._zero_all()

    def _set_timing(self, s: Mapping[str, float | int], now_us: int) -> None:
        hb, grace, ramp = int(s["heartbeat_timeout_ms"]), int(s["grace_ms"]), int(s["ramp_down_ms"])
        if not HEARTBEAT_TIMEOUT_RANGE_MS[0] <= hb <= HEARTBEAT_TIMEOUT_RANGE_MS[1]:
            raise Nack(NackCode.OUT_OF_RANGE, Field.HEARTBEAT_TIMEOUT)
        if not GRACE_RANGE_MS[0] <= grace <= GRACE_RANGE_MS[1]:
            raise Nack(NackCode.OUT_OF_RANGE, Field.GRACE)
        if not RAMP_RANGE_MS[0] <= ramp <= RAMP_RANGE_MS[1]:
            raise Nack(NackCode.OUT_OF_RANGE, Field.RAMP_DOWN)
        # A fallback already running keeps the timing it started with.
        self.timing.heartbeat_timeout_ms, self.timing.grace_ms = hb, grace
        self.timing.ramp_down_ms = ramp

    def _set_fallback(self, s: Mapping[str, float | int], now_us: int) -> None:
        ch = self._channel(s["channel"])
        role, hold = int(s["role"]), float(s["hold_current_ma"])
        if role not in Role._value2member_map_:
            raise Nack(NackCode.BAD_VALUE, Field.ROLE)
        if not self.profile.ranges.current_ok(hold):
            raise Nack(NackCode.OUT_OF_RANGE, Field.HOLD_CURRENT)
        if hold > ch.ceiling_ma:
            raise Nack(NackCode.ABOVE_CEILING, Field.HOLD_CURRENT)
        ch.role, ch.hold_current_ma = Role(role), hold

    # ------------------------------------------------------------ safe stops
    def _set_emg_stream(self, s: Mapping[str, float | int], now_us: int) -> None:
        mask, rate = int(s["channel_mask"]), int(s["sample_rate_hz"])
        problem = stream_problem(mask, rate, self.profile, self.link_kind)
        if problem is not None:
            fld, reason = problem
            self._log(now_us, "emg_stream_refused", reason=reason)
            if fld == "channels":
                raise Nack(NackCode.BAD_CHANNEL, Field.EMG_CHANNELS)
            raise Nack(
                NackCode.OUT_OF_RANGE if fld == "rate" else NackCode.BAD_VALUE, Field.EMG_RATE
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
                NackCode.OUT_OF_RANGE, Field.BLANK if problem[0] == "blank" else Field.END_MARGIN
            )
        self.suppressor_blank_us, self.suppressor_end_margin_us = blank, margin
        self.suppressor_enabled = bool(s["enabled"])

    def _estop(self, source: EStopSource, now_us: int) -> None:
        if self.state is not DeviceState.ESTOP:
            self._log(now_us, "estop", source=source.name)
        self.state = DeviceState.ESTOP
        self.estop_source = source
        self._zero_all()

    def press_device_estop(self, now_us: int) -> None:
        self._estop(EStopSource.DEVICE_BUTTON, now_us)

    def _link_lost(self, now_us: int) -> None:
        self.host_link_ok = False
        self._last_hb_counter = None
        self._start_fallback(now_us, "host_link_lost")

    def _start_fallback(self, now_us: int, reason: str) -> None:
        self._log(now_us, reason, state=self.state.name, phase=self.phase.name)
        if self.state is not DeviceState.ARMED:
            return
        if not self.phase.is_standing:
            self.state = DeviceState.DISARMED
            self._zero_all()
            self._log(now_us, "fallback_outputs_off")
            return
        # End any swing: peroneal off, quadriceps (and gluteals) to their hold level.
        for ch in self.channels.values():
            if ch.role in STANDING_ROLES:
                hold = ch.hold_current_ma or ch.stance_current_ma or ch.current_ma
                ch.fallback_from_ma = min(hold, ch.ceiling_ma)
            else:
                ch.fallback_from_ma = 0.0
            if ch.fallback_from_ma > 0 and ch.next_pulse_us is None:
                ch.next_pulse_us = self._first_pulse(ch, now_us)
        self.state = DeviceState.FALLBACK_HOLD
        self.fallback_started_us = now_us
        self.fallback_grace_ms, self.fallback_ramp_ms = (
            self.timing.grace_ms,
            self.timing.ramp_down_ms,
        )
        self._log(now_us, "fallback_hold", grace_ms=self.timing.grace_ms)

    # ------------------------------------------------------------------- tick
    def tick(self, now_us: int) -> list[Outgoing]:
        out: list[Outgoing] = []
        if (
            self.host_link_ok
            and self.last_heartbeat_us is not None
            and now_us - self.last_heartbeat_us > self.timing.heartbeat_timeout_ms * 1000
        ):
            self._link_lost(now_us)
        if self.state is DeviceState.FALLBACK_HOLD and (
            now_us - self.fallback_started_us >= self.fallback_grace_ms * 1000
        ):
            self.state = DeviceState.FALLBACK_RAMP
            self._log(now_us, "fallback_ramp", ramp_down_ms=self.fallback_ramp_ms)
        if (
            self.state is DeviceState.FALLBACK_RAMP
            and now_us - self.fallback_started_us
            >= (self.fallback_grace_ms + self.fallback_ramp_ms) * 1000
        ):
            self.state = DeviceState.DISARMED
            self._zero_all()
            self._log(now_us, "fallback_done")
        out.extend(self._pulses(now_us))
        if self.emg_mask and now_us >= self._next_timebase_us:
            out.append(
                (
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
        if now_us >= self._next_status_us:
            out.extend(self._status(now_us))
            self._next_status_us = now_us + self.timing.status_period_ms * 1000
        return out

    def _pulses(self, now_us: int) -> list[Outgoing]:
        out: list[Outgoing] = []
        for ch in self.channels.values():
            if ch.next_pulse_us is None:
                continue
            if now_us - ch.next_pulse_us > CATCH_UP_LIMIT_US:
                self._count("pulse_overruns")
                ch.next_pulse_us = self._first_pulse(ch, now_us)
            while ch.next_pulse_us <= now_us:
                amplitude = self.output_ma(ch, ch.next_pulse_us)
                if amplitude > 0:
                    out.append(
                        (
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
        self._last_tick_us = now_us
        if last is None or now_us <= last:
            return
        load_ma = sum(self.output_ma(ch, now_us) for ch in self.channels.values())
        self.battery_pct = max(
            0.0, self.battery_pct - 100.0 * load_ma * (now_us - last) / 1e6 / BATTERY_MA_S_FULL
        )

    def error_flags(self) -> int:
        flags = 0
        if self.last_heartbeat_us is not None and not self.host_link_ok:
            flags |= ErrorFlag.HOST_LINK_LOST
        if self.counts.get("nacks_sent", 0) or self.counts.get("stale", 0):
            flags |= ErrorFlag.REJECTED_FRAMES
        if self.battery_pct < LOW_BATTERY_PCT:
            flags |= ErrorFlag.LOW_BATTERY
        if self.state is DeviceState.ESTOP:
            flags |= ErrorFlag.ESTOP_LATCHED
        return flags

    def _status(self, now_us: int) -> list[Outgoing]:
        out: list[Outgoing] = [
            (
                "DeviceStatus",
                {
                    "state": int(self.state),
                    "phase": int(self.phase),
                    "error_flags": self.error_flags(),
                    "battery_pct": int(self.battery_pct),
                    "estop_source": int(self.estop_source),
                    "host_link_ok": int(self.host_link_ok),
                },
            )
        ]
        self._status_round += 1
        if self._status_round % 2 == 1:  # channel detail at half the status rate
            for ch in self.channels.values():
                out.append(
                    (
                        "ChannelStatus",
                        {
                            "channel": ch.channel,
                            "current_ma": self.output_ma(ch, now_us),
                            "ceiling_ma": ch.ceiling_ma,
                            "pulse_width_us": ch.pulse_width_us,
                            "frequency_hz": ch.frequency_hz,
                        },
                    )
                )
            out.append(
                (
                    "SuppressorStatus",
                    {
                        "blank_us": self.suppressor_blank_us,
                        "end_margin_us": self.suppressor_end_margin_us,
                        "enabled": int(self.suppressor_enabled),
                    },
                )
            )
        return out

    def walker_event(
        self, handle: Handle, control: Control, pressed: bool, now_us: int
    ) -> Outgoing:
        """A walker handle unit plugged into the device reports an input."""
        self._log(
            now_us, "walker_input", handle=handle.name, control=control.name, pressed=int(pressed)
        )
        return (
            "WalkerInput",
            {
                "handle": int(handle),
                "control": int(control),
                "pressed": int(pressed),
                "device_time_us": now_us & 0xFFFFFFFF,
            },
        )
