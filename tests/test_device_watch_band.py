"""Reported against commanded on a ramp (docs/safety.md row 54): the device
follows a ramp at its own rate on a tick that counts a bounded step, so on a
busy machine its output trails the command by tenths of a second. That lag is
not a fault; an output above (or below) every command of the last FOLLOW_S
still is. (`fes demo` beside five busy processes e-stopped a patient on the
way down: 66 mA delivered, 41.7 mA commanded, 25 mA behind the sit-down's
73 mA/s ramp.)"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from control.device_watch import FAULT_S, FOLLOW_S, DeviceView, DeviceWatch, Finding
from hal.protocol import DeviceState, Phase

REPORT_S = 0.1  # the device's channel reports: every other status period
TICK_S = 0.02  # the loop at 50 Hz
CH = 1


def ramp(start_ma: float, end_ma: float, t0_s: float, length_s: float) -> Callable[[float], float]:
    def at(t_s: float) -> float:
        frac = min(1.0, max(0.0, (t_s - t0_s) / length_s))
        return start_ma + (end_ma - start_ma) * frac

    return at


def watched(
    commanded: Callable[[float], float],
    delivered: Callable[[float], float],
    until_s: float,
    standing: bool = False,
) -> list[tuple[float, Finding]]:
    """The loop's ticks against a device whose reports (every REPORT_S) say
    ``delivered`` at the report's time."""
    watch = DeviceWatch()
    start = DeviceView(True, DeviceState.ARMED, Phase.STANCE)
    watch.start(start)
    found: list[tuple[float, Finding]] = []
    reported_at = 0.0
    for i in range(int(until_s / TICK_S) + 1):
        t = i * TICK_S
        if t - reported_at >= REPORT_S:
            reported_at = t
        view = DeviceView(
            True,
            DeviceState.ARMED,
            Phase.STANCE,
            reported_ma={CH: round(delivered(reported_at), 1)},
            reports_age_s=t - reported_at,
        )
        for o in watch.check(t, view, {CH: commanded(t)}, standing, None, False, False):
            found.append((round(t, 3), o.finding))
    return found


@pytest.mark.parametrize("lag_s", [0.0, 0.1, 0.35, 0.8])
def test_a_device_that_trails_a_sit_down_ramp_is_not_a_fault(lag_s: float) -> None:
    command = ramp(220.0, 0.0, 1.0, 3.0)
    assert watched(command, lambda t: command(t - lag_s), 6.0) == []


@pytest.mark.parametrize("lag_s", [0.0, 0.35, 0.8])
def test_a_device_that_trails_a_stand_up_ramp_is_not_a_fault(lag_s: float) -> None:
    command = ramp(0.0, 220.0, 1.0, 2.0)
    assert watched(command, lambda t: command(t - lag_s), 6.0, standing=True) == []


def test_the_lag_that_e_stopped_the_demo_was_a_fault_against_the_latest_command() -> None:
    """What the band changes: 0.35 s behind the sit-down ramp is 25 mA, more
    than the 10 mA tolerance, for the ramp's whole length."""
    command = ramp(220.0, 0.0, 1.0, 3.0)
    behind_ma = command(2.5 - 0.35) - command(2.5)
    assert behind_ma > 10.0
    assert watched(command, lambda t: command(t - 0.35), 6.0) == []


def test_a_device_that_ignores_a_step_down_is_an_over_delivery_follow_s_later() -> None:
    found = watched(lambda t: 220.0 if t < 1.0 else 100.0, lambda t: 220.0, 4.0)
    faults = [(t, f) for t, f in found if f is not Finding.RESEND]
    assert faults and faults[0][1] is Finding.OVER_DELIVERY
    # Off from FOLLOW_S after the step (plus a report and a tick at most).
    assert 1.0 + FOLLOW_S + FAULT_S <= faults[0][0] <= 1.0 + FOLLOW_S + FAULT_S + REPORT_S + TICK_S
    resent = [t for t, f in found if f is Finding.RESEND]
    assert len(resent) == 1 and resent[0] == pytest.approx(faults[0][0] - FAULT_S + 0.5)


def test_a_steady_over_delivery_is_caught_as_soon_as_before() -> None:
    found = watched(lambda t: 100.0, lambda t: 130.0, 3.0)
    assert (1.0, Finding.OVER_DELIVERY) in found
    assert found[0] == (0.5, Finding.RESEND)


def test_a_device_that_stops_short_of_the_end_of_a_ramp_is_caught() -> None:
    """A ramp down to 0 that the device follows to 60 mA and holds there."""
    command = ramp(220.0, 0.0, 1.0, 3.0)
    found = watched(command, lambda t: max(60.0, command(t)), 7.0)
    faults = [f for _, f in found if f is not Finding.RESEND]
    assert faults == [Finding.OVER_DELIVERY]


def test_a_device_below_every_recent_command_while_standing_is_under_delivery() -> None:
    found = watched(lambda t: 200.0, lambda t: 120.0, 3.0, standing=True)
    assert (1.0, Finding.UNDER_DELIVERY) in found
