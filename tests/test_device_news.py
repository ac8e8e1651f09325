"""What the loop says of the device's health (control.device_news): once per
change, never again while nothing changes."""

from __future__ import annotations

from dataclasses import replace

from control.device_news import Notice, Told, news
from control.device_watch import DeviceView
from hal.events import EventKind
from hal.protocol import DeviceState, Phase

UP = DeviceView(alive=True, state=DeviceState.ARMED, phase=Phase.STANDBY)


def said(*views: DeviceView) -> list[Notice]:
    told, out = Told(), list[Notice]()
    for view in views:
        told, notices = news(told, view)
        out.extend(notices)
    return out


def test_a_lost_device_is_told_once_and_its_return_once() -> None:
    down = replace(UP, alive=False)
    assert said(UP, down, down, UP, UP) == [
        Notice(EventKind.FAULT, "DEVICE LOST: commands held until it answers again"),
        Notice(EventKind.LINK, "device answering again"),
    ]


def test_the_pack_low_then_critical_then_charged() -> None:
    low = replace(UP, battery_low=True, battery_time_left_min=12.4)
    critical = replace(low, battery_critical=True, battery_time_left_min=None)
    assert said(UP, low, low, critical, critical, UP) == [
        Notice(
            EventKind.FAULT,
            "battery low (about 12 min left at this load): charge it after this session",
        ),
        Notice(EventKind.FAULT, "battery critical: no stand-up"),
        Notice(EventKind.LINK, "battery no longer low"),
    ]
