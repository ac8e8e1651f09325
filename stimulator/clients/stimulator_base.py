"""What every stimulator client is: one abstract base for our own device
(``stimulator.clients.client.StimulatorClient``) and the HASOMED RehaStim 2
(``stimulator.clients.rehastim2_client.RehaStim2Client``). The calls the host loop
makes (``control.loop.Stimulator``) and the application's calls are named
once here; what both clients do the same way (entering and closing, the
warnings, the listeners, waiting on telemetry, the liveness checks) is
written once here too. ``stimulator.clients.backends`` chooses the client by address."""

from __future__ import annotations

import abc
import logging
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self

from control.device_watch import DeviceView
from hal.attached_device import MuscleForces
from hal.deadline import Deadline
from hal.handle_load import HandleLoads
from hal.link_clock import DrivenClock, NsClock, seconds_on
from hal.profile import HardwareProfile
from hal.protocol import DeviceState, EStopSource, Phase
from hal.safety_config import SafetyConfig
from stimulator.prescription.dosimetry import DoseFigures


@dataclass(frozen=True)
class ChannelReport:
    channel: int
    current_ma: float
    ceiling_ma: float
    pulse_width_us: int
    frequency_hz: float
    host_rx_ns: int


@dataclass(frozen=True)
class PulseEvent:
    channel: int
    current_ma: float
    device_time_us: int
    host_rx_ns: int


@dataclass(frozen=True)
class WalkerReport:
    """A walker control's raw state as the device reported it (WalkerInput);
    the loop conditions it into ``hal.walker.InputEvent``."""

    handle: int
    control: int
    pressed: bool
    device_time_us: int
    host_rx_ns: int


@dataclass(frozen=True)
class HandleLoadReport:
    """The walker handles' load cells as the device last reported them
    (HandleLoad), with the host time it arrived."""

    loads: HandleLoads
    host_rx_ns: int


class StimulatorLink(Protocol):
    """What the base needs of a client's link (``hal.host_link.HostLink``,
    ``hal.sciencemode2.link.ScienceModeLink``)."""

    @property
    def device_alive(self) -> bool: ...
    def require_liveness(self, max_age_s: float | None) -> None: ...
    def prove_alive(self) -> None: ...
    def close(self) -> None: ...


