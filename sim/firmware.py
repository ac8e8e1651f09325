"""Compatibility: the virtual stimulator's firmware is the package
``sim.device`` (its facade ``sim.device.firmware.Firmware``); the names the
rest of the code imported from here stay importable."""

from sim.device.battery_rules import (
    BATTERY_SIT_GRACE_MS,
    CRITICAL_FLOOR_PCT,
    SIT_DOWN_RESERVE_FACTOR,
    STAND_UP_BUDGET_S,
)
from sim.device.commands import LOCAL_MODE_ALLOWED
from sim.device.context import DeviceFaults, HardwareContext, LogEntry
from sim.device.data import ChannelState, Tx
from sim.device.firmware import Firmware, Outgoing
from sim.device.outputs import CATCH_UP_LIMIT_US
from sim.device.sessions import COMMAND_ID_RANGE
from sim.device.slots import LATCH_REGION, SELECTION_REGION
from sim.device.status import EMG_TIMEBASE_PERIOD_US

__all__ = [
    "BATTERY_SIT_GRACE_MS",
    "CATCH_UP_LIMIT_US",
    "COMMAND_ID_RANGE",
    "CRITICAL_FLOOR_PCT",
    "EMG_TIMEBASE_PERIOD_US",
    "LATCH_REGION",
    "LOCAL_MODE_ALLOWED",
    "SELECTION_REGION",
    "SIT_DOWN_RESERVE_FACTOR",
    "STAND_UP_BUDGET_S",
    "ChannelState",
    "DeviceFaults",
    "Firmware",
    "HardwareContext",
    "LogEntry",
    "Outgoing",
    "Tx",
]
