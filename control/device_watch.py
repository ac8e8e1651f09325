"""The device's reports are the truth about what the patient gets. Every tick
the loop hands ``DeviceWatch`` what the device last said (``DeviceView``) and
what the host commands; the watch says what differs and what to do, and the
loop does it (so a device-side e-stop, a fallback, a reset, a swing the device
ended itself, or outputs that do not follow the commands all reach the state
machine and the supervisor within one status period).

Reported versus commanded: the device slews towards a demand within its
stored rates and reports its output every other status period (100 ms), so a
channel counts as *off* its command only when it lies outside every command
of the last ``FOLLOW_S`` by more than ``max(TOLERANCE_MA, TOLERANCE_FRACTION x
command)``, for ``RESEND_S`` on end (longer than a full 0–400 mA slew at
1200 mA/s plus one report period): the loop then sends the command again;
still off at ``FAULT_S``, it is a fault with its safe action (above the
command: the device is stimulating more than asked, e-stop; below it while
standing: the device is not following, hand over to the device's own
fallback; seated: e-stop). docs/safety.md rows 51-55.

Why a band of recent commands and not the latest one: a ramp (stand-up,
sit-down) changes the command every tick, and the device follows it at its
stored rate on a tick that counts at most a bounded step of time (a stalled
device loses the rest, on purpose: a clock jump must not move an output). On
a busy machine its output therefore trails a ramp by a few tenths of a
second. Against the latest command that lag read as "more than commanded"
for a whole second of a sit-down and e-stopped a patient on the way down
(measured: `fes demo` beside five busy processes, 66 mA delivered against
41.7 mA commanded, 25 mA behind a 73 mA/s ramp). A device that delivers
more than anything asked of it in the last ``FOLLOW_S`` is still caught,
``FOLLOW_S`` later than before (docs/safety.md row 54)."""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum

from hal.protocol import DeviceState, EStopSource, Phase, ResetReason

TOLERANCE_MA = 10.0
STALE_REPORTS_S = 0.3  # three report periods: older reports compare nothing
TOLERANCE_FRACTION = 0.1
RESEND_S = 0.5
FAULT_S = 1.0
# How long a command still counts as one the device may be delivering: the
# last second of a ramp (73 mA of the 3 s sit-down from 220 mA; the lag
# measured beside five busy processes was 0.30-0.35 s and growing slowly).
# A device that ignores a step down is caught FOLLOW_S + FAULT_S after it.
FOLLOW_S = 1.0


@dataclass(frozen=True)
class DeviceView:
    """What the device last reported (None: not reported yet)."""

    alive: bool
    state: DeviceState | None
    phase: Phase | None
    estop_source: EStopSource = EStopSource.UNSPECIFIED
    session_open: bool = True
    reset_reason: ResetReason | None = None
    reported_ma: Mapping[int, float] = field(default_factory=dict)
    swing_ended_by_device: bool = False  # DeviceStatus error flag bit 5
    reports_age_s: float = 0.0  # how old the channel reports are
    battery_low: bool = False  # DeviceStatus error flag bit 2
    battery_critical: bool = False  # bit 7: the device sits a standing patient down itself
    battery_time_left_min: float | None = None  # BatteryStatus, at the present load
    # a SafetyStatus (its reset_reason) has arrived since the device last
    # ended our session: until then a reset cannot be told from a link loss
    safety_current: bool = True


class Finding(Enum):
    DEVICE_ESTOP = "device_estop"  # latched by someone else (its button, another node)
    FALLBACK = "fallback"  # holding or ramping on its own: the host must take over
    DEVICE_DISARMED = "device_disarmed"  # disarmed itself (fallback done) while we stand
    DEVICE_RESET = "device_reset"  # restarted (watchdog, brown-out): outputs were cut
    SESSION_LOST = "session_lost"  # the device ended our session (seated, armed)
    SWING_ENDED = "swing_ended"  # the device ended a swing after its maximum
    RESEND = "resend"  # a channel off its command: send it again
    OVER_DELIVERY = "over_delivery"  # still off, above the command
    UNDER_DELIVERY = "under_delivery"  # still off, below the command


@dataclass(frozen=True)
class Observation:
    finding: Finding
    detail: str
    channel: int | None = None


