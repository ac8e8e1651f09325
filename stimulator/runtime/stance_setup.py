"""The standing controller for a session (issue 26): from the patient's
profile (its ``standing:`` setup and each quadriceps' calibration) and the
sensors the session has, the ``control.stance_control.StanceControl`` the
host loop runs in STANCE; or why the programme's fixed levels stand the
patient instead, in one line the clinician can act on."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Literal

from control.intensity import Strategy
from control.program import Limits
from control.ptp_force import PtpForceFit
from control.stance_control import ControlledQuad, StanceControl
from control.standing import SENSOR_KINDS, NominalLeg, StandingController, StandingSettings
from stimulator.prescription.patient import PatientProfile

# What a patient can wear: the quadriceps force transducer is the bench's
# (docs/controllers.md), used only when asked for by name.
WEARABLE = ("emg", "knee_angle", "handle_load", "insole_load")


@dataclass(frozen=True)
class StanceChoice:
    control: StanceControl | None
    summary: str  # what stands the patient, and with which sensors


def stance_control_for(
    patient: PatientProfile,
    sensors: Mapping[int, Iterable[str]],
    strategy: Strategy | Literal["off"] | None = None,
    limits: Limits | None = None,
) -> StanceChoice:
    """``strategy`` None: the profile's. ``sensors``: the kinds this session
    delivers readings of (control.standing.SENSOR_KINDS), by channel.
    ``limits``: the programme's, which the device enforces: the controller
    moves no faster than the device will follow (a standing quadriceps
    falls no faster than its hold level over the minimum sit-down time),
    so what it commands is what the muscle gets."""
    by_channel = {ch: sorted(set(kinds)) for ch, kinds in sensors.items()}
    for kinds_of in by_channel.values():
        unknown = set(kinds_of) - set(SENSOR_KINDS)
        if unknown:
            raise ValueError(f"sensors {sorted(unknown)}: allowed {', '.join(SENSOR_KINDS)}")
    setup = patient.standing
    if setup is None:
        return StanceChoice(
            None,
            "programme levels: the profile has no standing: setup (holding force, margin)",
        )
    chosen = strategy or setup.strategy
    if chosen == "off":
        return StanceChoice(None, "programme levels: the standing controller is off")
    quads: list[ControlledQuad] = []
    unused: list[str] = []
    if any("knee_moment" in kinds_of for kinds_of in by_channel.values()):
        # The moment becomes a force over the quadriceps' moment arm, which a
        # profile does not hold (the evaluation's assumed leg does).
        unused.append("knee moment not used: the profile has no quadriceps moment arm")
        by_channel = {
            ch: [k for k in kinds_of if k != "knee_moment"] for ch, kinds_of in by_channel.items()
        }
    if setup.body_mass_kg is None or setup.walker_share is None:
        # A leg's load means something only against the load the set-up
        # assumed: the handles and the insoles both need the mass and share.
        for kind, what in (("handle_load", "handle loads"), ("insole_load", "insoles")):
            if any(kind in kinds_of for kinds_of in by_channel.values()):
                unused.append(
                    f"{what} not used: the profile's standing: setup has no body_mass_kg "
                    "and walker_share"
                )
        loads = ("handle_load", "insole_load")
        by_channel = {
            ch: [k for k in kinds_of if k not in loads] for ch, kinds_of in by_channel.items()
        }
        nominal = NominalLeg.measured(setup.holding_force_n)
    else:
        # The holding test's force stands; the mass and the walker's share
        # only scale the handles' load against the set-up's.
        nominal = replace(
            NominalLeg.measured(setup.holding_force_n),
            body_mass_kg=setup.body_mass_kg,
            walker_share=setup.walker_share,
        )
    for side in ("l", "r"):
        ch = patient.by_role(f"quad_{side}")
        model = patient.muscle_model(ch.channel)
        if model is None:
            return StanceChoice(
                None,
                f"programme levels: channel {ch.channel} ({ch.label}) has no recruitment "
                "and fatigue calibration (fes calibrate ramp, then fatigue)",
            )
        kinds = by_channel.get(ch.channel, [])
        cal = patient.calibration_for(ch.channel)
        ptp = cal.ptp_force if cal is not None else None
        fit = None if ptp is None else PtpForceFit(ptp.a, ptp.b, ptp.a_sd, ptp.b_sd, 0.0, 0.0, 0)
        settings = StandingSettings(margin=setup.margin, fatigue_pools=setup.fatigue_pools)
        if limits is not None:
            fall = max(ch.hold_current_ma, limits.min_stance_ma) / limits.min_sit_down_s
            i = settings.intensity
            settings = replace(
                settings,
                intensity=replace(
                    i,
                    max_rise_ma_per_s=min(i.max_rise_ma_per_s, limits.max_rise_ma_per_s),
                    max_fall_ma_per_s=min(i.max_fall_ma_per_s, limits.max_fall_ma_per_s, fall),
                ),
            )
        controller = StandingController(
            model,
            nominal,
            ch.ceiling_ma,
            chosen,
            [k for k in kinds if k != "emg" or fit is not None],
            settings,
            emg_reference_at_stance=True,
        )
        quads.append(ControlledQuad(ch.channel, side, controller, fit))
    control = StanceControl(quads, chosen)
    closed = chosen in ("feedback", "feedforward_feedback")
    used = (
        ", ".join(control.sensors) if control.sensors and closed else "no sensor (the model alone)"
    )
    return StanceChoice(
        control,
        f"standing controller {chosen} on {used}, margin {100 * setup.margin:.0f} % "
        f"above {setup.holding_force_n:g} N" + "".join(f"; {u}" for u in unused),
    )


def on_both_quads(patient: PatientProfile, kinds: Iterable[str]) -> dict[int, list[str]]:
    """The same sensor kinds on both quadriceps."""
    return {patient.by_role(f"quad_{side}").channel: list(kinds) for side in ("l", "r")}
