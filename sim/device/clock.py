"""The device's own time: the caller's clock, except that it never runs
backwards (a step back counts as no time). In normal use the two are equal;
a clock that jumps back cannot freeze the pulses, the status or the
heartbeat timeout (issue 25, item 8)."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from sim.device import kernel

if TYPE_CHECKING:
    from sim.device.firmware import Firmware

log = logging.getLogger(__name__)


class DeviceClock:
    def __init__(self, fw: Firmware) -> None:
        self.fw = fw
        self.raw_high_us: int | None = None  # the highest clock reading so far
        self.back_ticks = 0  # ticks in a row that read the clock below it
        self.still_ticks = 0  # ticks in a row that read the same time
        self.device_us = 0
        self.last_tick_us: int | None = None
        self.step_us = 0  # this tick's bounded step (kernel.bounded_step_us)
        self.timer_step_us = 0  # the fallback timers' bounded step

    def device_time_us(self, raw_us: int, from_tick: bool = False) -> int:
        """The caller's clock reading as device time (see ``device_us``).

        Only ticks move it, and only by progress past the highest reading so
        far, so a reading that goes back (one bad tick) counts as no time and
        its return is not counted again. Frames and walker events take the
        time of the last tick plus their lead on its reading, at most
        kernel.MAX_TIMER_STEP_US (stamped early or late, they move nothing).
        A tick that reads the clock back
        is a clock fault, and two in a row re-base it (the clock stays back:
        no time counted for the step). A clock that stops (the same reading
        for FROZEN_TICKS ticks in a row) is a clock fault too; each further
        tick then counts as the loop's nominal period, so the swing end, the
        heartbeat timeout and the fallback's timers still run."""
        high = self.raw_high_us
        if high is None:
            self.raw_high_us = self.device_us = raw_us
            return raw_us
        if not from_tick:
            # Frames and events never move the clock: they take the last
            # tick's time plus how far past its reading they came, at most
            # the longest step a timer takes (a stamp from the future cannot
            # keep a session alive for longer than that).
            return self.device_us + min(max(raw_us - high, 0), kernel.MAX_TIMER_STEP_US)
        if raw_us > high:
            self.device_us += raw_us - high
            self.raw_high_us = raw_us
            if from_tick:
                self.back_ticks = self.still_ticks = 0
        elif from_tick and raw_us < high:
            self.back_ticks += 1
            if self.back_ticks == 1:
                self.clock_fault(raw_us - high)
            else:
                self.raw_high_us = raw_us
        elif from_tick:
            self.still_ticks += 1
            if self.still_ticks == kernel.FROZEN_TICKS:
                self.clock_fault(0)
            if self.still_ticks >= kernel.FROZEN_TICKS:
                self.device_us += kernel.NOMINAL_TICK_US
        return self.device_us

    def tick_steps(self, now_us: int) -> None:
        """This tick's bounded steps, from the interval since the last one."""
        last = self.last_tick_us
        interval_us = 0 if last is None else now_us - last
        if kernel.clock_fault(interval_us):
            self.clock_fault(interval_us)
        self.step_us = kernel.bounded_step_us(interval_us)
        self.timer_step_us = kernel.bounded_step_us(interval_us, kernel.MAX_TIMER_STEP_US)

    def clock_fault(self, interval_us: int) -> None:
        counts = self.fw.counts
        self.fw.count("clock_faults")
        if counts["clock_faults"] & (counts["clock_faults"] - 1) == 0:
            # 1st, 2nd, 4th, 8th ...: a loaded machine stalls often, and a
            # log line for each would bury the rest. A clock that went back is
            # a fault of the clock; a long interval is mostly the machine
            # stalling the loop (counted and flagged all the same).
            log.log(
                logging.WARNING if interval_us < 0 else logging.INFO,
                "device clock fault: tick interval %d us (%d so far)",
                interval_us,
                counts["clock_faults"],
            )
            self.fw.log_event(self.device_us, "clock_fault", interval_us=interval_us)
