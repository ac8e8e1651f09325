"""A bench script that starts its own virtual device process must give it
the device's factory key (``provision_virtual_devices``): without it the
host refuses the device as not paired on a machine with no key file, and
the bench fails at once (bench/walker_latency.py did, in ``run_all.py``).
The suite never sees this, because it sets ``FES_PAIRING_KEY`` for every
test, so the rule is checked on the scripts' text: a script that starts the
device itself calls it, and so does each of the tests' helpers that start
one, because a script may start its device through them (bench/loop_timing.py
did, through ``tests.walker_session.Session``, and failed in ``run_all.py``)."""

from __future__ import annotations

from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"
TESTS = Path(__file__).resolve().parent
STARTS_A_DEVICE = "sim.device_main"
SCRIPTS = sorted(p for p in BENCH.glob("*.py") if STARTS_A_DEVICE in p.read_text())
# The tests' shared helpers (not test modules) that start a device process.
HELPERS = sorted(
    p
    for p in TESTS.glob("*.py")
    if not p.name.startswith(("test_", "conftest")) and STARTS_A_DEVICE in p.read_text()
)


def test_some_bench_scripts_start_devices() -> None:
    assert len(SCRIPTS) >= 5  # the rule below checks something


def test_the_tests_helpers_that_start_devices_are_checked() -> None:
    assert {"backends.py", "walker_session.py"} <= {p.name for p in HELPERS}


@pytest.mark.parametrize("script", SCRIPTS + HELPERS, ids=lambda p: p.name)
def test_a_bench_that_starts_a_device_gives_it_its_key(script: Path) -> None:
    text = script.read_text()
    assert "provision_virtual_devices()" in text, (
        f"{script.name} starts a virtual device but never calls provision_virtual_devices()"
    )


IMPORTS_TESTS = sorted(p for p in BENCH.glob("*.py") if "from tests." in p.read_text())


@pytest.mark.parametrize("script", IMPORTS_TESTS, ids=lambda p: p.name)
def test_a_bench_that_imports_the_tests_puts_the_repo_on_its_path(script: Path) -> None:
    """``python bench/X.py`` puts bench/ on the path, not the repo: a script
    that reaches tests/ (its drivers, fixtures) must add the repo root, or it
    fails with ModuleNotFoundError where it imports them (auth_cost.py did,
    after printing its first table)."""
    text = script.read_text()
    assert "sys.path.insert(0, str(" in text and "resolve().parent.parent" in text
