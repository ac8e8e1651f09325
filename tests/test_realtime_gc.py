"""The loop process's collector never walks the whole heap once the link's
threads run (control/realtime.py): a full collection is one C call holding
the GIL, and at the loop's start it stopped the heartbeat, the receiver and
the embedded device for 153 ms idle, past the device's 250 ms heartbeat
timeout under load ("the link was lost while seated" at ``fes demo``'s
start, stop 35). Each collection is seen through ``gc.callbacks``."""

from __future__ import annotations

import gc
from collections.abc import Iterator
from typing import Any

import pytest

from control.realtime import GcPolicy
from hal.os_priority import collect_before_threads


@pytest.fixture
def generations() -> Iterator[list[int]]:
    seen: list[int] = []

    def note(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            seen.append(int(info["generation"]))

    gc.callbacks.append(note)
    try:
        yield seen
    finally:
        gc.callbacks.remove(note)


def _cycles(n: int) -> None:
    """Garbage only a collection frees: ``n`` two-list cycles."""
    for _ in range(n):
        a: list[object] = []
        b: list[object] = [a]
        a.append(b)


def test_the_loop_s_start_collects_the_young_generations_only(generations: list[int]) -> None:
    _cycles(5000)
    policy = GcPolicy()
    policy.start()
    try:
        assert generations, "the start collected nothing: set-up garbage would stay frozen"
        assert max(generations) < 2, f"a full collection at the loop's start: {generations}"
        assert not gc.isenabled()
    finally:
        policy.stop()


def test_idle_time_collects_generation_0_only(generations: list[int]) -> None:
    policy = GcPolicy()
    policy.start()
    generations.clear()
    try:
        for _ in range(200):
            policy.idle(ns_left=10_000_000)
        assert generations and set(generations) == {0}
    finally:
        policy.stop()


def test_the_loop_s_end_leaves_the_frozen_heap_frozen() -> None:
    was_enabled = gc.isenabled()
    policy = GcPolicy()
    policy.start()
    frozen = gc.get_freeze_count()
    assert frozen > 0
    policy.stop()
    # Unfrozen (count 0), the next automatic collection would walk it all
    # while the session is still open for the sit-down. Not to the object:
    # a frozen object whose last reference goes (another thread's) leaves.
    assert gc.get_freeze_count() > frozen // 2
    assert gc.isenabled() == was_enabled


def test_the_full_collection_comes_before_any_thread(generations: list[int]) -> None:
    _cycles(100)
    collect_before_threads()
    assert 2 in generations
    assert gc.get_freeze_count() > 0
