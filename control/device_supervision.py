"""Who has the patient, and how far the host may trust what it was told: the
host loop's supervision of the device as one pure state machine.

The device's reports are the truth (``control.device_watch``), but a report
lags the commands: an Arm is acked before the status that says ARMED, a reset
of the e-stop is acked while the statuses already on their way still say
ESTOP, and a take-over or a hand-over changes who commands the outputs before
any report can say so. ``Supervision`` is what the host knows beyond the
reports, in three independent parts:

* ``authority``: ``HOST`` (the host commands; the device's DISARMED is news),
  ``DISARMED_BY_HOST`` (the host disarmed it, reset its e-stop, or saw it
  restart: its DISARMED is expected, arm only when asked) or ``HANDED_OVER``
  (the device's own fallback has the patient: no commands until an Arm);
* ``reset``: ``IDLE``, ``SENT`` (the host asked the device to reset its
  e-stop: the latch is ours, not news) or ``CONFIRMING`` (acked: ESTOP
  reports are old news until one says otherwise, for at most RESET_REPORT_S);
* the take-over of a link-loss fallback: pending from the attempt until the
  device answers it (attempts at most every TAKEOVER_RETRY_S), and the trust
  of an Arm's ack (``arm_acked_s``) for ARM_ACK_TRUST_S while the device's
  status still says DISARMED.

``step(state, stimulus, t_s)`` is the whole machine: a stimulus is the
device's view at a tick, one of the watch's findings, or something the host
did or heard back (a reset asked for, an Arm acked...); the answer is the new
state and the actions the loop carries out, in order. No I/O and no clock
here: the loop owns both.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum

from control.device_watch import DeviceView, Finding, Observation
from hal.protocol import DeviceState, Phase

__all__ = [
    "ARM_ACK_TRUST_S",
    "RESET_REPORT_S",
    "TAKEOVER_RETRY_S",
    "Action",
    "ArmAcked",
    "Authority",
    "DisarmRequested",
    "HandOver",
    "LatchSupervisor",
    "ResetAnswered",
    "ResetPhase",
    "ResetRequested",
    "ResumeDevicePhase",
    "Seen",
    "SendReset",
    "SetWalkerArmed",
    "Stimulus",
    "StopWalker",
    "Supervision",
    "TakeOver",
    "TakeoverAnswered",
    "step",
]

ARM_ACK_TRUST_S = 0.3  # three status periods: by then the device has reported its state
# After a reset's ack, the device's ESTOP reports are taken as old news until
# one says otherwise, for at most this long (then an ESTOP is a new stop).
RESET_REPORT_S = 0.3
TAKEOVER_RETRY_S = 0.5
NEVER_S = -1e9

BATTERY_HAND_OVER = "battery critical: the device sits the patient down itself"
HANDED_OVER_LATCH = "handed over to the device's fallback"
FALLBACK_SAT_DOWN = "the device's fallback sat the patient down"


class Authority(Enum):
    HOST = "host"
    DISARMED_BY_HOST = "disarmed_by_host"
    HANDED_OVER = "handed_over"


class ResetPhase(Enum):
    IDLE = "idle"
    SENT = "sent"
    CONFIRMING = "confirming"


@dataclass(frozen=True)
class Supervision:
    authority: Authority = Authority.HOST
    reset: ResetPhase = ResetPhase.IDLE
    reset_acked_s: float | None = None  # when the reset was acked (CONFIRMING only)
    arm_acked_s: float | None = None  # when an Arm was acked; None: no ack to trust
    takeover_pending: bool = False
    last_takeover_s: float = NEVER_S

    def __post_init__(self) -> None:
        if (self.reset is ResetPhase.CONFIRMING) != (self.reset_acked_s is not None):
            raise ValueError("a reset's ack time is known exactly while it is confirmed")

    @property
    def reset_pending(self) -> bool:
        """The device's ESTOP is the host's own until it confirms the reset."""
        return self.reset is not ResetPhase.IDLE

    @property
    def disarmed_by_host(self) -> bool:
        """The device's DISARMED (or its ended session) is expected, not news."""
        return self.authority is not Authority.HOST

    @property
    def handed_over(self) -> bool:
        return self.authority is Authority.HANDED_OVER

    @property
    def may_command(self) -> bool:
        """Commands reach the outputs: neither a take-over under way nor the
        device's fallback in charge."""
        return not self.takeover_pending and self.authority is not Authority.HANDED_OVER

    def armed(self, view: DeviceView) -> bool:
        """Armed by the device's word, or by the ack of an Arm whose status
        has not arrived yet; never while a take-over is under way."""
        by_word = view.state is DeviceState.ARMED or self.arm_acked_s is not None
        return by_word and not self.takeover_pending


