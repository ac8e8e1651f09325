"""The firmware's facade: ``Firmware``, what the rest of the code uses (the
runner, the bench, the tests). Bytes in and bytes out: frames come in
through ``receive_frame`` with the device time, sealed frames go out from it
and from ``tick``. The work is done by the package's parts, one job each
(see ``sim.device``); this class wires them to one ``HardwareContext``.

Power-on state: DISARMED, STANDBY, no session, every output 0, the stored
configuration loaded (or its fault reported), the reason for the restart
reported. A restart (``restart``) is a new facade on the same context."""

from __future__ import annotations

from collections.abc import Callable

from hal.catalog import Catalog
from hal.emg_link import LinkKind
from hal.profile import HardwareProfile
from hal.program_image import ProgramImage
from hal.protocol import Control, DeviceState, EStopSource, Handle, Phase, ResetReason, SlotState
from hal.safety_config import Problem
from sim.battery import Pack
from sim.device.battery_rules import PowerRules
from sim.device.clock import DeviceClock
from sim.device.commands import Commands
from sim.device.context import DeviceFaults, HardwareContext, LogEntry
from sim.device.data import ChannelState, DeviceData, Signals, Tx
from sim.device.local_mode import LocalMode
from sim.device.outputs import Outputs
from sim.device.pack import PackStage
from sim.device.pairing import Pairing
from sim.device.phases import Phases
from sim.device.safe_stops import SafeStops
from sim.device.sessions import Sessions
from sim.device.slots import Slots
from sim.device.status import StatusReporter
from sim.nv_store import MemoryStore

Outgoing = tuple[str, dict[str, float | int]]


