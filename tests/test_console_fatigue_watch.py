"""Issue 29, item 8: the fatigue rule (stimulator/console/fatigue_watch.py)."""

from __future__ import annotations

from stimulator.console.fatigue_watch import (
    FALL_FRACTION,
    WINDOW_S,
    FatigueWarning,
    FatigueWatch,
)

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