# ------------------------------------------------------------- stimuli
@dataclass(frozen=True)
class ResetRequested:
    """The clinician reset the e-stop; ``device_in_estop``: the device's
    latch is set too, so a reset goes to it."""

    device_in_estop: bool


@dataclass(frozen=True)
class ResetAnswered:
    ok: bool


@dataclass(frozen=True)
class ArmAcked:
    pass


@dataclass(frozen=True)
class DisarmRequested:
    pass


@dataclass(frozen=True)
class TakeoverAnswered:
    ok: bool


@dataclass(frozen=True)
class Seen:
    """One of the device watch's findings, with what the host knew then:
    ``latched`` (its supervisor's stop) and ``standing`` (the walker is not
    in standby)."""

    observation: Observation
    view: DeviceView
    latched: bool
    standing: bool


Stimulus = (
    DeviceView
    | ResetRequested
    | ResetAnswered
    | ArmAcked
    | DisarmRequested
    | TakeoverAnswered
    | Seen
)


# ------------------------------------------------------------- actions
@dataclass(frozen=True)
class SetWalkerArmed:
    """What the walker state machine is to believe about arming."""

    armed: bool


@dataclass(frozen=True)
class SendReset:
    """Ask the device to reset its e-stop (opening a session first if it has
    ended ours); the answer comes back as ``ResetAnswered``."""


@dataclass(frozen=True)
class TakeOver:
    """Take the patient back from the device's link-loss fallback: a new
    session and Arm, the rate limits from the device's reported output, the
    walker resumed in ``resume_phase`` (None: it stays where it is); the
    answer comes back as ``TakeoverAnswered``."""

    why: str
    resume_phase: Phase | None


@dataclass(frozen=True)
class HandOver:
    """Leave the patient to the device's fallback: stop commanding, end the
    session, the walker to standby."""

    why: str


@dataclass(frozen=True)
class LatchSupervisor:
    why: str


@dataclass(frozen=True)
class StopWalker:
    """The walker state machine to standby: the outputs are off."""

    why: str


@dataclass(frozen=True)
class ResumeDevicePhase:
    """The device's phase is the truth: the walker resumes from it."""

    why: str


Action = (
    SetWalkerArmed
    | SendReset
    | TakeOver
    | HandOver
    | LatchSupervisor
    | StopWalker
    | ResumeDevicePhase
)
Step = tuple[Supervision, tuple[Action, ...]]


# ---------------------------------------------------------------- step
def step(state: Supervision, stimulus: Stimulus, t_s: float) -> Step:
    """The new state and the actions for the loop, in order."""
    if isinstance(stimulus, DeviceView):
        return _report(state, stimulus, t_s)
    if isinstance(stimulus, Seen):
        return _seen(state, stimulus, t_s)
    if isinstance(stimulus, ResetRequested):
        after = replace(state, authority=_disarmed(state.authority), arm_acked_s=None)
        if not stimulus.device_in_estop:
            return after, ()
        if state.reset is ResetPhase.CONFIRMING:
            # Asked again before a report confirmed the first: the first
            # ack's time still bounds how long ESTOP reports are old news.
            return after, (SendReset(),)
        return replace(after, reset=ResetPhase.SENT), (SendReset(),)
    if isinstance(stimulus, ResetAnswered):
        # Acked: pending until a report says the device is reset (its status
        # sent before the reset still says ESTOP and is not a new stop).
        # Failed: the device is still stopped, and says so.
        if stimulus.ok:
            return replace(state, reset=ResetPhase.CONFIRMING, reset_acked_s=t_s), ()
        return replace(state, reset=ResetPhase.IDLE, reset_acked_s=None), ()
    if isinstance(stimulus, ArmAcked):
        return replace(state, authority=Authority.HOST, arm_acked_s=t_s), ()
    if isinstance(stimulus, DisarmRequested):
        return replace(state, authority=_disarmed(state.authority), arm_acked_s=None), ()
    if isinstance(stimulus, TakeoverAnswered):
        after = replace(state, takeover_pending=False)
        return after, ((ResumeDevicePhase("taken over"),) if stimulus.ok else ())
    raise TypeError(f"not a supervision stimulus: {stimulus!r}")


