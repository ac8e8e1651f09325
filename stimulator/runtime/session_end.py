"""Ending a session safely on Ctrl-C, SIGTERM or a closing console.

Stopping is not always safe: a standing patient whose quadriceps are cut
falls. So a request to end does not stop the loop; it asks the walker
program for its sit-down (the run button's own transition, taken on the
loop's thread between ticks, so it cannot race a state change), waits for
the patient to be seated, and only then lets the loop leave (the loop then
disarms the seated device). If the sit-down cannot finish in time (the
device lost, a swing that does not end), the loop leaves standing and hands
the patient to the device's own fallback (hold, then a controlled ramp).

Signal handlers only set a flag (:meth:`EndRequest.request`, one attribute
written: safe in a handler); the loop's ``until`` callback calls
:meth:`EndRequest.step`, which acts on it.

Nothing on this path depends on the terminal or a file (issue 29): what it
says goes through ``say`` (by default :func:`stimulator.safe_output.safe_print`,
which never raises; a ``say`` that raises anyway is logged and the sit-down
goes on), and a step that fails is logged and tried again on the next tick
until the sit-down's time is up, when the loop leaves and the device's
fallback takes the patient, as for a sit-down that does not finish."""

from __future__ import annotations

import logging
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import FrameType
from typing import TYPE_CHECKING

from control.walker_fsm import WalkerState
from hal.guard_log import GuardLog
from hal.protocol import Control, DeviceState, Phase
from hal.walker import InputEvent, InputEventKind
from stimulator.safe_output import safe_print

if TYPE_CHECKING:  # the loop (numpy, the controllers) is the caller's to import
    from control.device_watch import DeviceView
    from control.loop import HostLoop

log = logging.getLogger(__name__)

SIT_DOWN_MARGIN_S = 2.0
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
SIGNAL_WORDS = {signal.SIGINT: "Ctrl-C (SIGINT)", signal.SIGTERM: "SIGTERM"}