class Firmware(DeviceData):
    def __init__(
        self,
        profile: HardwareProfile | None = None,
        store: MemoryStore | None = None,
        reset_reason: ResetReason = ResetReason.POWER_ON,
        catalog: Catalog | None = None,
        battery: Pack | None = None,
        *,
        context: HardwareContext | None = None,
        pack: Callable[[Catalog], PackStage] = PackStage,
    ) -> None:
        """Either the parts of a new device (``profile`` and optionally its
        ``store``, ``catalog`` and ``battery``) or the ``context`` of one
        that restarts. ``pack``: the stage that packs and seals what leaves
        (a model run passes one that sends nothing)."""
        super().__init__()
        if context is None:
            if profile is None:
                raise TypeError("Firmware needs a hardware profile or a context")
            context = HardwareContext(profile)
            if store is not None:
                context.store = store
            if catalog is not None:
                context.catalog = catalog
            if battery is not None:
                context.battery = battery
        elif profile is not None or store is not None or battery is not None:
            raise TypeError("a restarted Firmware takes its hardware from its context")
        self.context = context
        self.reset_reason = reset_reason
        self.pack = pack(context.catalog)
        self.clock = DeviceClock(self)
        self.sessions = Sessions(self)
        self.pairing = Pairing(self)
        self.commands = Commands(self)
        self.phases = Phases(self)
        self.stops = SafeStops(self)
        self.outputs = Outputs(self)
        self.slots = Slots(self)
        self.power = PowerRules(self)
        self.local = LocalMode(self)
        self.status = StatusReporter(self)
        ranges = self.profile.ranges
        self.channels = {
            c: ChannelState(
                c,
                pulse_width_us=max(200, int(ranges.pulse_width.min_us)),
                frequency_hz=max(20.0, ranges.frequency.min_hz),
            )
            for c in range(1, self.profile.channel_count + 1)
        }
        self.slots.load_config()
        self.slots.load_selection()
        self.slots.load_latch()

    def restart(self, reason: ResetReason) -> Firmware:
        """The firmware after a reset: everything from power-on, on the same
        hardware (store, pack, fault settings, counters, log sink)."""
        return Firmware(context=self.context, reset_reason=reason, pack=type(self.pack))

    # ------------------------------------------------------------ the hardware
    @property
    def profile(self) -> HardwareProfile:
        return self.context.profile

    @profile.setter
    def profile(self, profile: HardwareProfile) -> None:
        self.context.profile = profile

    @property
    def store(self) -> MemoryStore:
        return self.context.store

    @property
    def battery(self) -> Pack:
        return self.context.battery

    @property
    def faults(self) -> DeviceFaults:
        return self.context.faults

    @property
    def counts(self) -> dict[str, int]:
        return self.context.counts

    @property
    def catalog(self) -> Catalog:
        return self.context.catalog

    @property
    def link_kind(self) -> LinkKind:
        return self.context.link_kind

    @link_kind.setter
    def link_kind(self, kind: LinkKind) -> None:
        self.context.link_kind = kind

    @property
    def log_sink(self) -> Callable[[LogEntry], object] | None:
        return self.context.log_sink

    @log_sink.setter
    def log_sink(self, sink: Callable[[LogEntry], object] | None) -> None:
        self.context.log_sink = sink

    def count(self, kind: str, n: int = 1) -> None:
        self.context.count(kind, n)

    def log_event(self, now_us: int, event: str, **detail: float | int | str) -> None:
        entry = LogEntry(now_us, event, detail)
        self.log.append(entry)
        sink = self.context.log_sink
        if sink is not None:
            sink(entry)

    # ------------------------------------------------------------- what it says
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

    @property
    def sit_down_pending(self) -> bool:
        """A SIT_DOWN -> STANDBY the device is still finishing."""
        return self.phases.standby_pending

    def error_flags(self) -> int:
        return self.status.error_flags()

    def now_in_phase_us(self, now_us: int) -> int:
        return now_us - self.phase_since_us

    def seal(self, name: str, signals: Signals) -> Tx:
        """Seal for the owner's session if there is one, else session-less."""
        return self.sessions.seal(name, signals)

    def slot_image(self, slot: int) -> tuple[SlotState, ProgramImage | None, Problem | None]:
        return self.slots.slot_image(slot)

    def standing_load_ma(self) -> float:
        return self.power.standing_load_ma()

    def critical_mas(self) -> float:
        return self.power.critical_mas()

    def stand_up_block(self) -> str | None:
        return self.power.stand_up_block()

    # --------------------------------------------------------------- inputs
    def device_time_us(self, raw_us: int, from_tick: bool = False) -> int:
        return self.clock.device_time_us(raw_us, from_tick)

    def receive_frame(self, frame_id: int, data: bytes, now_us: int) -> list[Tx]:
        """One frame that passed the transport's own check."""
        now_us = self.device_time_us(now_us)
        if not self.powered:
            return []
        return self.sessions.receive(frame_id, data, now_us)

    def link_dropped(self, n: int) -> None:
        """Frames the device loop dropped over its per-tick link budget
        (sim.device_runner): counted, and reported as rejected frames."""
        self.count("rx_over_budget", n)

    def walker_event(self, handle: Handle, control: Control, pressed: bool, now_us: int) -> Tx:
        """A walker handle unit plugged into the device reports an input (to
        a host, and in local mode to the programme)."""
        return self.local.walker_event(handle, control, pressed, self.device_time_us(now_us))

    def press_device_estop(self, now_us: int) -> None:
        now_us = self.device_time_us(now_us)
        self.stops.estop(EStopSource.DEVICE_BUTTON, now_us, by_owner=False)

    def press_pairing_button(self, now_us: int) -> None:
        """The pairing button on the device: Pair frames are taken for a
        while (sim/device/pairing.py)."""
        self.pairing.press_button(self.device_time_us(now_us))

    def tick(self, now_us: int) -> list[Tx]:
        out: list[Tx] = []
        now_us = self.device_time_us(now_us, from_tick=True)
        if not self.powered:
            return out  # browned out: nothing runs until a charged restart
        self.clock.tick_steps(now_us)
        self.slots.retry_latch()
        self.sessions.expire(now_us)
        # Before this tick's EMG: a batch ends at its age, or with its stream or session.
        out.extend(self.sessions.emg_batches.due(now_us, self.session, bool(self.emg_mask)))
        self.power.rules(now_us)
        if not self.powered:
            return out
        if self.state.in_fallback:
            self.fallback_elapsed_us += self.clock.timer_step_us
            self.stops.fallback_progress(now_us)
        if self.executor is not None:
            self.local.tick(now_us)
        self.phases.end_swing_if_due(now_us)
        self.outputs.slew()
        if self.phase is Phase.SIT_DOWN and self.state is DeviceState.ARMED:
            self.phases.finish_sit_down(now_us)
        out.extend(self.outputs.pulses(now_us))
        out.extend(self.status.emg_timebase(now_us))
        self.power.drain(now_us)
        out.extend(self.pack.status(self.status, now_us))
        self.clock.last_tick_us = now_us
        return out