def _disarmed(authority: Authority) -> Authority:
    # A hand-over ends only with an Arm: disarming meanwhile keeps it.
    return authority if authority is Authority.HANDED_OVER else Authority.DISARMED_BY_HOST


def _report(state: Supervision, view: DeviceView, t_s: float) -> Step:
    acked = state.reset_acked_s
    if acked is not None and (view.state is not DeviceState.ESTOP or t_s - acked > RESET_REPORT_S):
        state = replace(state, reset=ResetPhase.IDLE, reset_acked_s=None)
    # The ack stands in for the status that follows it only: a disarm (ours,
    # the console's, the device's own) sent right after it must not leave
    # the walker believing it is armed.
    arm_acked = state.arm_acked_s
    if arm_acked is not None and (
        view.state is not DeviceState.DISARMED or t_s - arm_acked > ARM_ACK_TRUST_S
    ):
        state = replace(state, arm_acked_s=None)
    return state, (SetWalkerArmed(state.armed(view)),)


def _seen(state: Supervision, seen: Seen, t_s: float) -> Step:
    obs, view = seen.observation, seen.view
    finding = obs.finding
    if finding is Finding.DEVICE_RESET:
        # The outputs were cut by the restart: armed only when asked.
        return replace(state, authority=_disarmed(state.authority)), ()
    if finding is Finding.FALLBACK and view.battery_critical:
        # The device's own sit-down before its pack gives out: it refuses a
        # take-over (Arm: BATTERY), so the host stops commanding.
        if state.handed_over:
            return state, ()
        return _hand_over(state, BATTERY_HAND_OVER)
    if finding is Finding.FALLBACK:
        if state.handed_over:
            return state, ()
        return _take_over(state, seen, t_s, f"{obs.detail} after a link loss: taking over")
    if finding is Finding.DEVICE_DISARMED:
        why = "device disarmed itself after a link loss: standby, re-armed"
        after, actions = _take_over(state, seen, t_s, why)
        return after, (StopWalker(FALLBACK_SAT_DOWN), *actions)
    if finding is Finding.SESSION_LOST:
        why = "the link was lost while seated: a new session, re-armed"
        return _take_over(state, seen, t_s, why)
    if finding is Finding.UNDER_DELIVERY and seen.standing:
        # Standing on a device that does not follow: its own fallback (hold
        # at the stored level, then a controlled sit-down) is the safest
        # thing left; the host stops commanding and does not take over.
        why = f"{obs.detail}: the device does not follow, its fallback sits him down"
        after, actions = _hand_over(state, why)
        return after, (*actions, LatchSupervisor(HANDED_OVER_LATCH))
    return state, ()


def _hand_over(state: Supervision, why: str) -> Step:
    return replace(state, authority=Authority.HANDED_OVER), (HandOver(why),)


def _take_over(state: Supervision, seen: Seen, t_s: float, why: str) -> Step:
    """During the fallback's hold or ramp the walker resumes at the device's
    phase and levels (no jump); after it has sat the patient down, the
    programme restarts from standby, armed."""
    view = seen.view
    if seen.latched or state.takeover_pending or not view.alive or state.handed_over:
        return state, ()
    if t_s - state.last_takeover_s < TAKEOVER_RETRY_S:
        return state, ()
    resume = None
    if view.state in (DeviceState.FALLBACK_HOLD, DeviceState.FALLBACK_RAMP):
        resume = view.phase or Phase.STANCE
    after = replace(state, takeover_pending=True, last_takeover_s=t_s)
    return after, (TakeOver(why, resume),)