@dataclass
class DeviceWatch:
    """Compares the device's word with the host's commands, tick by tick
    (``check``), and returns what the loop must act on (``Observation``)."""

    reset_reason_at_start: ResetReason | None = None
    _swing_flag: bool = False
    _off_since: dict[int, float] = field(default_factory=dict)
    _resent: set[int] = field(default_factory=set)
    _faulted: set[int] = field(default_factory=set)
    _recent: dict[int, CommandBand] = field(default_factory=dict)

    def start(self, view: DeviceView) -> None:
        self.reset_reason_at_start = view.reset_reason

    def clear_channels(self) -> None:
        """After a stop or a take-over: outputs are the device's, start afresh."""
        self._off_since.clear()
        self._resent.clear()
        self._faulted.clear()
        self._recent.clear()

    def check(
        self,
        t_s: float,
        view: DeviceView,
        commanded_ma: Mapping[int, float],
        host_standing: bool,
        host_swing: Phase | None,
        host_latched: bool,
        disarmed_by_host: bool,
    ) -> list[Observation]:
        out: list[Observation] = []
        if not view.alive or view.state is None:
            return out
        if (
            view.reset_reason is not None
            and self.reset_reason_at_start is not None
            and view.reset_reason is not self.reset_reason_at_start
        ):
            out.append(
                Observation(Finding.DEVICE_RESET, f"device reset ({view.reset_reason.name})")
            )
            self.reset_reason_at_start = view.reset_reason
            return out
        if view.state is DeviceState.ESTOP:
            if not host_latched:
                who = view.estop_source.name.lower()
                out.append(
                    Observation(Finding.DEVICE_ESTOP, f"emergency stop on the device ({who})")
                )
            return out
        if view.state.in_fallback:
            out.append(Observation(Finding.FALLBACK, f"device in {view.state.name}"))
            return out
        if view.state is DeviceState.DISARMED:
            if not view.safety_current:
                # Disarmed and our session gone: a reset (outputs cut, arm
                # only when asked) or a link loss (take over, re-arm)? The
                # device's next SafetyStatus says which; wait for it.
                return out
            if host_standing and not disarmed_by_host and not host_latched:
                out.append(Observation(Finding.DEVICE_DISARMED, "device disarmed itself"))
            elif not view.session_open and not disarmed_by_host and not host_latched:
                out.append(Observation(Finding.SESSION_LOST, "the device ended our session"))
            return out
        # On the flag's rising edge only: the device's phase lags the host's
        # own commands, so "device in STANCE while the host swings" alone is
        # every swing's first few milliseconds, not news.
        ended = view.swing_ended_by_device and not self._swing_flag
        self._swing_flag = view.swing_ended_by_device
        if ended and host_swing is not None:
            out.append(
                Observation(Finding.SWING_ENDED, "the device ended the swing after its maximum")
            )
        out.extend(self._channels(t_s, view, commanded_ma))
        return out

    def _channels(
        self, t_s: float, view: DeviceView, commanded_ma: Mapping[int, float]
    ) -> list[Observation]:
        out: list[Observation] = []
        bands = {
            ch: self._recent.setdefault(ch, CommandBand()).note(t_s, commanded)
            for ch, commanded in commanded_ma.items()
        }
        if view.reports_age_s > STALE_REPORTS_S:
            self._off_since.clear()  # no word from the device: nothing to compare
            return out
        for ch, commanded in commanded_ma.items():
            reported = view.reported_ma.get(ch)
            if reported is None:
                continue
            low_ma, high_ma = bands[ch]
            if low_ma - tolerance_ma(low_ma) <= reported <= high_ma + tolerance_ma(high_ma):
                self._off_since.pop(ch, None)
                self._resent.discard(ch)
                self._faulted.discard(ch)
                continue
            since = self._off_since.setdefault(ch, t_s)
            off_s = t_s - since
            what = f"channel {ch}: device delivers {reported:g} mA, commanded {commanded:g} mA"
            if off_s >= FAULT_S and ch not in self._faulted:
                self._faulted.add(ch)
                finding = Finding.OVER_DELIVERY if reported > high_ma else Finding.UNDER_DELIVERY
                out.append(Observation(finding, f"{what} for {off_s:.1f} s", ch))
            elif off_s >= RESEND_S and ch not in self._resent:
                self._resent.add(ch)
                out.append(Observation(Finding.RESEND, f"{what}: sent again", ch))
        return out


def tolerance_ma(commanded_ma: float) -> float:
    return max(TOLERANCE_MA, TOLERANCE_FRACTION * commanded_ma)


@dataclass
class CommandBand:
    """The lowest and highest command of the last ``FOLLOW_S`` on one
    channel, counting the one already in effect when that window began."""

    _changes: deque[tuple[float, float]] = field(default_factory=deque)

    def note(self, t_s: float, commanded_ma: float) -> tuple[float, float]:
        changes = self._changes
        if not changes or changes[-1][1] != commanded_ma:
            changes.append((t_s, commanded_ma))
        # Drop a change once a later one was already in effect FOLLOW_S ago.
        while len(changes) > 1 and changes[1][0] <= t_s - FOLLOW_S:
            changes.popleft()
        values = [ma for _, ma in changes]
        return min(values), max(values)
