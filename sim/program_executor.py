"""The device's local-mode programme executor: the stored programme run on the
walker handle units plugged into the stimulator, with no host.

It is the host's walker state machine itself (``hal.walker_core.WalkerCore``,
on the ``CoreProgram`` decoded from the program image), behind the same input
conditioning the host loop applies to link inputs (no second debounce, the
programme's repeat timing, stuck-input detection) and the same walker
emergency stop (both swing buttons within 0.3 s). What it demands goes
through the device's safety kernel like any host command (``sim.firmware``
applies it); it never touches an output itself."""

from __future__ import annotations

from dataclasses import dataclass, field

from hal.events import EventKind
from hal.program_image import ProgramImage
from hal.protocol import Control, Handle, ProgramActivity
from hal.walker import InputConditioner, InputEvent, InputEventKind, RawInput
from hal.walker_core import (
    Demand,
    EstopChord,
    FsmEvent,
    ProgramKind,
    WalkerCore,
    conditioner_settings,
)


@dataclass
class Step:
    """What one executor tick asks of the device."""

    demand: Demand
    inputs: list[InputEvent] = field(default_factory=list)
    estop: bool = False  # the walker's emergency stop chord
    arm: bool = False  # the run button while disarmed: arm (a second press stands)


class LocalExecutor:
    def __init__(self, slot: int, image: ProgramImage, ceilings_ma: dict[int, float]) -> None:
        self.slot = slot
        self.image = image
        self.core = WalkerCore(image.core, image.roles, ceilings_ma, image.run_handle)
        self.conditioner = InputConditioner(conditioner_settings(image.core))
        self.chord = EstopChord()

    @property
    def kind(self) -> ProgramKind:
        return self.image.core.kind

    def feed(self, handle: Handle, control: Control, pressed: bool, t_s: float) -> None:
        self.conditioner.feed(RawInput(t_s, handle, control, pressed))

    def tick(self, t_s: float) -> Step:
        step = Step(Demand(t_s, self.core.state, {}))
        for ev in self.conditioner.tick(t_s):
            step.inputs.append(ev)
            if self.chord.is_chord(ev):
                # Standing: a controlled sit-down; seated: a stop (walker_stop).
                if self.core.walker_stop(t_s, "both swing buttons"):
                    step.estop = True
                    self.core.armed = False
                    self.core.emergency_stop(t_s, "both swing buttons")
                continue
            if (
                not self.core.armed
                and ev.kind is InputEventKind.PRESS
                and ev.control is Control.RUN
                and ev.handle is self.core.run_handle
            ):
                # Disarmed (after a restart or an e-stop reset): the first
                # press arms, a second one starts the programme.
                step.arm = True
                continue
            self.core.on_event(ev)
        step.demand = self.core.tick(t_s)
        return step

    def refused(self, t_s: float, why: str) -> FsmEvent:
        """The kernel refused the phase the programme asked for: the
        programme goes back to where the device is (a swing ends, a stand-up
        does not start)."""
        core = self.core
        if core.state.phase.swing_side:
            core.end_swing_now(t_s, f"the device refused the swing: {why}")
        else:
            core.emergency_stop(t_s, f"the device refused {core.state.value}: {why}")
        return FsmEvent(t_s, EventKind.REFUSED, why)

    def activity(self, t_s: float) -> ProgramActivity:
        return ProgramActivity(int(self.core.activity(t_s)))

    @property
    def count_done(self) -> int:
        if self.kind is ProgramKind.STAND:
            return self.core.bouts_done
        if self.kind is ProgramKind.SIT:
            return self.core.repetitions_done
        return 0

    @property
    def count_total(self) -> int:
        spec = self.image.core
        return spec.bouts if self.kind is ProgramKind.STAND else spec.repetitions
