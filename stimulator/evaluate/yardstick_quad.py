"""The yardsticks (stimulator.evaluate.evaluation_baselines) where the
product's stance control runs a quadriceps' controller (issue 26, item 2:
one controller code path). ``fes evaluate``'s loop path drives the oracle
and the clinician policy through the same ``HostLoop``, ``StanceControl``,
supervisor, link and device as a controller: the stance control hands over
to it bumplessly, steps it each tick, lets the supervisor bound what it
asks for, and tells it what went out.

A ``YardstickQuad`` is a ``StandingController`` to the stance control (its
fatigue model follows what is sent, so the console's capacity and the
swing's support levels stay the model's); its current is the yardstick's.
The oracle's truth comes as a bench-only reading (control.stance_control.
BenchTruth) to the quadriceps' ``truth_sink``, never in the frame. Bench
code: nothing in the product builds one."""

from __future__ import annotations

import math

from control.intensity import ControlOutput
from control.muscle_model import MuscleModel
from control.standing import NominalLeg, SensorFrame, StandingController
from stimulator.evaluate.evaluation_baselines import ClinicianPolicy, ConstantLevel, Oracle

Yardstick = Oracle | ClinicianPolicy | ConstantLevel


class YardstickQuad(StandingController):
    def __init__(
        self, policy: Yardstick, model: MuscleModel, nominal: NominalLeg, ceiling_ma: float
    ) -> None:
        # "open_loop_max": the inner controller only keeps the books (the
        # fatigue model, the present command); it never chooses a current.
        super().__init__(model, nominal, ceiling_ma, "open_loop_max", ())
        self.policy = policy
        self._begun = False

    def begin(self, t_s: float, current_ma: float | None = None) -> None:
        super().begin(t_s, current_ma)
        if not self._begun:  # the yardstick's clock starts with the stance, once
            self._begun = True
            self.policy.begin(t_s)

    def step(self, t_s: float, frame: SensorFrame) -> ControlOutput:
        ctrl = self.intensity
        if isinstance(self.policy, Oracle):
            # Its fast law goes on from what the supervisor let through.
            self.policy.current_ma = ctrl.current_ma
        wanted = self.policy.step(t_s, frame).current_ma
        ctrl.follow(t_s, wanted)
        return ControlOutput(
            current_ma=ctrl.current_ma,
            mode="yardstick",
            phi_hat=ctrl.phi_hat,
            saturated=ctrl.current_ma >= ctrl.ceiling_ma - 1e-9,
            faults=(),
            seconds_left=math.inf,  # a yardstick forecasts nothing
        )
