"""Local mode (issue 18): a programme stored in a program slot runs on the
walker handle units plugged into the device (``sim.program_executor``),
under the same kernel as a host's commands; a host then only monitors and
can stop. Mode and slot change only with the patient seated."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

from hal.program_image import ProgramImage
from hal.protocol import (
    BatteryLevel,
    ConfigState,
    Control,
    DeviceState,
    EStopSource,
    Handle,
    Mode,
    NackCode,
    NackField,
    Phase,
)
from hal.walker_core import ProgramKind
from sim.device import kernel
from sim.device.data import Tx
from sim.device.kernel import Nack, Setting
from sim.program_executor import LocalExecutor

if TYPE_CHECKING:
    from sim.device.firmware import Firmware


class LocalMode:
    def __init__(self, fw: Firmware) -> None:
        self.fw = fw

    def enter(self, slot: int, image: ProgramImage, now_us: int) -> None:
        fw = self.fw
        ceilings = {c: ch.ceiling_ma for c, ch in fw.channels.items()}
        fw.mode = Mode.LOCAL
        fw.executor = LocalExecutor(slot, image, ceilings)
        fw.executor.core.armed = fw.state is DeviceState.ARMED
        for rec in image.channels:
            ch = fw.channels[rec.channel]
            ch.pulse_width_us, ch.frequency_hz, ch.offset_us = (
                rec.pulse_width_us,
                rec.frequency_hz,
                0,
            )
        fw.log_event(
            now_us, "local_mode", slot=slot, program=image.core.name, kind=image.core.kind.label
        )

    def seated(self) -> None:
        """Mode and slot change only with the patient seated, nothing on."""
        fw = self.fw
        if fw.state is DeviceState.ESTOP:
            raise Nack(NackCode.ESTOP_LATCHED, NackField.MODE)
        if fw.state.in_fallback:
            raise Nack(NackCode.BAD_STATE, NackField.MODE)
        if fw.phase is not Phase.STANDBY:
            raise Nack(NackCode.PHASE_RULE, NackField.PHASE)
        for ch in fw.channels.values():
            if ch.target_ma > 0 or ch.output_ma > 0:
                # A seated exercise still running: stop it first.
                raise Nack(NackCode.PHASE_RULE, NackField.CURRENT, ch.channel)

    def walker_event(self, handle: Handle, control: Control, pressed: bool, now_us: int) -> Tx:
        """A walker handle unit plugged into the device reports an input (to
        a host, and in local mode to the programme)."""
        fw = self.fw
        fw.log_event(
            now_us, "walker_input", handle=handle.name, control=control.name, pressed=int(pressed)
        )
        if fw.executor is not None and fw.powered:
            fw.executor.feed(handle, control, pressed, now_us / 1e6)
        return fw.seal(
            "WalkerInput",
            {
                "handle": int(handle),
                "control": int(control),
                "pressed": int(pressed),
                "device_time_us": now_us & 0xFFFFFFFF,
            },
        )

    def tick(self, now_us: int) -> None:
        fw = self.fw
        ex = fw.executor
        assert ex is not None
        t_s = now_us / 1e6
        ex.core.armed = fw.state is DeviceState.ARMED
        critical = fw.battery_level >= BatteryLevel.CRITICAL
        if ex.kind is ProgramKind.SIT:
            # Seated: a brown-out would only stop the exercise, but end it
            # ramped down first, and start none on a critical pack.
            ex.core.start_block = "battery critical" if critical else None
            if critical:
                ex.core.stop_exercise(t_s, "battery critical")
        elif ex.core.state.phase is Phase.STANDBY:
            ex.core.start_block = fw.power.stand_up_block()
        step = ex.tick(t_s)
        for ev in step.demand.events:
            fw.log_event(now_us, f"local_{ev.kind}", detail=ev.detail)
        if step.estop and fw.state.in_fallback and fw.phase.is_standing:
            # The device is sitting him down already (its battery or link
            # fallback, which stopped the programme): the walker's chord is
            # a category-1 stop, and that is what is happening.
            fw.log_event(now_us, "walker_stop_during_sit_down", phase=fw.phase.name)
        elif step.estop:
            fw.stops.estop(EStopSource.WALKER, now_us, by_owner=False)
            return
        if step.arm and fw.state is DeviceState.DISARMED:
            if fw.config_state is not ConfigState.VALID:
                fw.log_event(now_us, "local_refused", detail="no valid safety configuration")
            else:
                fw.outputs.arm_outputs(now_us)
                ex.core.armed = True
                fw.log_event(now_us, "local_armed", detail="press run again to start")
        if fw.state is not DeviceState.ARMED:
            return  # stopped, disarmed or the device's own sit-down: nothing to apply
        self.apply(step.demand.phase, step.demand.currents_ma, now_us)

    def apply(self, phase: Phase, demand_ma: Mapping[int, float], now_us: int) -> None:
        """The programme's demand through the kernel, as a careful host would
        send it: the phase first on the way up, last on the way down."""
        fw = self.fw
        targets = {c: float(demand_ma.get(c, 0.0)) for c in fw.channels}
        down = phase in (Phase.STANDBY, Phase.SIT_DOWN)
        if down:
            self.apply_targets(targets, now_us)
        if phase is not fw.phase:
            try:
                fw.phases.change_phase(phase, targets if not down else fw.outputs.targets(), now_us)
            except Nack as nack:
                self.refused(now_us, f"{phase.name}: {nack}")
                return
        if not down:
            self.apply_targets(targets, now_us)

    def apply_targets(self, targets: dict[int, float], now_us: int) -> None:
        fw = self.fw
        for c, ch in fw.channels.items():
            current = round(targets[c], 1)
            if current == ch.target_ma:
                continue
            try:
                kernel.check_setting(
                    ch.safety,
                    fw.state,
                    fw.phase,
                    Setting(current, ch.pulse_width_us, ch.frequency_hz),
                )
            except Nack as nack:
                # The channel keeps its last accepted demand.
                self.refused(now_us, f"channel {c} {current:g} mA: {nack}", phase=False)
                continue
            ch.target_ma = current

    def refused(self, now_us: int, why: str, phase: bool = True) -> None:
        """Never expected of an image the device accepted (the exhaustive
        check counts them); the programme follows the device, not the reverse."""
        fw = self.fw
        fw.local_refusals += 1
        fw.count("local_refusals")
        fw.log_event(now_us, "local_kernel_refused", detail=why)
        if phase:
            ex = fw.executor
            assert ex is not None
            ex.refused(now_us / 1e6, why)
