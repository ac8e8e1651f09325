"""The standing controller for a session (issue 26): from the patient's
profile (its ``standing:`` setup and each quadriceps' calibration) and the
sensors the session has, the ``control.stance_control.StanceControl`` the
host loop runs in STANCE; or why the programme's fixed levels stand the
patient instead, in one line the clinician can act on."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Literal

from control.intensity import Strategy
from control.ptp_force import PtpForceFit
from control.stance_control import ControlledQuad, StanceControl
from control.standing import SENSOR_KINDS, NominalLeg, StandingController, StandingSettings
from stimulator.patient import PatientProfile

# What a patient can wear: the quadriceps force transducer is the bench's
# (docs/controllers.md), used only when asked for by name.
WEARABLE = ("emg", "knee_angle")


@dataclass(frozen=True)
class StanceChoice:
    control: StanceControl | None
    summary: str  # what stands the patient, and with which sensors


def stance_control_for(
    patient: PatientProfile,
    sensors: Mapping[int, Iterable[str]],
    strategy: Strategy | Literal["off"] | None = None,
) -> StanceChoice:
    """``strategy`` None: the profile's. ``sensors``: the kinds this session
    delivers readings of (control.standing.SENSOR_KINDS), by channel."""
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
        controller = StandingController(
            model,
            NominalLeg.measured(setup.holding_force_n),
            ch.ceiling_ma,
            chosen,
            [k for k in kinds if k != "emg" or fit is not None],
            StandingSettings(margin=setup.margin),
            emg_reference_at_stance=True,
        )
        quads.append(ControlledQuad(ch.channel, side, controller, fit))
    control = StanceControl(quads, chosen)
    used = ", ".join(control.sensors) if control.sensors else "no sensor (the model alone)"
    return StanceChoice(
        control,
        f"standing controller {chosen} on {used}, margin {100 * setup.margin:.0f} % "
        f"above {setup.holding_force_n:g} N",
    )


def on_both_quads(patient: PatientProfile, kinds: Iterable[str]) -> dict[int, list[str]]:
    """The same sensor kinds on both quadriceps."""
    return {patient.by_role(f"quad_{side}").channel: list(kinds) for side in ("l", "r")}
