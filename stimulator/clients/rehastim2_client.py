"""The host's client for a HASOMED RehaStim 2 (ScienceMode2, channel-list
mode), with the calls the host loop makes of any stimulator
(``control.loop.Stimulator``) and the same host-side limits as
``StimulatorClient``.

What the RehaStim 2 cannot do, and what this client does instead:

* No stored ceilings: ceilings live here; every intensity is checked against
  them (and the profile's ranges) before it is sent; lowering a ceiling below
  a channel's output brings that output down at once.
* No staged fallback: if the host goes quiet the device's watchdog cuts every
  output after 1.2 s, so a standing patient falls. Standing and walking
  programmes (a standing-role channel with a hold current, the phases
  STAND_UP, STANCE, SWING_*) are refused unless ``allow_no_fallback`` was
  given (``--allow-no-fallback``, recorded in the session). SIT_DOWN and
  STANDBY are never refused.
* No per-channel period: one period for the whole list (channels at a lower
  rate pulse every (n+1)-th period); a period must be 8–1024.5 ms in 0.5 ms
  steps; the period cannot change while armed (only by stopping every output).
* Current in 2 mA steps up to 126 mA: ``set_channel`` (a setting) refuses
  other values; ``set_intensity`` (the loop's continuous demand: ramps, the
  controller) rounds down to the step, never up, and reports what it sent.
* No pulse reports, no walker inputs, no EMG: ``on_pulse`` and ``on_walker``
  listeners are kept and never called; ``channel_reports`` hold what the
  device acknowledged (``host_rx_ns`` is the ack's arrival), not a measurement.
* Channel offsets: the device fires its list in its own order;
  ``set_sequence`` is validated and recorded only.

The keep-alive (Watchdog every ``watchdog_period_ms``, GetStimulationMode for
liveness) runs in ``hal.sciencemode2.link`` from the moment the link is up."""

from __future__ import annotations

import logging
import termios
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import serial

from control.device_watch import DeviceView
from hal import hardware_limits as hw
from hal.attached_device import MuscleForces
from hal.counters import Count
from hal.emg_source import EmgBlock
from hal.errors import CommandError, CommandRejected, LinkOpenError, Refused
from hal.profile import HardwareProfile
from hal.protocol import DeviceState, EStopSource, NackCode, NackField, Phase, Role
from hal.safety_config import SafetyConfig
from hal.sciencemode2.commands import (
    CURRENT_MAX_MA,
    CURRENT_STEP_MA,
    N_FACTOR_MAX,
    PULSE_WIDTH_US,
    ChannelListInit,
    ChannelUpdate,
    Command,
    PulseMode,
    StimulationErrorCode,
    channel_mask,
    main_time_coded,
    start_data,
)
from hal.sciencemode2.link import ScienceModeLink
from stimulator.clients.stimulator_base import ChannelReport, Stimulator
from stimulator.errors import StimulatorError
from stimulator.prescription.dosimetry import DoseFigures, dose
from stimulator.prescription.limits import (
    LimitError,
    check_ceiling,
    check_channel_number,
    check_setting,
)

log = logging.getLogger(__name__)

STANDING_ROLES = frozenset({Role.QUAD_L, Role.QUAD_R, Role.GLUTEAL_L, Role.GLUTEAL_R})
STANDING_PHASES = frozenset({Phase.STAND_UP, Phase.STANCE, Phase.SWING_LEFT, Phase.SWING_RIGHT})
# pysciencemode's default inter-pulse interval (2 ms, coded 1); it only
# matters for doublets and triplets, which this client never sends.
GROUP_TIME_CODED = 1
BAUDRATE = 460_800


class _NoLinkEmg:
    """The RehaStim 2 streams no EMG: nothing ever arrives here."""

    def drain(self) -> list[EmgBlock]:
        return []


class NoFallbackError(StimulatorError, Refused, ValueError):
    """A standing or walking programme on a stimulator without a fallback,
    and no explicit permission: nothing was sent."""


@dataclass
class _Setting:
    current_ma: float
    pulse_width_us: int
    frequency_hz: float


