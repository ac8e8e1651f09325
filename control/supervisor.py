"""The host safety supervisor. It sits between whatever decides intensities
(the walker state machine, later the controllers) and the link, knows nothing
of how they decide, and checks every demanded current set before it leaves:

1. an e-stop latch: all 0 until an explicit reset;
2. every current within 0 .. min(clinician ceiling, hardware maximum);
3. r.m.s. current within the configured IEC limit for the channel's pulse
   width and frequency (charge per pulse is bounded by the ceiling already);
4. no step unless standing: a peroneal channel only during a swing of its own
   side, so at most one swing at a time;
5. swing time bounded: a swing longer than max_swing_s is cut (peroneal off,
   that quadriceps back at its floor);
6. never both quadriceps off while standing: in STANCE and SWING every
   quadriceps not swinging stays at least at min_stance_ma;
7. intensity rises at most max_rise_ma_per_s (rule 6 may override it for a
   quadriceps that has already stood, the landing leg after its swing: not
   falling outranks comfort; one that has not stood yet rises to its floor
   at the rise rate, so a stand-up cannot be skipped).

Each correction is a violation string naming the rule, the channel and the
values, so it can be logged and shown."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from control.program import Limits
from hal.profile import HardwareProfile
from hal.protocol import Phase

SWING_SIDE = {Phase.SWING_LEFT: "l", Phase.SWING_RIGHT: "r"}
UPRIGHT = (Phase.STANCE, Phase.SWING_LEFT, Phase.SWING_RIGHT)
RESOLUTION_MA = 0.1  # current resolution on the wire (catalog: 0.1 mA steps)


@dataclass
class Approved:
    """What the supervisor lets through for one tick, and why it changed it."""

    t_s: float
    phase: Phase
    currents_ma: dict[int, float]
    violations: list[str] = field(default_factory=list)
    swing_cut: bool = False
    latched: bool = False


class SafetySupervisor:
    """The rules of this module's docstring, applied to every demand
    (``check``): it returns the approved currents and the violations it
    corrected; ``emergency_stop`` latches it until ``reset``."""

    def __init__(
        self,
        hardware: HardwareProfile,
        channels: Mapping[str, int],
        ceilings_ma: Mapping[int, float],
        pulse_width_us: Mapping[int, float],
        frequency_hz: Mapping[int, float],
        limits: Limits,
    ) -> None:
        self.hardware = hardware
        self.role_of = {ch: role for role, ch in channels.items()}
        self.channels = dict(channels)
        self.ceilings_ma = dict(ceilings_ma)
        self.pulse_width_us = dict(pulse_width_us)
        self.frequency_hz = dict(frequency_hz)
        self.limits = limits
        self.latched: str | None = None
        self._last: dict[int, float] = dict.fromkeys(self.role_of, 0.0)
        # Quadriceps at their stance floor since they last sat (rule 7).
        self._stood: dict[int, bool] = dict.fromkeys(self.role_of, False)
        self._last_t: float | None = None
        self._phase = Phase.STANDBY
        self._phase_since = 0.0

    def emergency_stop(self, reason: str) -> None:
        if self.latched is None:
            self.latched = reason

    def reset(self) -> None:
        self.latched = None

    def sync_outputs(self, outputs_ma: Mapping[int, float]) -> None:
        """Rise limits from what the device delivers (after a take-over or a
        stop), not from what the host last demanded."""
        for ch in self._last:
            self._last[ch] = float(outputs_ma.get(ch, 0.0))
            self._stood[ch] = self._last[ch] >= self.limits.min_stance_ma - RESOLUTION_MA

    def max_current_ma(self, channel: int) -> float:
        ceiling = min(self.ceilings_ma.get(channel, 0.0), self.hardware.ranges.current.max_ma)
        duty = self.pulse_width_us.get(channel, 300) * 1e-6 * self.frequency_hz.get(channel, 50)
        rms_cap = self.hardware.electrical_safety.max_rms_current_ma / math.sqrt(duty)
        return min(ceiling, rms_cap)

    def check(self, t_s: float, phase: Phase, demand_ma: Mapping[int, float]) -> Approved:
        if phase is not self._phase:
            self._phase, self._phase_since = phase, t_s
        dt = 0.0 if self._last_t is None else max(0.0, t_s - self._last_t)
        out = Approved(t_s, phase, {})
        if self.latched is not None:
            out.currents_ma = dict.fromkeys(self.role_of, 0.0)
            out.latched = True
            out.violations.append(f"e-stop latched ({self.latched}): all outputs 0")
            self._stood = dict.fromkeys(self.role_of, False)
            return self._commit(out, t_s)
        for ch in demand_ma:
            if ch not in self.role_of:
                out.violations.append(f"channel {ch}: not in the channel map, refused")
        swing_side = SWING_SIDE.get(phase)
        if swing_side and t_s - self._phase_since > self.limits.max_swing_s:
            out.swing_cut = True
            out.violations.append(
                f"swing {swing_side}: longer than {self.limits.max_swing_s:g} s, ended"
            )
            swing_side = None
        for ch, role in self.role_of.items():
            value = float(demand_ma.get(ch, 0.0))
            if not math.isfinite(value) or value < 0:
                out.violations.append(f"{role} (ch {ch}): demand {value} invalid, 0 used")
                value = 0.0
            cap = self.max_current_ma(ch)
            if value > cap:
                out.violations.append(
                    f"{role} (ch {ch}): {value:g} mA above its limit {cap:g} mA, clamped"
                )
                value = cap
            if role.startswith("peroneal") and value > 0 and role[-1] != swing_side:
                why = "no step unless standing in a swing of that side"
                out.violations.append(f"{role} (ch {ch}): {value:g} mA refused: {why}")
                value = 0.0
            rise_cap = self._last[ch] + self.limits.max_rise_ma_per_s * dt
            upright_quad = phase in UPRIGHT and role.startswith("quad") and role[-1] != swing_side
            stood = self._stood.get(ch, False)
            if upright_quad and stood:
                # Reaching the stance floor at once is rule 6, not a rise to limit.
                rise_cap = max(rise_cap, min(self.limits.min_stance_ma, cap))
            # Demand and last value are both on the 0.1 mA grid (each rounded
            # either way): their difference may exceed the exact rate by a
            # full step, which is no rise beyond the limit (a full walk saw
            # "45.4 limited to 45.3").
            if value > rise_cap + RESOLUTION_MA + 1e-9:
                out.violations.append(
                    f"{role} (ch {ch}): rise to {value:g} mA limited to {rise_cap:.1f} mA"
                )
                value = rise_cap
            if (
                phase in UPRIGHT
                and role.startswith("quad")
                and role[-1] != swing_side
                and value < self.limits.min_stance_ma
            ):
                floor = min(self.limits.min_stance_ma, cap)
                if stood:
                    out.violations.append(
                        f"{role} (ch {ch}): {value:g} mA would let the knee "
                        f"buckle while standing, held at {floor:g} mA"
                    )
                    value = floor
                elif value < min(floor, rise_cap) - RESOLUTION_MA:
                    value = min(floor, rise_cap)
                    out.violations.append(
                        f"{role} (ch {ch}): not stood up yet, rising to its stance floor "
                        f"{floor:g} mA at the rise rate ({value:.1f} mA now)"
                    )
            out.currents_ma[ch] = round(value, 1)
            if role.startswith("quad"):
                own_swing = role[-1] == SWING_SIDE.get(phase)
                if phase is Phase.STANDBY:
                    self._stood[ch] = False
                elif value >= self.limits.min_stance_ma - RESOLUTION_MA:
                    self._stood[ch] = True
                elif not own_swing:
                    self._stood[ch] = False
        return self._commit(out, t_s)

    def _commit(self, out: Approved, t_s: float) -> Approved:
        self._last = dict(out.currents_ma)
        self._last_t = t_s
        return out
