"""The HIL bench plays its walker script as the patient would even when the
bench process itself is held up (``stimulator.benches.hil_bench._play``):
a press still due is made, late, and the walk's end moves with it. Stop
43's loaded run saw the scripted walk's last run press never reach the
host: the bench stopped the host with the patient standing and called the
walk not completed. Here the bench's clock is a fake one that stalls the
bench past its end, so no real time is involved."""

from __future__ import annotations

import io
import json
import subprocess
from dataclasses import dataclass, field
from typing import Any, cast

import pytest

from hal.walker import ScriptedInput, WalkerScript
from stimulator.benches import hil_bench

SCRIPT = WalkerScript(
    schema_version=1,
    kind="walker_script",
    name="stall",
    settle_s=1.0,
    events=[
        ScriptedInput(t_s=0.5, handle="right", control="run"),
        ScriptedInput(t_s=1.6, handle="left", control="swing"),
        ScriptedInput(t_s=3.0, handle="right", control="swing"),
        ScriptedInput(t_s=4.3, handle="right", control="run"),
    ],
)


@dataclass
class FakeClock:
    """Monotonic time that a sleep advances; one sleep, the first after
    ``stall_at_s``, lasts ``stall_s`` (the bench starved)."""

    stall_at_s: float
    stall_s: float
    t_s: float = 1000.0
    stalled: bool = False
    t0_s: float = field(init=False)

    def __post_init__(self) -> None:
        self.t0_s = self.t_s

    def monotonic(self) -> float:
        return self.t_s

    def monotonic_ns(self) -> int:
        return int(self.t_s * 1e9)

    def sleep(self, s: float) -> None:
        self.t_s += s
        if not self.stalled and self.t_s - self.t0_s >= self.stall_at_s:
            self.stalled = True
            self.t_s += self.stall_s


class Child:
    def __init__(self) -> None:
        self.stdin = io.StringIO()
        self.pid = -1


class NoLines:
    def drain(self) -> list[Any]:
        return []


def play(clock: FakeClock, monkeypatch: pytest.MonkeyPatch) -> tuple[list[dict[str, Any]], float]:
    monkeypatch.setattr(hil_bench, "time", clock)
    loop, bench = Child(), Child()
    # Stand-ins with just what _play uses: a child's stdin and pid, and
    # message queues with nothing in them.
    done = hil_bench._play(
        SCRIPT,
        cast("subprocess.Popen[str]", loop),
        cast("subprocess.Popen[str]", bench),
        cast("hil_bench._Lines[Any]", NoLines()),
        cast("hil_bench._Lines[Any]", NoLines()),
        "capture",
        [],
        None,
        None,
    )
    sent = [json.loads(line) for line in loop.stdin.getvalue().splitlines()]
    return [m for m in sent if m["cmd"] == "press"], clock.t_s - done["start_s"]


def test_on_time_every_press_is_made_when_it_is_due(monkeypatch: pytest.MonkeyPatch) -> None:
    clock = FakeClock(stall_at_s=1e9, stall_s=0.0)
    presses, ran_s = play(clock, monkeypatch)
    assert [(p["handle"], p["control"]) for p in presses] == [
        (e.handle, e.control) for e in SCRIPT.events
    ]
    start_ns = clock.t0_s * 1e9
    for p, ev in zip(presses, SCRIPT.events, strict=True):
        assert p["t_host_ns"] - start_ns == pytest.approx(ev.t_s * 1e9, abs=0.01e9)
    # Never seated (no telemetry here): the walk ends at its margin.
    assert ran_s == pytest.approx(SCRIPT.duration_s + hil_bench.END_MARGIN_S, abs=0.01)


def test_a_bench_held_up_past_its_end_still_makes_the_last_press(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Held up from 4.0 s (before the last run press at 4.3 s) for 10 s:
    # past the walk's end (5.4 s + the 3 s margin).
    clock = FakeClock(stall_at_s=4.0, stall_s=10.0)
    presses, ran_s = play(clock, monkeypatch)
    assert [(p["handle"], p["control"]) for p in presses][-1] == ("right", "run")
    assert len(presses) == len(SCRIPT.events)
    last = presses[-1]
    # Stamped when it was made (late), not when the script had it due: the
    # host acts on it (an old stamp would be dropped as stale).
    assert last["t_host_ns"] - clock.t0_s * 1e9 > 14.0e9
    # And the bench then watches the rest of the walk, as it would have.
    assert ran_s >= 14.0 + SCRIPT.duration_s - 4.3 + hil_bench.END_MARGIN_S - 0.01
