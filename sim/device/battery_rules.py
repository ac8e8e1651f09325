"""The battery's rules (docs/battery.md): the pack (``sim.battery``) is
drained by what the outputs deliver and by the electronics; a stand-up it
cannot finish is refused, below its critical level a standing patient is sat
down by the device before the pack browns out, and at its end voltage the
electronics stop."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hal.protocol import BatteryLevel, DeviceState, Phase
from sim.device.transitions import transition

if TYPE_CHECKING:
    from sim.device.firmware import Firmware

# A stand-up needs the charge to stand this long and still sit down; the
# longest stand-up ramp a programme may have is 10 s, and a stand-up worth
# making gives at least a minute upright.
STAND_UP_BUDGET_S = 10.0 + 60.0
# The critical level: twice what the sit-down at the standing load needs,
# and never below this share of the pack (coulomb counting drifts).
SIT_DOWN_RESERVE_FACTOR = 2.0
CRITICAL_FLOOR_PCT = 3.0
# A battery sit-down lands any swing (double stance this long) before the ramp.
BATTERY_SIT_GRACE_MS = 500


class PowerRules:
    def __init__(self, fw: Firmware) -> None:
        self.fw = fw
        self._load_cache: tuple[tuple[object, float, list[tuple[int, float]]], float] | None = None

    def standing_load_ma(self) -> float:
        """The pack current with every standing channel at its hold level
        (their present pulse width and frequency): what standing costs."""
        fw = self.fw
        pack = fw.battery
        volts = round(max(pack.voltage_v, pack.spec.cut_off_v), 1)
        key = (
            fw.config,
            volts,
            [(ch.pulse_width_us, ch.frequency_hz) for ch in fw.channels.values()],
        )
        if self._load_cache is not None and self._load_cache[0] == key:
            return self._load_cache[1]
        load = pack.spec.electronics_ma
        for ch in fw.channels.values():
            cfg = ch.safety
            if cfg is not None and cfg.role.is_standing:
                load += pack.spec.stimulation_ma(
                    cfg.hold_ma, ch.pulse_width_us, ch.frequency_hz, volts
                )
        self._load_cache = (key, load)
        return load

    def critical_mas(self) -> float:
        """Below this much usable charge a standing patient is sat down."""
        config = self.fw.config
        grace_ramp_s = (config.grace_ms + config.ramp_down_ms) / 1000 if config else 13.0
        reserve = SIT_DOWN_RESERVE_FACTOR * self.standing_load_ma() * grace_ramp_s
        return max(reserve, CRITICAL_FLOOR_PCT / 100 * self.fw.battery.spec.capacity_mas)

    def stand_up_block(self) -> str | None:
        """Why a stand-up may not start on this charge (None: it may)."""
        load = self.standing_load_ma()
        needed = self.critical_mas() + load * STAND_UP_BUDGET_S
        usable = self.fw.battery.usable_mas(load)
        if usable >= needed:
            return None
        return (
            f"battery: {usable / 3600:.1f} mAh left, a stand-up and its sit-down need "
            f"{needed / 3600:.1f} mAh"
        )

    def rules(self, now_us: int) -> None:
        fw = self.fw
        pack = fw.battery
        level = pack.level(self.critical_mas())
        if level is not fw.battery_level:
            fw.log_event(
                now_us,
                "battery_level",
                level=level.name,
                voltage_v=round(pack.voltage_v, 2),
                pct=round(pack.pct, 2),
            )
            fw.battery_level = level
            fw.status.battery_changed = True
        indicator = min(level, BatteryLevel.CRITICAL)
        if indicator is not fw.handle_indicator:
            # The handle units' LED and buzzer (their only way to tell him).
            fw.handle_indicator = BatteryLevel(indicator)
            fw.log_event(now_us, "handle_warning", level=fw.handle_indicator.name)
        if level is BatteryLevel.CUT_OFF:
            self.brown_out(now_us)
            return
        if (
            level is BatteryLevel.CRITICAL
            and fw.state is DeviceState.ARMED
            and fw.phase.is_standing
        ):
            # Every armed standing phase, a sit-down included: a host that
            # took over a fallback's ramp (SIT_DOWN) could hold him there
            # until the pack browns out (issue 25, item 6).
            self.start_sit_down(now_us)

    def start_sit_down(self, now_us: int) -> None:
        fw = self.fw
        fw.log_event(
            now_us,
            "battery_sit_down",
            phase=fw.phase.name,
            usable_mah=round(fw.battery.usable_mas() / 3600, 2),
        )
        # On the way up or down, he is sat down from where he is: never pushed
        # up to the hold level first only to be ramped back down.
        between = fw.phase in (Phase.STAND_UP, Phase.SIT_DOWN)
        fw.stops.start_fallback(now_us, grace_ms=BATTERY_SIT_GRACE_MS, never_raise=between)
        fw.battery_sit_down = True
        if fw.executor is not None:
            fw.executor.core.emergency_stop(
                now_us / 1e6, "battery critical: the device sits the patient down"
            )

    def brown_out(self, now_us: int) -> None:
        """Below the pack's end voltage the electronics stop: outputs off,
        nothing answers; a restart reports BROWN_OUT."""
        fw = self.fw
        fw.log_event(
            now_us,
            "brown_out",
            phase=fw.phase.name,
            state=fw.state.name,
            voltage_v=round(fw.battery.voltage_v, 2),
        )
        fw.outputs.zero_all()
        transition(fw, DeviceState.DISARMED, now_us, "brown-out")
        fw.powered, fw.brown_out = False, True
        fw.phases.set_phase(Phase.STANDBY, now_us)
        fw.session = None

    def drain(self, now_us: int) -> None:
        last = self.fw.clock.last_tick_us
        if last is None or now_us <= last:
            return
        self.fw.battery.draw((now_us - last) / 1e6)