def open_port(url: str) -> serial.Serial:
    """Any pyserial URL, 460 800 baud 8E1 (the RehaStim 2's USB serial)."""
    try:
        port = serial.serial_for_url(
            url,
            baudrate=BAUDRATE,
            bytesize=serial.EIGHTBITS,
            parity=serial.PARITY_EVEN,
            stopbits=serial.STOPBITS_ONE,
            timeout=0.01,
            write_timeout=0.1,
        )
    except (serial.SerialException, OSError, ValueError, termios.error) as exc:
        # termios.error is no OSError: a port the kernel will not configure.
        raise LinkOpenError(f"cannot open rehastim2:{url}: {exc}") from exc
    port.reset_input_buffer()  # Inits queued before we attached: the device repeats them
    return port


class RehaStim2Client(Stimulator):
    """``control.loop.Stimulator`` for a HASOMED RehaStim 2 (ScienceMode2):
    the same calls as ``StimulatorClient``, mapped onto channel-list mode;
    what the device cannot do (stored ceilings, a staged fallback) is
    enforced on the host or refused (``NoFallbackError``)."""

    link: ScienceModeLink

    def __init__(
        self,
        link: ScienceModeLink,
        hardware: HardwareProfile,
        electrode_areas_cm2: Mapping[int, float] | None = None,
        allow_no_fallback: bool = False,
    ) -> None:
        if hardware.rehastim2 is None:
            raise ValueError(f"hardware profile {hardware.name!r} has no rehastim2 section")
        super().__init__(link, hardware, electrode_areas_cm2)
        self.link = link
        self.channel_map = dict(hardware.rehastim2.channel_map)
        self.allow_no_fallback = allow_no_fallback
        r = hardware.ranges
        self._settings = {
            c: _Setting(0.0, max(200, r.pulse_width.min_us), max(20.0, r.frequency.min_hz))
            for c in range(1, hardware.channel_count + 1)
        }
        self._ceilings = dict.fromkeys(self._settings, 0.0)
        self.roles: dict[int, Role] = dict.fromkeys(self._settings, Role.NONE)
        self.offsets_us: dict[int, int] = {}
        self.emg = _NoLinkEmg()
        self.phase = Phase.STANDBY
        self._armed = False
        self._latched = False
        self._list_frequency_hz: dict[int, float] = {}
        self._lock = threading.RLock()
        link.on_stimulation_error(self._on_stimulation_error)
        link.on_init(self._on_device_init)

    # ------------------------------------------------------------- opening
    @classmethod
    def open(
        cls,
        url: str,
        hardware: HardwareProfile,
        electrode_areas_cm2: Mapping[int, float] | None = None,
        allow_no_fallback: bool = False,
        connect_timeout_s: float = 3.0,
    ) -> RehaStim2Client:
        if hardware.rehastim2 is None:
            raise ValueError(f"hardware profile {hardware.name!r} has no rehastim2 section")
        settings = hardware.rehastim2
        link = ScienceModeLink(
            open_port(url),
            f"rehastim2:{url}",
            watchdog_period_s=settings.watchdog_period_ms / 1000,
            ack_timeout_s=settings.ack_timeout_ms / 1000,
        )
        client = cls(link, hardware, electrode_areas_cm2, allow_no_fallback)
        try:
            link.start()
            link.wait_connected(connect_timeout_s)
            # A known state whatever an earlier host left running.
            link.command(Command.STOP_CHANNEL_LIST_MODE)
        except BaseException:
            link.close()
            raise
        if allow_no_fallback:
            client._warn(
                "RehaStim 2 with --allow-no-fallback: if this host stops, every output "
                "stops 1.2 s later (no staged sit-down)"
            )
        return client

    def close(self) -> None:
        try:
            if self._armed:
                self.link.command(Command.STOP_CHANNEL_LIST_MODE)
        except CommandError:
            self.link.counters.bump(Count.CLOSE_ERRORS)
        finally:
            self.link.close()

    # ------------------------------------------------------------ commands
    def set_ceiling(self, channel: int, ceiling_ma: float) -> None:
        check_ceiling(self.hardware, channel, ceiling_ma)
        with self._lock:
            self._ceilings[channel] = ceiling_ma
            setting = self._settings[channel]
            if setting.current_ma > ceiling_ma:
                setting.current_ma = _step_down(ceiling_ma)
                if self._armed:
                    self._update()

    def write_safety_config(self, config: SafetyConfig) -> None:
        """The device stores nothing: the ceilings and roles of the patient's
        safety configuration are kept (and enforced) here, on the host only.
        A configuration that would hold standing channels through a link
        loss is refused unless --allow-no-fallback was given."""
        for ch in config.channels:
            check_channel_number(self.hardware, ch.channel)
            check_ceiling(self.hardware, ch.channel, ch.ceiling_ma)
            if ch.role in STANDING_ROLES and ch.hold_ma > 0 and not self.allow_no_fallback:
                raise NoFallbackError(
                    f"channel {ch.channel} ({ch.role.name.lower()}) is to hold {ch.hold_ma:g} mA "
                    "while standing, but the RehaStim 2 has no staged fallback: its watchdog cuts "
                    "every output 1.2 s after the host goes quiet and a standing patient falls. "
                    "Standing and walking programmes on it need --allow-no-fallback."
                )
        for ch in config.channels:
            self.set_ceiling(ch.channel, ch.ceiling_ma)
            self.roles[ch.channel] = ch.role

    @property
    def session_lost(self) -> bool:
        """ScienceMode2 has no sessions: never lost, only silent."""
        return False

    def connect(self, timeout_s: float = 2.0) -> None:
        """Nothing to open again: the link answers the device's Init itself."""

    def set_sequence(self, channel: int, offset_us: int) -> None:
        check_channel_number(self.hardware, channel)
        if offset_us not in hw.SEQUENCE_OFFSET_US:
            raise LimitError("offset_us", offset_us, hw.SEQUENCE_OFFSET_US.text("µs"), channel)
        self.offsets_us[channel] = offset_us  # recorded; the device orders its list itself

    def set_channel(
        self,
        channel: int,
        *,
        current_ma: float,
        pulse_width_us: int | None = None,
        frequency_hz: float | None = None,
    ) -> DoseFigures:
        check_channel_number(self.hardware, channel)
        with self._lock:
            setting = self._settings[channel]
            pw = setting.pulse_width_us if pulse_width_us is None else pulse_width_us
            freq = setting.frequency_hz if frequency_hz is None else frequency_hz
            check_setting(self.hardware, channel, current_ma, pw, freq, self._ceilings[channel])
            _check_device_setting(channel, current_ma, pw, freq)
            figures = dose(current_ma, pw, freq, self.electrode_areas_cm2.get(channel), phases=2)
            safety = self.hardware.electrical_safety
            if figures.rms_current_ma > safety.max_rms_current_ma:
                raise LimitError(
                    "rms_current_ma",
                    figures.rms_current_ma,
                    f"≤ {safety.max_rms_current_ma:g} mA r.m.s. (biphasic)",
                    channel,
                )
            for warning in figures.warnings(
                safety.max_rms_current_ma, safety.rms_density_warn_ma_per_cm2
            ):
                self._warn(f"channel {channel}: {warning}")
            if current_ma > 0 and self._latched:
                raise CommandRejected(
                    "SetChannel", NackCode.ESTOP_LATCHED, NackField.CURRENT, channel
                )
            if current_ma > 0 and not self._armed:
                raise CommandRejected("SetChannel", NackCode.DISARMED, NackField.CURRENT, channel)
            if self._armed and freq != self._list_frequency_hz.get(channel):
                raise LimitError(
                    "frequency_hz",
                    freq,
                    f"{self._list_frequency_hz.get(channel, 0):g} Hz while armed (the RehaStim 2 "
                    "changes its period only by stopping every output: disarm first)",
                    channel,
                )
            previous = _Setting(setting.current_ma, setting.pulse_width_us, setting.frequency_hz)
            setting.current_ma, setting.pulse_width_us, setting.frequency_hz = current_ma, pw, freq
            if self._armed:
                try:
                    self._update()
                except CommandError:
                    self._settings[channel] = previous
                    raise
            return figures

    def set_intensity(self, channel: int, current_ma: float) -> DoseFigures:
        """The loop's continuous demand (ramps, the controller) goes down to
        the device's 2 mA grid, never up: the report shows what is delivered."""
        return self.set_channel(channel, current_ma=_step_down(current_ma))

    def set_phase(self, phase: Phase) -> None:
        if phase in STANDING_PHASES and not self.allow_no_fallback:
            raise NoFallbackError(
                f"phase {phase.name}: standing on a RehaStim 2 (no staged fallback) needs "
                "--allow-no-fallback"
            )
        self.phase = phase

    def arm(self) -> None:
        with self._lock:
            if self._latched:
                raise CommandRejected("Arm", NackCode.ESTOP_LATCHED, NackField.NONE)
            if self._armed:
                return
            init, frequencies = self._channel_list()
            self.link.command(Command.STOP_CHANNEL_LIST_MODE)
            self.link.command(Command.INIT_CHANNEL_LIST_MODE, init.data())
            self._list_frequency_hz = frequencies
            self._armed = True
            try:
                self._update()
            except CommandError:
                self._armed = False
                raise
        self._notify()

    def disarm(self) -> None:
        with self._lock:
            self.link.command(Command.STOP_CHANNEL_LIST_MODE)
            self._stopped()
        self._notify()

    def emergency_stop(self, source: EStopSource = EStopSource.CLI) -> None:
        """Latched here first; the stop goes out at once, not behind a
        command in progress, then once more waiting for the device's ack."""
        self._latched = True
        self.link.send_now(Command.STOP_CHANNEL_LIST_MODE)
        with self._lock:
            self._stopped()
            self.link.command(Command.STOP_CHANNEL_LIST_MODE)
        self._warn(f"emergency stop ({source.name.lower()}): RehaStim 2 outputs stopped")
        self._notify()

    def reset_emergency_stop(self) -> None:
        self._latched = False
        self._notify()

    # ------------------------------------------------------------ internals
    def _channel_list(self) -> tuple[ChannelListInit, dict[int, float]]:
        """One period for the list: the fastest channel's; slower channels
        must all run at that rate divided by one whole factor of 2–8."""
        frequencies = {c: s.frequency_hz for c, s in self._settings.items()}
        main_hz = max(frequencies.values())
        slow = {c: f for c, f in frequencies.items() if f != main_hz}
        factors = {round(main_hz / f) for f in slow.values()}
        n_factor = 0
        if slow:
            factor = factors.pop() if len(factors) == 1 else 0
            exact = all(abs(main_hz / f - factor) < 1e-9 for f in slow.values())
            if not exact or not 2 <= factor <= N_FACTOR_MAX + 1:
                raise LimitError(
                    "frequency_hz",
                    min(slow.values()),
                    f"{main_hz:g} Hz or {main_hz:g} Hz divided by one whole number 2–8 for "
                    f"every channel (RehaStim 2: one period per list); channels {sorted(slow)}",
                )
            n_factor = factor - 1
        coded = main_time_coded(1000.0 / main_hz)
        if coded is None:
            raise LimitError("frequency_hz", main_hz, "a period of 8–1024.5 ms in 0.5 ms steps")
        device = [self.channel_map[c] for c in frequencies]
        init = ChannelListInit(
            n_factor=n_factor,
            channel_stim=channel_mask(device),
            channel_lf=channel_mask([self.channel_map[c] for c in slow]),
            group_time_coded=GROUP_TIME_CODED,
            main_time_coded=coded,
        )
        return init, frequencies

    def _update(self) -> None:
        by_device = sorted((self.channel_map[c], c) for c in self._settings)
        updates = [
            ChannelUpdate(
                int(PulseMode.SINGLE),
                self._settings[c].pulse_width_us,
                round(self._settings[c].current_ma),
            )
            for _d, c in by_device
        ]
        self.link.command(Command.START_CHANNEL_LIST_MODE, start_data(updates))
        now = time.monotonic_ns()
        for _d, c in by_device:
            s = self._settings[c]
            self.channel_reports[c] = ChannelReport(
                c, s.current_ma, self._ceilings[c], s.pulse_width_us, s.frequency_hz, now
            )
        self._notify()

    def _stopped(self) -> None:
        self._armed = False
        now = time.monotonic_ns()
        for c, s in self._settings.items():
            s.current_ma = 0.0
            self.channel_reports[c] = ChannelReport(
                c, 0.0, self._ceilings[c], s.pulse_width_us, s.frequency_hz, now
            )

    def _on_stimulation_error(self, code: int) -> None:
        try:
            why = StimulationErrorCode(code).name.lower().replace("_", " ")
        except ValueError:
            why = f"error {code}"
        # The reason is in ``warnings`` before the latch it explains can be
        # seen (a caller that waits for ESTOP reads why at once: a loaded run
        # once found the state and not yet the words); the latch still comes
        # before the log line, whose write may wait on a terminal.
        text = f"RehaStim 2 stopped itself: {why}"
        self.warnings.append(text)
        self._latched = True
        self._stopped()
        self._log_warning(text)
        self._notify()

    def _on_device_init(self) -> None:
        text = "DEVICE LOST: the RehaStim 2 sent Init again; it has stopped every output"
        self.warnings.append(text)  # before the outputs it explains read 0 (above)
        self._stopped()
        self._log_warning(text)
        self._notify()

    # ----------------------------------------------------------- telemetry
    def ceiling_ma(self, channel: int) -> float:
        return self._ceilings[channel]

    @property
    def device_state(self) -> DeviceState | None:
        if not self.link.connected.is_set():
            return None
        if self._latched:
            return DeviceState.ESTOP
        return DeviceState.ARMED if self._armed else DeviceState.DISARMED

    def device_view(self) -> DeviceView:
        """The device reports no outputs: what it acknowledged stands in."""
        return DeviceView(
            alive=self.device_alive,
            state=self.device_state,
            phase=self.phase,
            estop_source=EStopSource.DEVICE_BUTTON if self._latched else EStopSource.UNSPECIFIED,
            session_open=True,
            reported_ma={c: r.current_ma for c, r in self.channel_reports.items()},
        )

    def bench_muscles(self) -> MuscleForces | None:
        """None: the host cannot see a RehaStim 2's muscles."""
        return None

    def link_summary(self) -> dict[str, float]:
        """None to give: ScienceMode2 keeps no heartbeat figures."""
        return {}

    def hand_over(self) -> None:
        """No fallback to hand over to: stop, as its watchdog would."""
        self._warn("no staged fallback on the RehaStim 2: stimulation stopped")
        self.disarm()

    def set_emg_stream(self, channels: Sequence[int], sample_rate_hz: int) -> None:
        raise LimitError(
            "emg_channels", len(channels), "none: the RehaStim 2 has no EMG input (use --lsl-emg)"
        )

    def set_suppressor(self, blank_us: int, end_margin_us: int, enabled: bool = True) -> None:
        raise LimitError("suppressor_blank_us", blank_us, "none: the RehaStim 2 has no suppressor")


def _step_down(current_ma: float) -> float:
    return float(int(current_ma // CURRENT_STEP_MA) * CURRENT_STEP_MA)


def _check_device_setting(channel: int, current_ma: float, pw: int, freq: float) -> None:
    """The RehaStim 2's own ranges, after the profile's (which may be narrower)."""
    steps = current_ma / CURRENT_STEP_MA
    if not 0 <= current_ma <= CURRENT_MAX_MA or abs(steps - round(steps)) > 1e-9:
        raise LimitError(
            "current_ma", current_ma, f"0–{CURRENT_MAX_MA} mA in 2 mA steps (RehaStim 2)", channel
        )
    if pw != 0 and not PULSE_WIDTH_US[0] <= pw <= PULSE_WIDTH_US[1]:
        raise LimitError("pulse_width_us", pw, "0 or 20–500 µs (RehaStim 2)", channel)
    if main_time_coded(1000.0 / freq) is None:
        raise LimitError(
            "frequency_hz",
            freq,
            "a period of 8–1024.5 ms in 0.5 ms steps (RehaStim 2: e.g. 20, 25, 40 Hz)",
            channel,
        )
