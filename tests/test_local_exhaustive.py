"""The bounded, CI part of the exhaustive check of the device's local-mode
executor with its safety kernel (tests/exhaustive_local.py says what is
explored and checked; bench/local_exhaustive.py runs it deeper and prints
the state and transition counts for docs/local-mode.md)."""

from __future__ import annotations

import pytest

from hal.protocol import Control, Handle, Mode
from sim.device.local_mode import LocalMode
from sim.device.safe_stops import SafeStops
from tests.exhaustive_local import (
    FULL,
    NO_JOYSTICK,
    Violation,
    World,
    apply,
    explore,
    make_world,
    model_config,
    model_program,
)
from tests.local_fixtures import HARDWARE, config_for, image_of
from tests.search_depth import scaled

RUN = (Handle.RIGHT, Control.RUN)


def world(name: str) -> World:
    return make_world(model_program(image_of(name)), model_config(config_for(name)), HARDWARE)


@pytest.mark.parametrize("name", ["standard-walk", "stand-with-rests", "sit-quadriceps"])
def test_every_event_from_every_state_to_depth_3(name: str) -> None:
    report = explore(world(name), 3, FULL)
    assert report.states > 500 and report.transitions > report.states
    assert report.local_refusals == 0, "the kernel never had to refuse the programme"


# Without the joystick: depth 3 in CI (570 states, every phase, mode switches
# and refused selections reached), 4 under FES_DEEP=1 (tests/search_depth.py);
# bench/local_exhaustive.py goes to 12.
NO_JOYSTICK_DEPTH = scaled(ci=3, deep=4)
NO_JOYSTICK_MIN_STATES = {3: 500, 4: 1500}[NO_JOYSTICK_DEPTH]


@pytest.mark.slow
def test_walking_without_the_joystick_to_depth_4() -> None:
    report = explore(world("standard-walk"), NO_JOYSTICK_DEPTH, NO_JOYSTICK)
    assert report.states > NO_JOYSTICK_MIN_STATES
    assert {"STAND_UP", "STANCE", "SWING_LEFT", "SWING_RIGHT", "SIT_DOWN"} <= set(report.by_phase)
    assert report.stats["mode_switches"] > 0 and report.stats["refused_select_PHASE_RULE"] > 0


def test_the_checker_finds_a_mode_switch_while_standing(monkeypatch: pytest.MonkeyPatch) -> None:
    """It would see a device that switched modes under a standing patient.
    Depth 3 is the least that finds it; without the joystick events it is
    found there too, at a fraction of the cost of every event."""
    monkeypatch.setattr(LocalMode, "seated", lambda self: None)
    with pytest.raises(Violation, match="mode switch accepted while not seated"):
        explore(world("standard-walk"), 3, NO_JOYSTICK)


def test_the_checker_finds_a_local_device_that_minds_a_lost_host(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """And one that treated a lost host as a remote device does (a fallback)."""
    original = SafeStops.end_session

    def as_if_remote(self: SafeStops, now_us: int, reason: str) -> None:
        mode, self.fw.mode = self.fw.mode, Mode.REMOTE
        original(self, now_us, reason)
        self.fw.mode = mode

    monkeypatch.setattr(SafeStops, "end_session", as_if_remote)
    w = world("standard-walk")
    for event in [("host_back",), ("click", *RUN), ("wait_next",)]:
        apply(w, event, {})
    with pytest.raises(Violation, match="a lost host changed a local-mode device"):
        apply(w, ("host_lost",), {})
