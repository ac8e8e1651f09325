"""Issue 29, item 8: the fatigue rule (stimulator/console/fatigue_watch.py)."""

from __future__ import annotations

import time
from pathlib import Path

from stimulator.console.fatigue_watch import (
    FALL_FRACTION,
    WINDOW_S,
    FatigueWarning,
    FatigueWatch,
)
from stimulator.console.state import ConsoleConfig, ConsoleState

ROLES = {1: "quad_l", 2: "quad_r", 3: "peroneal_l"}


def _walk(
    watch: FatigueWatch, forces: list[float], current_ma: float = 160.0, dt_s: float = 1.0
) -> list[FatigueWarning]:
    warnings: list[FatigueWarning] = []
    for i, f in enumerate(forces):
        warnings += watch.observe(
            i * dt_s, True, {1: f, 2: 400.0, 3: f}, {1: current_ma, 2: 160.0, 3: current_ma}
        )
    return warnings


def test_the_issues_example_430_to_150_n_in_two_minutes_warns_once() -> None:
    watch = FatigueWatch(ROLES)
    forces = [430.0 - (430.0 - 150.0) * i / 119 for i in range(120)] + [150.0] * 60
    warnings = _walk(watch, forces)
    assert len(warnings) == 1, warnings
    (w,) = warnings
    assert w.channel == 1 and w.role == "quad_l"
    assert w.peak_n == 430.0 and w.now_n < 430.0 * (1 - FALL_FRACTION)
    assert "quad l (ch 1) force fell 430 →" in w.words()
    assert "propose sitting down" in w.words()


def test_a_slow_fall_a_small_fall_and_a_lowered_current_do_not_warn() -> None:
    slow = [430.0 - 280.0 * i / 599 for i in range(600)]  # 10 min, never 40 % in 2 min
    assert _walk(FatigueWatch(ROLES), slow) == []
    small = [430.0 - 150.0 * i / 119 for i in range(120)]  # −35 %
    assert _walk(FatigueWatch(ROLES), small) == []
    watch = FatigueWatch(ROLES)
    lowered = [
        *watch.observe(0.0, True, {1: 430.0}, {1: 160.0}),
        *watch.observe(60.0, True, {1: 150.0}, {1: 60.0}),  # the clinician turned it down
    ]
    assert lowered == []


def test_sitting_down_is_not_fatigue_and_clears_the_history() -> None:
    watch = FatigueWatch(ROLES)
    assert watch.observe(0.0, True, {1: 430.0}, {1: 160.0}) == []
    assert watch.observe(5.0, False, {1: 0.0}, {1: 0.0}) == []  # the sit-down
    assert watch.observe(60.0, True, {1: 200.0}, {1: 160.0}) == []  # a new stance
    assert WINDOW_S == 120.0


def test_the_console_warns_from_the_loops_telemetry(tmp_path: Path) -> None:
    """The rule fed by the console from the loop's messages (no loop here:
    the messages are the loop's, as JSON gives them, channel keys strings);
    the warning is a controller event in the page's log; a sit-down clears."""
    from hal.configs import CONFIGS_DIR

    state = ConsoleState(
        ConsoleConfig(
            link="",
            hardware=CONFIGS_DIR / "hardware" / "mizrahi-6ch.yaml",
            patient=CONFIGS_DIR / "patients" / "demo-patient.yaml",
            program=CONFIGS_DIR / "programs" / "standard-walk.yaml",
            db=tmp_path / "s.sqlite",
            patients_dir=tmp_path,
        ),
        say=lambda _text: None,
    )
    state.on_loop_message({"type": "ready", "channels": {"1": {"role": "quad_l"}}})
    now_ns = time.monotonic_ns()

    def tele(force_n: float, state_name: str = "STANCE") -> None:
        state.on_loop_message(
            {
                "type": "telemetry",
                "t_host_ns": now_ns,
                "state": state_name,
                "latched": False,
                "device_alive": True,
                "commanded_ma": {"1": 160.0},
                "force_n": {"1": force_n},
            }
        )

    tele(430.0)
    assert not [e for e in state.events if "fatigue" in str(e.get("detail"))]
    tele(150.0)  # a fall of 65 % in well under 2 min
    warned = [e for e in state.events if "fatigue" in str(e.get("detail"))]
    assert len(warned) == 1 and warned[0]["kind"] == "controller", warned
    assert "430 → 150 N" in warned[0]["detail"]
    assert state.snapshot()["standing_since_wall_s"] is not None
    tele(0.0, "STANDBY")
    assert state.snapshot()["standing_since_wall_s"] is None
    state.recorder.close()
