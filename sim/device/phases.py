"""Phase changes: the kernel's phase rules for what a host or a programme
asks, and the device's own (a swing it ends, a sit-down it finishes)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hal.protocol import DeviceState, NackCode, NackField, Phase, Role
from sim.device import kernel
from sim.device.data import ChannelState
from sim.device.kernel import Nack

if TYPE_CHECKING:
    from sim.device.firmware import Firmware


class Phases:
    def __init__(self, fw: Firmware) -> None:
        self.fw = fw
        # SIT_DOWN -> STANDBY asked for before the standing channels were at
        # 0: the device finishes the sit-down at its own rate, then is seated.
        self.standby_pending = False

    def set_phase(self, phase: Phase, now_us: int) -> None:
        fw = self.fw
        if phase is not fw.phase:
            if fw.phase.swing_side:
                fw.swings.end(now_us)
            if phase.swing_side:
                fw.swings.start(phase.swing_side, now_us)
            if phase is Phase.STANDBY:
                fw.swings.clear()
            fw.phase, fw.phase_since_us = phase, now_us

    def change_phase(self, new: Phase, targets: dict[int, float], now_us: int) -> None:
        """A phase change, by the host's SetPhase or the local programme: the
        kernel's phase rules, then the battery's (no stand-up it cannot finish)."""
        fw = self.fw
        outputs = {c: ch.output_ma for c, ch in fw.channels.items()}
        kernel.check_phase(fw.config, fw.state, fw.phase, new, targets, outputs)
        side = new.swing_side
        if side and fw.phase is not new:
            for ch in fw.channels.values():
                if ch.role.is_quadriceps and not ch.stood:
                    # The stand-up is not over until both knees are held.
                    raise Nack(NackCode.PHASE_RULE, NackField.STANCE_MIN, ch.channel)
        if side and fw.phase is not new and fw.config is not None:
            refused = fw.swings.refusal(side, now_us, fw.config.swing_bounds)
            if refused is not None:
                kind, why = refused
                fw.log_event(now_us, "swing_refused", side=side, why=why)
                fld = NackField.DOUBLE_STANCE if kind == "double_stance" else NackField.SWING_SHARE
                raise Nack(NackCode.PHASE_RULE, fld)
        starting = new is Phase.STAND_UP and fw.phase is not Phase.STAND_UP
        if starting and fw.power.stand_up_block() is not None:
            raise Nack(NackCode.BATTERY, NackField.BATTERY)
        old = fw.phase
        self.standby_pending = False
        if old is Phase.SIT_DOWN and new is Phase.STANDBY and not self.sat_down():
            # Seated once the standing channels are at 0: the device finishes
            # the sit-down at its own rate first, however fast the host was.
            self.standby_pending = True
            return
        if new is Phase.STANCE and old is not Phase.STANCE:
            self.enter_stance(restore=False)
        if new.swing_side and old is not new:
            fw.swing_ended_by_device = False
            quad = self.by_role(Role.QUAD_L if new is Phase.SWING_LEFT else Role.QUAD_R)
            if quad is not None:
                quad.pre_swing_ma = quad.target_ma
        self.set_phase(new, now_us)

    def sat_down(self) -> bool:
        return all(
            ch.output_ma <= 0 and ch.target_ma <= 0
            for ch in self.fw.channels.values()
            if ch.role.is_standing
        )

    def finish_sit_down(self, now_us: int) -> None:
        if not self.standby_pending:
            return
        if any(ch.target_ma > 0 for ch in self.fw.channels.values() if ch.role.is_standing):
            self.standby_pending = False  # the host changed its mind
            return
        if self.sat_down():
            self.standby_pending = False
            self.set_phase(Phase.STANDBY, now_us)
            self.fw.log_event(now_us, "sit_down_complete")

    def by_role(self, role: Role) -> ChannelState | None:
        for ch in self.fw.channels.values():
            if ch.role is role:
                return ch
        return None

    def enter_stance(self, restore: bool) -> None:
        """End any swing (its peroneal off) and bring every quadriceps to at
        least its stance minimum: the safe direction, done by the device."""
        for ch in self.fw.channels.values():
            cfg = ch.safety
            if cfg is None:
                continue
            if cfg.role.is_peroneal:
                ch.target_ma = 0.0
            elif cfg.role.is_quadriceps:
                level = max(ch.target_ma, ch.pre_swing_ma if restore else 0.0)
                ch.target_ma = min(max(level, cfg.stance_min_ma), cfg.ceiling_ma)

    def end_swing_if_due(self, now_us: int) -> None:
        fw = self.fw
        config = fw.config
        if config is None or not fw.phase.swing_side or fw.state is not DeviceState.ARMED:
            return
        too_long = now_us - fw.phase_since_us >= config.max_swing_ms * 1000
        over_share = fw.swings.over_budget(now_us, config.swing_bounds)
        if not too_long and not over_share:
            return
        self.enter_stance(restore=True)
        fw.swing_ended_by_device = True
        fw.count("swings_ended_by_device")
        fw.log_event(
            now_us,
            "swing_ended_by_device",
            max_swing_ms=config.max_swing_ms,
            why="max_swing" if too_long else "swing_share",
        )
        self.set_phase(Phase.STANCE, now_us)
