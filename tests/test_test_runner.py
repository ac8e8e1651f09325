"""``python -m tests`` (tests/__main__.py), the README's and CI's test command:
what each phase is asked, and which exit status the two phases make. A run
that tests nothing must fail CI (exit 5), a failure in either phase must
fail it, and a caller's ``-m`` / ``-n`` must not undo the phases."""

from __future__ import annotations

import pytest

from tests import __main__ as runner


def run(monkeypatch: pytest.MonkeyPatch, argv: list[str], codes: list[int]):  # type: ignore[no-untyped-def]
    calls: list[list[str]] = []
    answers = iter(codes)

    def call(cmd: list[str]) -> int:
        calls.append(cmd[3:])  # after python -m pytest
        return next(answers)

    monkeypatch.setattr("tests.__main__.subprocess.call", call)
    monkeypatch.delenv("FES_TEST_WORKERS", raising=False)
    return runner.main(argv), calls


@pytest.mark.parametrize(
    ("codes", "status"),
    [
        ([0, 0], 0),
        ([0, 5], 0),  # a filter that selects only parallel-phase tests
        ([5, 0], 0),
        ([5, 5], 5),  # nothing ran at all: CI fails it
        ([1, 0], 1),
        ([0, 1], 1),
        ([5, 1], 1),
        ([2, 1], 2),  # the worse of the two
    ],
)
def test_the_exit_status_is_the_worse_phase(
    monkeypatch: pytest.MonkeyPatch, codes: list[int], status: int
) -> None:
    assert run(monkeypatch, [], codes)[0] == status


def test_each_phase_gets_its_marker_and_only_the_first_its_workers(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _, calls = run(monkeypatch, ["-x", "tests/test_framing.py"], [0, 0])
    first, second = calls
    assert first[:2] == ["-m", "not exclusive"] and "-n" in first and "2" in first
    assert second[:2] == ["-m", "exclusive"] and "-n" not in second
    assert first[-2:] == second[-2:] == ["-x", "tests/test_framing.py"]


@pytest.mark.parametrize("argv", [["-m", "not slow", "-n", "4"], ["-mnot slow", "-n4"]])
def test_a_callers_marker_and_workers_are_combined_not_overridden(
    monkeypatch: pytest.MonkeyPatch, argv: list[str]
) -> None:
    _, (first, second) = run(monkeypatch, argv, [0, 0])
    assert first[:2] == ["-m", "(not slow) and not exclusive"]
    assert second[:2] == ["-m", "(not slow) and exclusive"]
    assert first[first.index("-n") + 1] == "4"
    assert "-n" not in second and "-n4" not in second and "4" not in second
