"""The device's safe stops: an e-stop (latched, outputs off at once), the
owner's session ending (a seated patient's outputs off, a standing one's
fallback: hold, then ramp down) and the fallback's progress."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hal.protocol import DeviceState, EStopSource, Mode, Phase
from sim.device.transitions import transition

if TYPE_CHECKING:
    from sim.device.firmware import Firmware


class SafeStops:
    def __init__(self, fw: Firmware) -> None:
        self.fw = fw

    def power_down(self, state: DeviceState, now_us: int) -> None:
        """Outputs off at once (e-stop, disarm): the program starts from standby."""
        fw = self.fw
        fw.phases.standby_pending = False
        transition(fw, state, now_us, "power_down")
        fw.outputs.zero_all()
        fw.phases.set_phase(Phase.STANDBY, now_us)

    def estop(self, source: EStopSource, now_us: int, by_owner: bool) -> None:
        fw = self.fw
        if fw.state is not DeviceState.ESTOP:
            fw.log_event(now_us, "estop", source=source.name, by_owner=int(by_owner))
            # The stop that entered ESTOP is the one reported: a later copy
            # (the host's session-less one) must not rewrite whose it was.
            fw.estop_source, fw.estop_by_owner = source, by_owner
            self.power_down(DeviceState.ESTOP, now_us)
            fw.slots.persist_latch(True)
        self.power_down(DeviceState.ESTOP, now_us)
        fw.battery_sit_down = False
        if fw.executor is not None:
            fw.executor.core.armed = False
            fw.executor.core.emergency_stop(now_us / 1e6, f"emergency stop ({source.name})")

    def end_session(self, now_us: int, reason: str) -> None:
        """No owner any more: a standing patient gets the fallback, a seated one
        has every output off; a new session is needed to command again."""
        fw = self.fw
        ended = fw.session
        fw.session = None
        fw.emg_mask = fw.emg_rate_hz = 0
        fw.count(reason)
        fw.log_event(now_us, reason, state=fw.state.name, phase=fw.phase.name)
        if ended is not None:
            fw.log_event(
                now_us,
                "heartbeat_stats",
                heartbeats=ended.heartbeats,
                max_gap_ms=round(ended.max_gap_us / 1000, 2),
            )
        if fw.mode is Mode.LOCAL:
            # The device is not driven by a host: losing one changes nothing.
            fw.log_event(now_us, "local_mode_unaffected", phase=fw.phase.name)
            return
        if fw.state is not DeviceState.ARMED:
            return
        if not fw.phase.is_standing:
            self.power_down(DeviceState.DISARMED, now_us)
            fw.log_event(now_us, "fallback_outputs_off")
            return
        self.start_fallback(now_us)

    def start_fallback(
        self, now_us: int, grace_ms: int | None = None, never_raise: bool = False
    ) -> None:
        """``never_raise``: a patient already on his way down (SIT_DOWN) is
        held and ramped from where he is, never pushed back up to the hold."""
        fw = self.fw
        config = fw.config
        assert config is not None  # armed implies a valid configuration
        fw.battery_sit_down = False
        # End any swing: peroneal off, standing channels to their hold level.
        for ch in fw.channels.values():
            cfg = ch.safety
            level = cfg.hold_ma if cfg is not None and cfg.role.is_standing else 0.0
            ch.ramp_from_ma = min(level, ch.output_ma) if never_raise else level
            ch.target_ma = ch.ramp_from_ma
        grace = config.grace_ms if grace_ms is None else grace_ms
        fw.fallback_grace_ms, fw.fallback_ramp_ms = grace, config.ramp_down_ms
        fw.fallback_started_us = now_us
        fw.fallback_elapsed_us = 0
        if fw.phase is Phase.SIT_DOWN:
            # On his way down: no hold (it would push him back up), the
            # sit-down goes on at the fallback's ramp from where he is.
            for ch in fw.channels.values():
                ch.ramp_from_ma = min(ch.ramp_from_ma, ch.output_ma)
            transition(fw, DeviceState.FALLBACK_RAMP, now_us, "fallback while sitting down")
            fw.fallback_elapsed_us = grace * 1000
            fw.log_event(now_us, "fallback_ramp", ramp_down_ms=fw.fallback_ramp_ms, sitting=1)
            return
        transition(fw, DeviceState.FALLBACK_HOLD, now_us, "fallback")
        fw.phases.set_phase(Phase.STANCE, now_us)
        fw.log_event(now_us, "fallback_hold", grace_ms=grace)

    def fallback_progress(self, now_us: int) -> None:
        fw = self.fw
        elapsed_us = fw.fallback_elapsed_us
        grace_us, ramp_us = fw.fallback_grace_ms * 1000, fw.fallback_ramp_ms * 1000
        if fw.state is DeviceState.FALLBACK_HOLD and elapsed_us >= grace_us:
            transition(fw, DeviceState.FALLBACK_RAMP, now_us, "fallback grace over")
            fw.phases.set_phase(Phase.SIT_DOWN, now_us)
            fw.log_event(now_us, "fallback_ramp", ramp_down_ms=fw.fallback_ramp_ms)
        if fw.state is DeviceState.FALLBACK_RAMP:
            frac = min(max(1.0 - (elapsed_us - grace_us) / ramp_us, 0.0), 1.0)
            for ch in fw.channels.values():
                cfg = ch.safety
                ch.target_ma = (
                    round(ch.ramp_from_ma * frac, 1)
                    if cfg is not None and cfg.role.is_standing
                    else 0
                )
            settled = all(ch.output_ma <= 0 for ch in fw.channels.values())
            if elapsed_us >= grace_us + ramp_us and settled:
                # Disarmed once the outputs have come down at their own rate:
                # the ramp never ends in a step.
                self.power_down(DeviceState.DISARMED, now_us)
                fw.log_event(now_us, "fallback_done", battery=int(fw.battery_sit_down))
                fw.battery_sit_down = False
