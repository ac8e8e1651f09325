"""``python -m tests`` (tests/__main__.py), the README's and CI's test command:
what each phase is asked, and which exit status the two phases make. A run
that tests nothing must fail CI (exit 5), a failure in either phase must
fail it, and a caller's ``-m`` / ``-n`` must not undo the phases."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests import __main__ as runner


def run(monkeypatch: pytest.MonkeyPatch, argv: list[str], codes: list[int]):  # type: ignore[no-untyped-def]
    calls: list[list[str]] = []
    answers = iter(codes)

    def call(cmd: list[str], env: dict[str, str]) -> int:
        calls.append(cmd[3:])  # after python -m pytest
        assert env == runner.phase_env(dict(os.environ))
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


def test_no_blanket_rerun_and_each_rerun_says_what_real_time_it_depends_on(
    request: pytest.FixtureRequest,
) -> None:
    """A deterministic test that fails once fails the run: only the modules
    that still run on the wall clock are rerun, each naming why."""
    import tomllib
    from pathlib import Path

    from tests.realtime_modules import REALTIME_MODULES

    root = Path(__file__).parent
    pyproject = tomllib.loads((root.parent / "pyproject.toml").read_text())
    assert "--reruns" not in pyproject["tool"]["pytest"]["ini_options"]["addopts"]
    for module, reason in REALTIME_MODULES.items():
        assert (root / module).is_file(), f"{module} is listed but does not exist"
        assert len(reason) > 20, module
    # This module is deterministic: no rerun for it.
    assert request.node.get_closest_marker("flaky") is None


class _Item:
    """What the collection hook reads of a test item."""

    def __init__(self, file_name: str, mark: pytest.Mark | None) -> None:
        from pathlib import Path

        self.path, self.mark, self.nodeid = Path(file_name), mark, f"{file_name}::t"
        self.added: list[pytest.MarkDecorator] = []

    def get_closest_marker(self, name: str) -> pytest.Mark | None:
        return self.mark if name == "realtime_flaky" else None

    def add_marker(self, marker: pytest.MarkDecorator) -> None:
        self.added.append(marker)


def test_only_listed_modules_and_marked_tests_get_a_rerun_and_a_mark_needs_a_reason(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from tests import conftest

    monkeypatch.setattr(conftest, "REALTIME_RERUNS", 1)  # as without FES_NO_RERUNS

    listed, pure = _Item("test_host_truth.py", None), _Item("test_walker_core.py", None)
    marked = _Item("test_x.py", pytest.mark.realtime_flaky(reason="a real pty").mark)
    conftest.pytest_collection_modifyitems(None, [listed, pure, marked])  # type: ignore[arg-type, list-item]
    assert [m.name for m in listed.added] == ["flaky"] and not pure.added
    assert [m.kwargs for m in marked.added] == [{"reruns": 1}]
    bare = _Item("test_x.py", pytest.mark.realtime_flaky.mark)
    with pytest.raises(pytest.UsageError, match="needs a reason"):
        conftest.pytest_collection_modifyitems(None, [bare])  # type: ignore[arg-type, list-item]


def test_the_under_load_bench_counts_both_phases_final_lines() -> None:
    """bench/suite_under_load.py reads the two phases' last lines, with
    or without pytest's rules (``-q`` drops them)."""
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "bench" / "suite_under_load.py"
    spec = importlib.util.spec_from_file_location("suite_under_load", path)
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = bench  # its dataclass looks its module up
    spec.loader.exec_module(bench)
    output = (
        "FAILED tests/test_a.py::test_x - 3 passed in the assert\n"
        "4 failed, 1238 passed, 19 skipped in 714.20s (0:11:54)\n"
        "===== 1 failed, 44 passed, 1 skipped, 1261 deselected, 2 rerun in 147.03s =====\n"
    )
    assert bench.counts(output) == (1282, 5, 2)


def test_each_phase_lists_its_slowest_tests_unless_asked_otherwise(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _, calls = run(monkeypatch, [], [0, 0])
    assert all("--durations=25" in c for c in calls)
    _, calls = run(monkeypatch, ["--durations=5"], [0, 0])
    assert all("--durations=25" not in c and "--durations=5" in c for c in calls)


def test_the_phases_cache_bytecode_outside_the_tree_where_writing_it_is_off() -> None:
    env = runner.phase_env({"PYTHONDONTWRITEBYTECODE": "1", "PATH": "/bin"})
    assert "PYTHONDONTWRITEBYTECODE" not in env
    assert env["PATH"] == "/bin"
    prefix = env["PYTHONPYCACHEPREFIX"]
    assert "fes-tests-pycache" in prefix and not prefix.startswith(str(Path.cwd()))
    kept = runner.phase_env({"PYTHONDONTWRITEBYTECODE": "1", "PYTHONPYCACHEPREFIX": "/x"})
    assert kept["PYTHONPYCACHEPREFIX"] == "/x"
    assert runner.phase_env({"PATH": "/bin"}) == {"PATH": "/bin"}


def test_the_phases_get_sigints_default_back_when_started_with_it_ignored() -> None:
    """A script's ``python -m tests &`` ignores SIGINT; the Ctrl-C tests need
    the processes they start to take it."""
    probe = (
        "import signal, subprocess, sys\n"
        "from tests.__main__ import restore_sigint\n"
        "if sys.argv[1] == 'restore':\n"
        "    restore_sigint()\n"
        "child = 'import signal; print(signal.getsignal(signal.SIGINT) is signal.SIG_IGN)'\n"
        "print(subprocess.run([sys.executable, '-c', child], capture_output=True, text=True)"
        ".stdout.strip())\n"
    )

    def child_ignores(mode: str) -> str:
        return subprocess.run(
            [sys.executable, "-c", probe, mode],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
        ).stdout.strip()

    assert child_ignores("keep") == "True"  # what the shell handed down
    assert child_ignores("restore") == "False"
