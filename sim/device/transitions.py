"""``DeviceState`` x ``Phase``: the one table of state changes, and the one
function that makes them.

Every write of ``Firmware.state`` goes through ``transition``: a change the
table does not list is refused (the state stays), logged and counted
(``refused_transitions``), so no path through the code can, say, re-arm a
latched e-stop. Staying in a state is no change and always allowed.

A change is listed with the phases it may happen in: a fallback starts only
with the patient standing (a seated one has his outputs switched off), its
ramp only from a standing phase. The phases themselves follow
``kernel.ALLOWED_PHASES`` for what a host or a programme asks; the device's
own phase changes (``phases.set_phase``) only ever go the safe way (to
STANCE, SIT_DOWN, STANDBY)."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from hal.protocol import DeviceState, Phase

if TYPE_CHECKING:
    from sim.device.firmware import Firmware

log = logging.getLogger(__name__)

ANY_PHASE = frozenset(Phase)
STANDING = frozenset(p for p in Phase if p.is_standing)

D, A, H, R, E = (
    DeviceState.DISARMED,
    DeviceState.ARMED,
    DeviceState.FALLBACK_HOLD,
    DeviceState.FALLBACK_RAMP,
    DeviceState.ESTOP,
)

# (from, to) -> the phases the change may happen in. Why each is there:
TRANSITIONS: dict[tuple[DeviceState, DeviceState], frozenset[Phase]] = {
    (D, A): ANY_PHASE,  # Arm (host, run button, a programme selected seated)
    (D, E): ANY_PHASE,  # any stop, and a latch kept over a restart
    (A, D): ANY_PHASE,  # Disarm seated, host lost seated, leaving local mode, brown-out
    (A, E): ANY_PHASE,
    (A, H): STANDING,  # host lost standing: hold, then ramp
    (A, R): STANDING,  # host lost on the way down, or the battery's sit-down
    (H, R): STANDING,  # the hold's grace is over
    (H, A): STANDING,  # the host took the fallback over
    (R, A): STANDING,
    (H, E): ANY_PHASE,
    (R, E): ANY_PHASE,
    (H, D): ANY_PHASE,  # brown-out
    (R, D): ANY_PHASE,  # the ramp is down; brown-out
    (E, D): ANY_PHASE,  # ResetEmergencyStop; brown-out
}


def allowed(old: DeviceState, new: DeviceState, phase: Phase) -> bool:
    return old is new or phase in TRANSITIONS.get((old, new), frozenset())


def transition(fw: Firmware, new: DeviceState, now_us: int, why: str) -> bool:
    """``fw.state`` becomes ``new`` if the table allows it (True), else it
    stays and the refusal is logged (False)."""
    old = fw.state
    if not allowed(old, new, fw.phase):
        fw.count("refused_transitions")
        log.error("state change refused: %s -> %s in %s (%s)", old.name, new.name, fw.phase, why)
        fw.log_event(
            now_us, "transition_refused", old=old.name, new=new.name, phase=fw.phase.name, why=why
        )
        return False
    fw.state = new
    return True
