"""What the device reports unasked: DeviceStatus every status period and at
once on a change; channel, suppressor and safety detail every second period
(safety at once on a change too); battery and programme status on a change;
the EMG stream's timebase every second; the error flags."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hal.protocol import BatteryLevel, ConfigState, DeviceState, ErrorFlag, Mode, ProgramActivity
from sim.battery import LOW_PCT
from sim.device.data import Tx

if TYPE_CHECKING:
    from sim.device.firmware import Firmware

EMG_TIMEBASE_PERIOD_US = 1_000_000


class StatusReporter:
    def __init__(self, fw: Firmware) -> None:
        self.fw = fw
        self.next_status_us = 0
        self.status_round = 0
        self.last_status_key: tuple[int, ...] | None = None
        self.program_key: tuple[int, ...] | None = None
        self.safety_changed = True
        self.battery_changed = True
        self.next_timebase_us = 0

    def error_flags(self) -> int:
        fw = self.fw
        counts = fw.counts
        flags = 0
        if counts.get("host_link_lost"):  # since power-on, as documented
            flags |= ErrorFlag.HOST_LINK_LOST
        if counts.get("nacks_sent") or counts.get("stale") or counts.get("rx_over_budget"):
            flags |= ErrorFlag.REJECTED_FRAMES
        if fw.battery.pct < LOW_PCT:
            flags |= ErrorFlag.LOW_BATTERY
        if fw.battery_level >= BatteryLevel.CRITICAL:
            flags |= ErrorFlag.BATTERY_CRITICAL
        if fw.mode is Mode.LOCAL:
            flags |= ErrorFlag.LOCAL_MODE
        if counts.get("clock_faults"):  # since power-on, like the link loss
            flags |= ErrorFlag.CLOCK_FAULT
        if counts.get("store_errors"):
            flags |= ErrorFlag.STORE_FAULT
        if fw.state is DeviceState.ESTOP:
            flags |= ErrorFlag.ESTOP_LATCHED
        if fw.config_state is not ConfigState.VALID:
            flags |= ErrorFlag.NOT_CONFIGURED
        if fw.swing_ended_by_device:
            flags |= ErrorFlag.SWING_ENDED_BY_DEVICE
        if (
            counts.get("foreign_frames", 0)
            or counts.get("commands_without_session")
            or counts.get("auth_failures")
        ):
            flags |= ErrorFlag.FOREIGN_FRAMES
        return flags

    def emg_timebase(self, now_us: int) -> list[Tx]:
        fw = self.fw
        if not fw.emg_mask or now_us < self.next_timebase_us:
            return []
        self.next_timebase_us = now_us + EMG_TIMEBASE_PERIOD_US
        return [
            fw.seal(
                "EmgTimebase",
                {
                    "stream_t0_us": fw.emg_t0_us & 0xFFFFFFFF,
                    "sample_rate_hz": fw.emg_rate_hz,
                    "channel_mask": fw.emg_mask,
                },
            )
        ]

    def frames(self, now_us: int) -> list[Tx]:
        fw = self.fw
        flags = self.error_flags()
        key = (int(fw.state), int(fw.phase), int(fw.host_link_ok), int(fw.estop_source), flags)
        due = now_us >= self.next_status_us
        out: list[Tx] = []
        program = self.program_signals(now_us)
        program_key = tuple(program.values())
        if program_key != self.program_key:
            # The monitor sees local-mode progress as it happens.
            out.append(fw.seal("ProgramStatus", program))
            self.program_key = program_key
            program = {}
        if self.battery_changed:
            out.append(self.battery_status())
        if due or key != self.last_status_key:
            out.append(
                fw.seal(
                    "DeviceStatus",
                    {
                        "state": int(fw.state),
                        "phase": int(fw.phase),
                        "error_flags": flags,
                        "battery_pct": int(fw.battery.pct),
                        "estop_source": int(fw.estop_source),
                        "host_link_ok": int(fw.host_link_ok),
                    },
                )
            )
            self.last_status_key = key
        if not due:
            if self.safety_changed:
                out.append(self.safety_status())
            return out
        self.next_status_us = now_us + fw.profile.link.status_period_ms * 1000
        self.status_round += 1
        if self.status_round % 2 == 1:  # detail at half the status rate
            for ch in fw.channels.values():
                out.append(
                    fw.seal(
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
                fw.seal(
                    "SuppressorStatus",
                    {
                        "blank_us": fw.suppressor_blank_us,
                        "end_margin_us": fw.suppressor_end_margin_us,
                        "enabled": int(fw.suppressor_enabled),
                    },
                )
            )
            out.append(self.safety_status())
            if not self.battery_changed:
                out.append(self.battery_status())
            if program:
                out.append(fw.seal("ProgramStatus", program))
        elif self.safety_changed:
            out.append(self.safety_status())
        return out

    def battery_status(self) -> Tx:
        fw = self.fw
        self.battery_changed = False
        pack = fw.battery
        return fw.seal(
            "BatteryStatus",
            {
                "voltage_v": round(min(max(pack.voltage_v, 0.0), 40.95), 2),
                "load_ma": min(round(pack.estimate_ma), 4095),
                "time_left_min": min(int(pack.time_left_s() / 60), 4095),
                "remaining_mah": min(int(pack.usable_mas() / 3600), 1023),
                "level": int(fw.battery_level),
            },
        )

    def program_signals(self, now_us: int) -> dict[str, int]:
        fw = self.fw
        ex = fw.executor
        if ex is None:
            return {
                "mode": int(fw.mode),
                "slot": 0,
                "kind": 0,
                "activity": int(ProgramActivity.READY),
                "steps": 0,
                "count_done": 0,
                "count_total": 0,
            }
        return {
            "mode": int(fw.mode),
            "slot": ex.slot,
            "kind": int(ex.kind),
            "activity": int(ex.activity(now_us / 1e6)),
            "steps": min(ex.core.steps, 0xFFFF),
            "count_done": min(ex.count_done, 1023),
            "count_total": min(ex.count_total, 1023),
        }

    def safety_status(self) -> Tx:
        fw = self.fw
        self.safety_changed = False
        config = fw.config
        return fw.seal(
            "SafetyStatus",
            {
                "config_crc": config.crc() if config is not None else 0,
                "config_state": int(fw.config_state),
                "reset_reason": int(fw.reset_reason),
                "standing_ready": int(config is not None and config.standing_ready),
                "estop_by_owner": int(fw.estop_by_owner),
            },
        )
