"""The output stage: the accepted demand slewed within the stored rates, and
the pulse trains (aligned to the arm epoch, continuous across changes)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hal.protocol import DeviceState
from sim.device import kernel
from sim.device.data import ChannelState, Tx
from sim.device.transitions import transition

if TYPE_CHECKING:
    from sim.device.firmware import Firmware

CATCH_UP_LIMIT_US = 500_000


class Outputs:
    def __init__(self, fw: Firmware) -> None:
        self.fw = fw

    def targets(self) -> dict[int, float]:
        return {c: ch.target_ma for c, ch in self.fw.channels.items()}

    def zero_all(self) -> None:
        for ch in self.fw.channels.values():
            ch.target_ma = ch.output_ma = 0.0
            ch.next_pulse_us = ch.last_pulse_us = None
            ch.stood = False

    def arm_outputs(self, now_us: int) -> None:
        """DISARMED -> ARMED: outputs from 0, pulse trains from this instant."""
        self.zero_all()
        self.fw.train_epoch_us = now_us
        for ch in self.fw.channels.values():
            ch.next_pulse_us = self.first_pulse(ch, now_us)
        transition(self.fw, DeviceState.ARMED, now_us, "armed")

    def first_pulse(self, ch: ChannelState, now_us: int) -> int:
        """Trains are aligned to the arm epoch plus the channel's programmed
        offset, so channels at one frequency fire in their programmed order."""
        origin = self.fw.train_epoch_us + ch.offset_us
        if now_us <= origin:
            return origin
        k = -(-(now_us - origin) // ch.period_us)
        return origin + k * ch.period_us

    def slew(self) -> None:
        fw = self.fw
        dt_s = fw.clock.step_us / 1e6
        outputs_on = fw.state is DeviceState.ARMED or fw.state.in_fallback
        sit_ms = fw.config.min_sit_down_ms if fw.config is not None else 1
        phase = fw.phase
        scale = fw.faults.output_scale
        for ch in fw.channels.values():
            safety = ch.safety
            if not outputs_on or safety is None:
                ch.output_ma, ch.stood = 0.0, False
                continue
            target = ch.target_ma * scale.get(ch.channel, 1.0) if scale else ch.target_ma
            # An output at its demand stays there (slew returns the demand,
            # and an output is already rounded): most ticks of a stand, and
            # the device's tick is most of a simulated stand's CPU.
            if target != ch.output_ma:
                ch.output_ma = round(
                    kernel.slew(ch.output_ma, target, dt_s, safety, phase, sit_ms, ch.stood), 3
                )
            ch.stood = kernel.still_stood(ch.stood, ch.output_ma, safety, phase)

    def pulses(self, now_us: int) -> list[Tx]:
        fw = self.fw
        out: list[Tx] = []
        for ch in fw.channels.values():
            if ch.next_pulse_us is None:
                continue
            if now_us - ch.next_pulse_us > CATCH_UP_LIMIT_US:
                # The loop stalled (a starved virtual device): the output
                # stage's timer kept pulsing at the last output, as a real
                # one does, so the muscle got those pulses; the host hears
                # of the last CATCH_UP_LIMIT_US of them only.
                fw.count("pulse_overruns")
                amplitude = round(ch.output_ma, 1)
                while ch.next_pulse_us < now_us - CATCH_UP_LIMIT_US:
                    if amplitude > 0:
                        fw.battery.pulse(amplitude, ch.pulse_width_us)
                        fw.unreported_pulses.append((ch.channel, ch.next_pulse_us, amplitude))
                    ch.next_pulse_us += ch.period_us
            while ch.next_pulse_us <= now_us:
                amplitude = round(ch.output_ma, 1)
                if amplitude > 0:
                    ch.last_pulse_us = ch.next_pulse_us
                    fw.battery.pulse(amplitude, ch.pulse_width_us)
                    out.append(
                        fw.seal(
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