class Stimulator(abc.ABC):
    """One stimulator the host drives: typed commands checked against the
    hardware profile and the dose limits before they leave, the device's
    reports (``channel_reports``, ``device_view()``), pulse and walker
    reports passed to listeners, ``warnings`` for the operator. Use it as a
    context manager: leaving closes the link."""

    link: StimulatorLink

    def __init__(
        self,
        link: StimulatorLink,
        hardware: HardwareProfile,
        electrode_areas_cm2: Mapping[int, float] | None = None,
        clock_ns: NsClock = time.monotonic_ns,
    ) -> None:
        self.link = link
        # The link's clock: every wait and stamp of the client is on it.
        self.clock_ns = clock_ns
        self.hardware = hardware
        self.electrode_areas_cm2 = dict(electrode_areas_cm2 or {})
        self.channel_reports: dict[int, ChannelReport] = {}
        self.warnings: list[str] = []
        self._pulse_listeners: list[Callable[[PulseEvent], None]] = []
        self._walker_listeners: list[Callable[[WalkerReport], None]] = []
        self._changed = threading.Condition()  # notified on each change of the telemetry

    # ------------------------------------------------------------- opening
    def close(self) -> None:
        self.link.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @abc.abstractmethod
    def connect(self, timeout_s: float = 2.0) -> None:
        """Open a session again (after ``session_lost``)."""

    # ------------------------------------------------------------ commands
    @abc.abstractmethod
    def set_channel(
        self,
        channel: int,
        *,
        current_ma: float,
        pulse_width_us: int | None = None,
        frequency_hz: float | None = None,
    ) -> DoseFigures:
        """A channel's setting, checked against the profile and the dose limits."""

    @abc.abstractmethod
    def set_intensity(self, channel: int, current_ma: float) -> DoseFigures:
        """The loop's continuous demand for a channel's current."""

    @abc.abstractmethod
    def set_ceiling(self, channel: int, ceiling_ma: float) -> None: ...

    @abc.abstractmethod
    def set_sequence(self, channel: int, offset_us: int) -> None: ...

    @abc.abstractmethod
    def write_safety_config(self, config: SafetyConfig) -> None:
        """The patient's safety configuration (ceilings, roles, holds)."""

    @abc.abstractmethod
    def set_phase(self, phase: Phase) -> None: ...

    @abc.abstractmethod
    def arm(self) -> None: ...

    @abc.abstractmethod
    def disarm(self) -> None: ...

    @abc.abstractmethod
    def emergency_stop(self, source: EStopSource = EStopSource.CLI) -> None: ...

    @abc.abstractmethod
    def reset_emergency_stop(self) -> None: ...

    @abc.abstractmethod
    def hand_over(self) -> None:
        """End the session: the device's own fallback (if it has one) takes the patient."""

    @abc.abstractmethod
    def set_emg_stream(self, channels: Sequence[int], sample_rate_hz: int) -> None: ...

    @abc.abstractmethod
    def set_suppressor(self, blank_us: int, end_margin_us: int, enabled: bool = True) -> None: ...

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        self._log_warning(text)

    def _log_warning(self, text: str) -> None:
        # Under the client's own logger (stimulator.clients.client, ...rehastim2_client),
        # as before the base existed: log filters keep working.
        logging.getLogger(type(self).__module__).warning(text)

    def _notify(self) -> None:
        with self._changed:
            self._changed.notify_all()

    # ----------------------------------------------------------- telemetry
    @abc.abstractmethod
    def ceiling_ma(self, channel: int) -> float: ...

    def reported_ma(self, channel: int) -> float | None:
        """The output the device last reported for ``channel`` (None: no report yet)."""
        report = self.channel_reports.get(channel)
        return report.current_ma if report is not None else None

    @property
    def device_alive(self) -> bool:
        return self.link.device_alive

    @property
    @abc.abstractmethod
    def device_state(self) -> DeviceState | None: ...

    @property
    @abc.abstractmethod
    def session_lost(self) -> bool:
        """The device ended our session (link loss, reset): ``connect`` again."""

    @abc.abstractmethod
    def device_view(self) -> DeviceView:
        """What the device last reported, for the loop's device watch."""

    def handle_loads(self) -> HandleLoadReport | None:
        """The walker handles' load cells, last reported; None: this device
        reports none (no load cells, local mode, a stimulator without
        walker units)."""
        return None

    @abc.abstractmethod
    def bench_muscles(self) -> MuscleForces | None:
        """The muscles of a device model in this process; None for a real device."""

    @abc.abstractmethod
    def link_summary(self) -> dict[str, float]:
        """The link's heartbeat figures for the session's closing record."""

    def require_liveness(self, max_age_s: float | None) -> None:
        self.link.require_liveness(max_age_s)

    def prove_alive(self) -> None:
        self.link.prove_alive()

    def on_pulse(self, listener: Callable[[PulseEvent], None]) -> None:
        self._pulse_listeners.append(listener)

    def on_walker(self, listener: Callable[[WalkerReport], None]) -> None:
        self._walker_listeners.append(listener)

    def wait_for(self, predicate: Callable[[Self], bool], timeout_s: float) -> bool:
        """Wait until the telemetry satisfies ``predicate`` (checked on each
        change; on a driven clock, as the clock's time passes)."""
        clock = self.clock_ns
        if isinstance(clock, DrivenClock):
            return clock.wait_for(lambda: predicate(self), timeout_s)
        deadline = Deadline(timeout_s, seconds_on(clock))
        with self._changed:
            while not predicate(self):
                remaining = deadline.remaining_s()
                if remaining <= 0:
                    return False
                self._changed.wait(min(remaining, 0.05))
        return True
