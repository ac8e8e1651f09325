"""What the loop says about the device's health as it changes: lost and
answering again, its pack low, critical, or no longer low. Pure: the loop
keeps ``Told`` (what it said last) and records the ``Notice``\\ s."""

from __future__ import annotations

from dataclasses import dataclass

from control.device_watch import DeviceView
from hal.events import EventKind

__all__ = ["Notice", "Told", "news"]


@dataclass(frozen=True)
class Told:
    alive: bool = True
    battery_low: bool = False
    battery_critical: bool = False


@dataclass(frozen=True)
class Notice:
    kind: EventKind
    detail: str


def news(told: Told, view: DeviceView) -> tuple[Told, tuple[Notice, ...]]:
    """What changed since ``told``, once per change."""
    out: list[Notice] = []
    if view.alive != told.alive:
        if view.alive:
            out.append(Notice(EventKind.LINK, "device answering again"))
        else:
            out.append(Notice(EventKind.FAULT, "DEVICE LOST: commands held until it answers again"))
    if (view.battery_low, view.battery_critical) != (told.battery_low, told.battery_critical):
        left = view.battery_time_left_min
        about = f" (about {left:.0f} min left at this load)" if left is not None else ""
        if view.battery_critical:
            out.append(Notice(EventKind.FAULT, f"battery critical{about}: no stand-up"))
        elif view.battery_low:
            out.append(Notice(EventKind.FAULT, f"battery low{about}: charge it after this session"))
        else:
            out.append(Notice(EventKind.LINK, "battery no longer low"))
    return Told(view.alive, view.battery_low, view.battery_critical), tuple(out)
