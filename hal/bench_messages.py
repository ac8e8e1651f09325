"""The HIL bench's conversation with its bench plant (``sim.bench_plant``),
typed and versioned as the loop's messages are (``hal.ipc_messages``: the
same wire form and checks, a vocabulary of its own, so the plant's
``pulse`` is not the loop's).

From the plant (its stdout): :class:`PlantReady` or :class:`PlantError`
first, then :class:`RigSensors` at 20 Hz and a :class:`DeliveredPulse` for
every pulse its muscles got. To the plant (its stdin): the walker's
:class:`WalkerPhase` and, for ``pulsesync``, the device's own
:class:`PulseSync` reports. A line either end cannot read is logged and
dropped by the receiver, never acted on in part."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from hal.ipc_messages import Vocabulary


@dataclass(frozen=True)
class PlantReady:
    """The plant runs: where its pulses come from and whose clock they carry."""

    source: str
    clock: str  # "device" (pulsesync) or the capture's own
    width_resolution_us: float | None
    message_type: ClassVar[str] = "ready"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class PlantError:
    """Why the plant could not start (a bad pulse source or role list)."""

    detail: str
    message_type: ClassVar[str] = "error"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class RigSensors:
    """The rig's transducers: force per channel, knee flexion and buckling per leg."""

    t_s: float
    force_n: dict[int, float]
    knee_flexion_deg: dict[str, float]
    buckled: dict[str, bool]
    message_type: ClassVar[str] = "sensors"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class _OnePulse:
    channel: int
    t_s: float
    current_ma: float
    width_us: float | None


@dataclass(frozen=True)
class DeliveredPulse(_OnePulse):
    """A pulse the plant's muscles got, on the pulse source's clock."""

    message_type: ClassVar[str] = "pulse"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class WalkerPhase:
    """The walker's phase as the host reports it (a leg is loaded only upright)."""

    phase: str
    message_type: ClassVar[str] = "phase"
    version: ClassVar[int] = 1


@dataclass(frozen=True)
class PulseSync(_OnePulse):
    """A pulse the device reported delivering (``pulsesync``), on its clock:
    the same fields as :class:`DeliveredPulse`, the other direction."""

    message_type: ClassVar[str] = "pulse"
    version: ClassVar[int] = 1


FromPlant = PlantReady | PlantError | RigSensors | DeliveredPulse
ToPlant = WalkerPhase | PulseSync
FROM_PLANT: Vocabulary[FromPlant] = Vocabulary((PlantReady, PlantError, RigSensors, DeliveredPulse))
TO_PLANT: Vocabulary[ToPlant] = Vocabulary((WalkerPhase, PulseSync))
