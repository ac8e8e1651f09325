"""The host's stimulator client: typed calls that check limits on the host,
send one command, wait for the device's ack, and raise a specific exception on
NACK, timeout or a refused value. Telemetry (status, per-channel output, pulse
sync, walker input) is kept current and offered to subscribers.

Opened by address, so a real stimulator and the virtual one look the same:

    with StimulatorClient.open("serial:/dev/ttyUSB0") as stim: ...
    with StimulatorClient.open("sim:serial") as stim: ...
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from control.device_watch import DeviceView
from hal import hardware_limits as hw
from hal.attached_device import MuscleForces, bench_muscles, wire_transport
from hal.catalog import Decoded
from hal.counters import Count
from hal.crc import crc32c
from hal.deadline import Deadline
from hal.device_time import DeviceTimeUnwrapper
from hal.emg_link import LinkEmgAssembler, LinkKind, stream_problem, suppressor_problem
from hal.enums import member_or_none
from hal.errors import CommandRejected, DeviceLost, NotPaired, SignalDecodeError
from hal.guard_log import GuardLog
from hal.handle_load import loads_of
from hal.host_link import HostLink, LinkTiming
from hal.link import LinkSettings, open_transport
from hal.link_clock import seconds_on, sleep_on, wait_event
from hal.profile import HardwareProfile, default_hardware_profile
from hal.program_image import SLOT_COUNT, ProgramImage
from hal.program_image import problems as image_problems
from hal.protocol import (
    RESET_CONFIRM,
    BatteryLevel,
    ConfigState,
    DeviceState,
    ErrorFlag,
    EStopSource,
    NackCode,
    Phase,
    Region,
    ResetReason,
    SlotState,
    enum_or,
)
from hal.safety_config import SafetyConfig, problems
from stimulator.clients.pairing_store import load_key
from stimulator.clients.stimulator_base import ChannelReport as ChannelReport  # re-exported
from stimulator.clients.stimulator_base import HandleLoadReport, Stimulator
from stimulator.clients.stimulator_base import PulseEvent as PulseEvent
from stimulator.clients.stimulator_base import WalkerReport as WalkerReport
from stimulator.prescription.dosimetry import DoseFigures, dose
from stimulator.prescription.limits import (
    ConfigRefused,
    LimitError,
    check_ceiling,
    check_channel_number,
    check_setting,
)

log = logging.getLogger(__name__)
NAME_PARTS = 4  # SlotName frames per slot (5 name bytes each)


@dataclass(frozen=True)
class SafetyReport:
    """The device's word on its stored safety configuration (SafetyStatus)."""

    config_crc: int
    config_state: ConfigState
    reset_reason: int
    standing_ready: bool
    estop_by_owner: bool
    host_rx_ns: int


@dataclass(frozen=True)
class BatteryReport:
    """The device's word on its pack (BatteryStatus)."""

    level: BatteryLevel | None  # None: a level this host does not know
    time_left_min: float  # at the present load
    voltage_v: float
    load_ma: float


@dataclass(frozen=True)
class SlotReport:
    """One program slot as the device lists it (SlotStatus, SlotInfo, SlotName)."""

    slot: int
    state: SlotState
    kind: int  # hal.walker_core.ProgramKind value; 0 for an empty slot
    version: int
    image_crc: int
    size_bytes: int
    created_s: int
    name: str


@dataclass
class _ChannelIntent:
    pulse_width_us: int
    frequency_hz: float
    ceiling_ma: float = 0.0
    ceiling_acked_ns: int = 0


def timing_from_profile(profile: HardwareProfile) -> LinkTiming:
    link = profile.link
    return LinkTiming(
        heartbeat_period_s=link.heartbeat_period_ms / 1000,
        device_timeout_s=link.heartbeat_timeout_ms / 1000,
        ack_timeout_s=link.ack_timeout_ms / 1000,
        max_retries=link.max_retries,
    )


def settings_from_profile(profile: HardwareProfile) -> LinkSettings:
    return LinkSettings(
        serial_baudrate=profile.link.serial_baudrate, can_bitrate=profile.link.can_bitrate
    )