@dataclass
class EndRequest:
    """Why the session is to end (None: it is not), and the sit-down's progress."""

    why: str | None = None
    signum: int | None = None
    say: Callable[[str], None] = safe_print
    repeats: int = 0
    started_s: float | None = None
    from_state: str | None = None
    outcome: str | None = None
    notes: list[str] = field(default_factory=list)
    failures: int = 0  # steps that raised (logged); the sit-down went on
    # The console's pipe closed: what ``say`` would tell it goes to the log.
    owner_gone: bool = False
    # A step fails on every tick until fixed: one traceback per interval, not 50 a second.
    _step_guard: GuardLog = field(
        default_factory=lambda: GuardLog(log, "ending the session: a sit-down step"),
        init=False,
        repr=False,
        compare=False,
    )
    _say_guard: GuardLog = field(
        default_factory=lambda: GuardLog(log, "ending the session: saying what happens"),
        init=False,
        repr=False,
        compare=False,
    )

    def request(self, why: str, signum: int | None = None) -> None:
        if self.why is None:
            self.why, self.signum = why, signum
        else:
            self.repeats += 1

    def console_gone(self) -> None:
        """The console's pipe closed (killed, crashed, or a bench that went
        away): the session ends as on a signal, the program's sit-down first
        and the same bound, which a host state that comes and goes never
        restarts; nobody reads ``say`` any more, so the words go to the
        loop's log (its stderr: the session's loop-*.log under the
        console), which outlives the console. Called on the IPC reader's
        thread: two attributes written, as a signal handler does."""
        self.owner_gone = True
        self.request("the console is gone (its pipe closed)")

    @property
    def exit_code(self) -> int:
        return EXIT_CODES.get(signal.Signals(self.signum), 1) if self.signum else 0

    def step(self, loop: HostLoop) -> bool:
        """On the loop's thread between ticks: True once the loop may leave
        (seated, or the sit-down's time is up). Never raises: a step that
        fails is logged and the next tick tries again, until the sit-down's
        time is up (then the loop leaves and hands a standing patient to the
        device's fallback)."""
        if self.why is None:
            return False
        try:
            return self._step(loop)
        except Exception:
            self.failures += 1
            self._step_guard.failed(self.why)
            started = self.started_s
            if started is None:
                self.started_s = started = time.monotonic()
            if time.monotonic() - started > self._bound_s(loop):
                self.outcome = "sit-down not finished in time"
                return True
            return False

    def _step(self, loop: HostLoop) -> bool:
        state = loop.state
        now = time.monotonic()
        if self.started_s is None:
            self.started_s = now
            self.from_state = state.value
            if state is WalkerState.STANDBY and device_seated(loop):
                self.outcome = "seated"
                return True
            if state is WalkerState.STANDBY:
                self._note(
                    f"{self.why}: the device is still sitting the patient down: waiting for it "
                    f"before the session ends (at most {self._bound_s(loop):.0f} s)"
                )
            else:
                self._note(
                    f"{self.why}: the patient is standing ({state.value}): "
                    f"sitting him down before the session ends (about {self._bound_s(loop):.0f} s)"
                )
        if self.repeats:
            self.repeats = 0
            self._note(
                f"{self.why} again: the sit-down is under way; the walker's or the page's STOP "
                "stops at once"
            )
        if state is WalkerState.STANDBY and device_seated(loop):
            self.outcome = "sat down"
            return True
        # The host seated but the device not yet: a STANDBY it refused (a
        # 0 mA still on its way) sends the host back into the device's
        # sit-down, which only a loop that goes on ticking finishes (leaving
        # here fits a loaded run at stop 44 whose device log ended in
        # SIT_DOWN, the loop gone).
        if state in (WalkerState.STANCE, WalkerState.STAND_UP):
            # The run button's own transition (the state changes at once, so
            # the next step sees SIT_DOWN): the program's sit-down ramp, with
            # the supervisor's and the device's slew limits as always.
            loop.fsm.on_event(
                InputEvent(loop.now_s(), loop.fsm.run_handle, Control.RUN, InputEventKind.PRESS)
            )
        # A swing ends on its own (the program's swing time), then the run
        # press follows; SIT_DOWN just runs its ramp.
        if now - self.started_s > self._bound_s(loop):
            self.outcome = "sit-down not finished in time"
            self._note(
                f"the sit-down did not finish within {self._bound_s(loop):.0f} s "
                f"({state.value}): handing the patient to the device's fallback"
            )
            return True
        return False

    def _bound_s(self, loop: HostLoop) -> float:
        return sit_down_bound_s(loop)

    def _note(self, text: str) -> None:
        self.notes.append(text)
        if self.owner_gone:
            log.warning("%s", text)
            return
        try:
            self.say(text)
        except Exception:  # the words are lost, not the sit-down
            self._say_guard.failed(repr(text))


def says_seated(view: DeviceView) -> bool:
    """The device's report: the patient seated (phase STANDBY, or not armed
    and not holding him on its fallback). A device on its fallback (hold,
    then its own ramp) may be standing him: not seated, so neither the
    session's end nor its record says so while it does."""
    if view.state is not None and view.state.in_fallback:
        return False
    return view.phase in (None, Phase.STANDBY) or view.state is not DeviceState.ARMED


def sit_down_bound_s(loop: HostLoop) -> float:
    """The longest a sit-down may take from any upright state: a swing to
    its end, the quadriceps' return, the programme's sit-down ramp, and a
    margin."""
    p = loop.program
    return p.sit_down.ramp_s + p.limits.max_swing_s + p.step.quad_return_ramp_s + SIT_DOWN_MARGIN_S


def device_seated(loop: HostLoop) -> bool:
    """The device says the patient is seated, or cannot say (lost: waiting
    would not make it)."""
    view = loop.view
    return not view.alive or says_seated(view)


@contextmanager
def end_on_signals(end: EndRequest) -> Iterator[EndRequest]:
    """SIGINT and SIGTERM ask ``end`` to end the session (main thread only)."""

    def handler(signum: int, _frame: FrameType | None) -> None:
        end.request(SIGNAL_WORDS.get(signal.Signals(signum), f"signal {signum}"), signum)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield end
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