class StimulatorClient(Stimulator):
    """The application's handle on one of our stimulators (any address
    ``hal.link.open_transport`` accepts): typed commands checked against the
    hardware profile and the dose limits before they leave (``LimitError``),
    the device's reports kept as ``channel_reports``, ``safety_report`` and
    ``device_view()``, pulse and walker reports passed to listeners. It
    satisfies ``control.loop.Stimulator``; ``RehaStim2Client`` is its
    counterpart for a HASOMED RehaStim 2."""

    link: HostLink

    def __init__(
        self,
        link: HostLink,
        hardware: HardwareProfile,
        electrode_areas_cm2: Mapping[int, float] | None = None,
    ) -> None:
        super().__init__(link, hardware, electrode_areas_cm2, link.clock)
        self.link = link
        r = hardware.ranges
        self._intent = {
            c: _ChannelIntent(max(200, r.pulse_width.min_us), max(20.0, r.frequency.min_hz))
            for c in range(1, hardware.channel_count + 1)
        }
        self._unwrap = DeviceTimeUnwrapper()
        # This client's subscribers: counted on the link and logged (rate-limited).
        self._pulse_guard = GuardLog(log, "a PulseEvent listener")
        self._walker_guard = GuardLog(log, "a WalkerReport listener")
        self.emg = LinkEmgAssembler(self._unwrap.unwrap)
        self.suppressor_report: dict[str, int] | None = None
        self.safety_report: SafetyReport | None = None
        self.battery_report: BatteryReport | None = None
        self.handle_report: HandleLoadReport | None = None
        self._handle_guard = GuardLog(log, "a HandleLoad frame")
        self.safety_config: SafetyConfig | None = None  # the one this client stored
        link.subscribe(self._on_message)
        link.on_link_change(self._on_link_change)

    # ------------------------------------------------------------- opening
    @classmethod
    def open(
        cls,
        address: str,
        hardware: HardwareProfile | None = None,
        electrode_areas_cm2: Mapping[int, float] | None = None,
        alive_timeout_s: float = 2.0,
        pairing_key: bytes | None = None,
    ) -> StimulatorClient:
        """``pairing_key``: None, the key this host's data folder holds for
        ``address`` (stimulator/clients/pairing_store.py); none there: NotPaired."""
        hardware = hardware or default_hardware_profile()
        key = pairing_key if pairing_key is not None else load_key(address)
        if key is None:
            raise NotPaired(
                f"this host is not paired with the device at {address}: "
                f"press its pairing button and run fes pair --link {address}"
            )
        transport = open_transport(address, settings_from_profile(hardware))
        link = HostLink(transport, timing_from_profile(hardware), pairing_key=key)
        try:
            link.start(connect=False)
        except BaseException:
            link.close()
            raise
        return cls.over(link, hardware, electrode_areas_cm2, alive_timeout_s, address)

    @classmethod
    def over(
        cls,
        link: HostLink,
        hardware: HardwareProfile,
        electrode_areas_cm2: Mapping[int, float] | None = None,
        alive_timeout_s: float = 2.0,
        address: str = "the link",
    ) -> StimulatorClient:
        """A client on a started link (``open`` without the address: a
        simulated-time driver's link): the device heard, a session open and
        every channel reported, or the link closed and an error raised."""
        client = cls(link, hardware, electrode_areas_cm2)
        try:
            # Frames that only fail our check come from a device bound to
            # another host's session: ask anyway, it answers NOT_OWNER in
            # words we can read.
            if not link.wait_alive(alive_timeout_s) and not link.counters["e2e_crc_errors"]:
                raise DeviceLost(f"no device status on {address} within {alive_timeout_s:g} s")
            client.connect(alive_timeout_s)
            # Know the ceilings the device has stored before anything is commanded.
            channels = range(1, hardware.channel_count + 1)
            if not client.wait_for(
                lambda c: (
                    all(ch in c.channel_reports for ch in channels) and c.safety_report is not None
                ),
                alive_timeout_s,
            ):
                raise DeviceLost(f"device on {address} did not report all channels")
        except BaseException:
            link.close()
            raise
        return client

    def connect(self, timeout_s: float = 2.0) -> None:
        """Open a session. A device still owned by a session that is going
        away (its host just stopped) frees itself within its heartbeat
        timeout, so NOT_OWNER is retried until ``timeout_s``."""
        clock = self.clock_ns
        deadline = Deadline(timeout_s, seconds_on(clock))
        while True:
            try:
                self.link.connect()
                return
            except CommandRejected as exc:
                if exc.code is not NackCode.NOT_OWNER or deadline.expired:
                    raise
            sleep_on(clock, 0.05)

    # ------------------------------------------------------------ commands
    def set_channel(
        self,
        channel: int,
        *,
        current_ma: float,
        pulse_width_us: int | None = None,
        frequency_hz: float | None = None,
    ) -> DoseFigures:
        check_channel_number(self.hardware, channel)
        intent = self._intent[channel]
        pw = intent.pulse_width_us if pulse_width_us is None else pulse_width_us
        freq = intent.frequency_hz if frequency_hz is None else frequency_hz
        check_setting(self.hardware, channel, current_ma, pw, freq, self.ceiling_ma(channel))
        figures = dose(current_ma, pw, freq, self.electrode_areas_cm2.get(channel))
        safety = self.hardware.electrical_safety
        if figures.rms_current_ma > safety.max_rms_current_ma:
            raise LimitError(
                "rms_current_ma",
                figures.rms_current_ma,
                f"≤ {safety.max_rms_current_ma:g} mA r.m.s.",
                channel,
            )
        for warning in figures.warnings(
            safety.max_rms_current_ma, safety.rms_density_warn_ma_per_cm2
        ):
            self._warn(f"channel {channel}: {warning}")
        self.link.command(
            "SetChannel",
            {
                "channel": channel,
                "current_ma": current_ma,
                "pulse_width_us": pw,
                "frequency_hz": freq,
            },
        )
        intent.pulse_width_us, intent.frequency_hz = pw, freq
        return figures

    def set_intensity(self, channel: int, current_ma: float) -> DoseFigures:
        return self.set_channel(channel, current_ma=current_ma)

    def set_ceiling(self, channel: int, ceiling_ma: float) -> None:
        check_ceiling(self.hardware, channel, ceiling_ma)
        self.link.command("SetCeiling", {"channel": channel, "ceiling_ma": ceiling_ma})
        intent = self._intent[channel]
        intent.ceiling_ma, intent.ceiling_acked_ns = ceiling_ma, self.clock_ns()
        if self.safety_config is not None:
            self.safety_config = self.safety_config.with_ceiling(channel, ceiling_ma).quantized()

    def set_sequence(self, channel: int, offset_us: int) -> None:
        check_channel_number(self.hardware, channel)
        if offset_us not in hw.SEQUENCE_OFFSET_US:
            raise LimitError("offset_us", offset_us, hw.SEQUENCE_OFFSET_US.text("µs"), channel)
        self.link.command("SetSequence", {"channel": channel, "offset_us": offset_us})

    def write_safety_config(self, config: SafetyConfig, timeout_s: float = 2.0) -> None:
        """Store the patient's safety configuration on the device (disarmed
        only): checked here first with the device's own rules, sent in
        chunks, committed atomically, then confirmed by the CRC the device
        reports. Raises ConfigRefused naming the problem, nothing sent."""
        found = problems(config, self.hardware.channel_count, self.hardware.ranges.current.max_ma)
        if found:
            raise ConfigRefused([str(p) for p in found])
        image = config.to_bytes()
        region = int(Region.SAFETY_CONFIG)
        self.link.command("StoreBegin", {"region": region, "length_bytes": len(image)})
        padded = image + bytes(-len(image) % 4)
        for chunk in range(len(padded) // 4):
            data = int.from_bytes(padded[4 * chunk : 4 * chunk + 4], "little")
            self.link.command("StoreWrite", {"region": region, "chunk": chunk, "data": data})
        crc = crc32c(image)
        self.link.command("StoreCommit", {"region": region, "image_crc": crc})
        self.safety_config = config.quantized()
        for ch in config.channels:
            intent = self._intent.get(ch.channel)
            if intent is not None:
                intent.ceiling_ma, intent.ceiling_acked_ns = ch.ceiling_ma, self.clock_ns()
        if not self.wait_for(
            lambda c: c.safety_report is not None and c.safety_report.config_crc == crc, timeout_s
        ):
            raise DeviceLost("the device did not confirm the stored safety configuration")

    # ------------------------------------------------ program slots, local mode
    def upload_program(self, slot: int, image: ProgramImage, timeout_s: float = 2.0) -> int:
        """Store a program image in slot 1..8 (disarmed, remote mode only):
        checked here first with the device's own rules against the safety
        configuration this client stored (if it stored one), sent in chunks
        with an ack each, committed atomically; the device checks it again as
        a whole and a refused image leaves the slot as it was. Returns the
        image's CRC-32C as the slot listing will report it. Raises
        ConfigRefused (nothing sent) or CommandRejected naming the field."""
        if not 1 <= slot <= SLOT_COUNT:
            raise LimitError("slot", slot, f"1–{SLOT_COUNT}")
        if self.safety_config is not None:
            ranges = self.hardware.ranges
            found = image_problems(
                image,
                self.safety_config,
                self.hardware.channel_count,
                (ranges.pulse_width.min_us, ranges.pulse_width.max_us),
                (ranges.frequency.min_hz, ranges.frequency.max_hz),
            )
            if found:
                raise ConfigRefused([str(p) for p in found])
        data = image.to_bytes()
        self.link.command("StoreBegin", {"region": slot, "length_bytes": len(data)})
        padded = data + bytes(-len(data) % 4)
        for chunk in range(len(padded) // 4):
            word = int.from_bytes(padded[4 * chunk : 4 * chunk + 4], "little")
            self.link.command("StoreWrite", {"region": slot, "chunk": chunk, "data": word})
        # The transfer is checked over every byte sent; the listed CRC is the
        # image's own (its trailer), the one `fes program list` shows.
        self.link.command("StoreCommit", {"region": slot, "image_crc": crc32c(data)})
        return image.crc()

    def list_slots(self, timeout_s: float = 2.0) -> list[SlotReport]:
        """Every program slot as the device reports it (ListSlots)."""
        frames: dict[int, dict[str, Mapping[str, float | int]]] = {}
        names: dict[int, dict[int, int]] = {}
        done = threading.Event()
        wanted = {"SlotStatus", "SlotInfo", "SlotName"}

        def collect(msg: Decoded, host_rx_ns: int) -> None:
            if msg.name not in wanted:
                return
            slot = int(msg.signals["slot"])
            if msg.name == "SlotName":
                names.setdefault(slot, {})[int(msg.signals["part"])] = int(msg.signals["chars"])
            else:
                frames.setdefault(slot, {})[msg.name] = msg.signals
            if len(frames) == SLOT_COUNT and all(
                len(frames[s]) == 2 and len(names.get(s, {})) == NAME_PARTS for s in frames
            ):
                done.set()

        unsubscribe = self.link.subscribe(collect)
        try:
            self.link.command("ListSlots", {"slot": 0})
            if not wait_event(done, timeout_s, self.clock_ns):
                raise DeviceLost("the device did not list every program slot")
        finally:
            unsubscribe()
        out = []
        for slot in sorted(frames):
            status, info = frames[slot]["SlotStatus"], frames[slot]["SlotInfo"]
            raw = b"".join(names[slot][part].to_bytes(5, "little") for part in range(NAME_PARTS))
            out.append(
                SlotReport(
                    slot=slot,
                    state=enum_or(SlotState, int(status["state"]), SlotState.CORRUPT),  # type: ignore[arg-type]
                    kind=int(status["kind"]),
                    version=int(status["version"]),
                    image_crc=int(status["image_crc"]),
                    size_bytes=int(info["size_bytes"]),
                    created_s=int(info["created_s"]),
                    name=raw.rstrip(b"\0").decode("utf-8", "replace"),
                )
            )
        return out

    def select_program(self, slot: int, local: bool = True) -> None:
        """Run slot ``slot`` on the device (local mode), or give the outputs
        back to the host (``local`` False). Only while seated: the device
        refuses otherwise, with the reason."""
        self.link.command("SelectProgram", {"slot": slot if local else 0, "mode": int(local)})

    def set_phase(self, phase: Phase) -> None:
        self.link.command("SetPhase", {"phase": int(phase)})

    def arm(self) -> None:
        self.link.command("Arm", {"armed": 1})

    def disarm(self) -> None:
        self.link.command("Arm", {"armed": 0})

    def emergency_stop(self, source: EStopSource = EStopSource.CLI) -> None:
        self.link.emergency_stop(int(source))

    def reset_emergency_stop(self) -> None:
        self.link.command("ResetEmergencyStop", {"confirm": RESET_CONFIRM})

    @property
    def link_kind(self) -> LinkKind:
        wire = wire_transport(self.link.transport)
        # By the transport's own word, not its class: importing the CAN
        # transport's class would import python-can into a serial session.
        return "can" if getattr(wire, "kind", "serial") == "can" else "serial"

    def handle_loads(self) -> HandleLoadReport | None:
        return self.handle_report

    def bench_muscles(self) -> MuscleForces | None:
        """The muscles of a device model in this process (``sim:``); None
        for a real device, whose force the host cannot see."""
        return bench_muscles(self.link.transport)

    def link_summary(self) -> dict[str, float]:
        """The link's heartbeat figures for the session's closing record."""
        return self.link.heartbeat_summary()

    def set_emg_stream(self, channels: Sequence[int], sample_rate_hz: int) -> None:
        """Stream these channels' EMG (empty: stop); blocks arrive on
        ``self.emg``. Refused on the host first if the link cannot carry it."""
        for channel in channels:
            check_channel_number(self.hardware, channel)
        mask = sum(1 << (c - 1) for c in set(channels))
        problem = stream_problem(mask, sample_rate_hz, self.hardware, self.link_kind)
        if problem is not None:
            raise LimitError(f"emg_{problem[0]}", sample_rate_hz, problem[1])
        # Before the command: the device's timebase may overtake the ack.
        self.emg.expect(mask, sample_rate_hz)
        self.link.command("SetEmgStream", {"channel_mask": mask, "sample_rate_hz": sample_rate_hz})

    def set_suppressor(self, blank_us: int, end_margin_us: int, enabled: bool = True) -> None:
        """The hardware suppressor's timing (the same the host gate uses)."""
        problem = suppressor_problem(blank_us, end_margin_us, self.hardware)
        if problem is not None:
            value = blank_us if problem[0] == "blank" else end_margin_us
            raise LimitError(f"suppressor_{problem[0]}_us", value, problem[1])
        self.link.command(
            "SetSuppressor",
            {"blank_us": blank_us, "end_margin_us": end_margin_us, "enabled": int(enabled)},
        )

    def send_unchecked(self, name: str, **signals: float) -> Decoded:
        """Bench and test use only: send a command with no host-side check
        (not even the catalog's ranges), to show the device enforcing its
        limits on its own."""
        return self.link.command(name, signals, strict=False)

    # ----------------------------------------------------------- telemetry
    def ceiling_ma(self, channel: int) -> float:
        """The ceiling the device has stored: whichever is newer, its last report
        or our last acknowledged SetCeiling (the device sends in order, so a
        report received after the ack already reflects it)."""
        report = self.channel_reports.get(channel)
        intent = self._intent[channel]
        if report is not None and report.host_rx_ns > intent.ceiling_acked_ns:
            return report.ceiling_ma
        return intent.ceiling_ma

    @property
    def session_lost(self) -> bool:
        """The device ended our session (link loss, reset): ``connect`` again."""
        return self.link.session_lost

    def device_view(self) -> DeviceView:
        """What the device last reported, for the loop's device watch."""
        status = self.link.last_status
        safety = self.safety_report
        reset = None
        if safety is not None:
            try:
                reset = ResetReason(safety.reset_reason)
            except ValueError:
                reset = None
        if status is None:
            return DeviceView(self.link.device_alive, None, None, reset_reason=reset)
        s = status.signals
        try:
            state: DeviceState | None = DeviceState(int(s["state"]))
        except ValueError:
            state = None
        try:
            phase: Phase | None = Phase(int(s["phase"]))
        except ValueError:
            phase = None
        try:
            source = EStopSource(int(s["estop_source"]))
        except ValueError:
            source = EStopSource.UNSPECIFIED
        flags = int(s["error_flags"])
        return DeviceView(
            alive=self.link.device_alive,
            state=state,
            phase=phase,
            estop_source=source,
            session_open=self.link.has_session,
            reset_reason=reset,
            reported_ma={c: r.current_ma for c, r in self.channel_reports.items()},
            swing_ended_by_device=bool(flags & ErrorFlag.SWING_ENDED_BY_DEVICE),
            reports_age_s=self._reports_age_s(),
            battery_low=bool(flags & ErrorFlag.LOW_BATTERY),
            battery_critical=bool(flags & ErrorFlag.BATTERY_CRITICAL),
            battery_time_left_min=(
                self.battery_report.time_left_min if self.battery_report is not None else None
            ),
            safety_current=self._safety_current(),
        )

    def _safety_current(self) -> bool:
        ended = self.link.session_ended_ns
        report = self.safety_report
        return ended is None or (report is not None and report.host_rx_ns > ended)

    def _reports_age_s(self) -> float:
        reports = list(self.channel_reports.values())
        if not reports:
            return float("inf")
        return (self.clock_ns() - min(r.host_rx_ns for r in reports)) / 1e9

    def hand_over(self) -> None:
        """End the session: the device's own fallback takes the patient."""
        self.link.close_session()

    @property
    def device_state(self) -> DeviceState | None:
        status = self.link.last_status
        return DeviceState(int(status.signals["state"])) if status else None

    def _on_link_change(self, alive: bool) -> None:
        if alive:
            log.info("device status received: link up")
        else:
            timeout_ms = self.link.timing.device_timeout_s * 1000
            self._warn(
                f"DEVICE LOST: no valid status for {timeout_ms:.0f} ms on "
                f"{self.link.transport.description}"
            )
        self._notify()

    def _on_message(self, msg: Decoded, host_rx_ns: int) -> None:
        s = msg.signals
        if msg.name in ("EmgSamples", "EmgTimebase"):
            self.emg.on_message(msg, host_rx_ns)
            return
        if msg.name == "SuppressorStatus":
            self.suppressor_report = {k: int(v) for k, v in s.items()}
        elif msg.name == "BatteryStatus":
            self.battery_report = BatteryReport(
                member_or_none(BatteryLevel, int(s["level"])),
                float(s["time_left_min"]),
                float(s["voltage_v"]),
                float(s["load_ma"]),
            )
        elif msg.name == "SafetyStatus":
            try:
                state = ConfigState(int(s["config_state"]))
            except ValueError:
                state = ConfigState.INVALID
            self.safety_report = SafetyReport(
                int(s["config_crc"]),
                state,
                int(s["reset_reason"]),
                bool(s["standing_ready"]),
                bool(s["estop_by_owner"]),
                host_rx_ns,
            )
        elif msg.name == "PulseSync":
            event = PulseEvent(
                int(s["channel"]),
                float(s["current_ma"]),
                self._unwrap.unwrap(int(s["device_time_us"])),
                host_rx_ns,
            )
            for listener in list(self._pulse_listeners):
                self._guarded(self._pulse_guard, listener, event)
        elif msg.name == "ChannelStatus":
            self.channel_reports[int(s["channel"])] = ChannelReport(
                int(s["channel"]),
                float(s["current_ma"]),
                float(s["ceiling_ma"]),
                int(s["pulse_width_us"]),
                float(s["frequency_hz"]),
                host_rx_ns,
            )
        elif msg.name == "HandleLoad":
            try:
                self.handle_report = HandleLoadReport(loads_of(s), host_rx_ns)
            except SignalDecodeError:
                # Refused whole: the last reading stays and ages into the
                # controller's dropout; never a load made up of a bad frame.
                self.link.counters.bump(Count.HANDLE_LOAD_REFUSED)
                self._handle_guard.failed()
        elif msg.name == "WalkerInput":
            walker = WalkerReport(
                int(s["handle"]),
                int(s["control"]),
                bool(s["pressed"]),
                self._unwrap.unwrap(int(s["device_time_us"])),
                host_rx_ns,
            )
            for wl in list(self._walker_listeners):
                self._guarded(self._walker_guard, wl, walker)
        self._notify()

    def _guarded(self, guard: GuardLog, listener: Callable[[Any], object], event: object) -> None:
        try:
            listener(event)
        except Exception:
            # A subscriber's bug is counted and logged; the link and the
            # others carry on.
            self.link.counters.bump(Count.LISTENER_ERRORS)
            guard.failed()
