from __future__ import annotations

import gc
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, settings

from control.realtime import ThreadPolicy
from hal.auth import VIRTUAL_DEVICE_KEY
from stimulator.clients.pairing_store import ENV_KEY
from tests.backends import BACKENDS, Device, backend_params
from tests.module_weights import load_table, longest_first
from tests.postgres_server import pg_server  # noqa: F401  (the store tests' server)
from tests.realtime_modules import REALTIME_MODULES
from tests.walker_session import Session

settings.register_profile(
    "ci", derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# FES_NO_RERUNS=1 (bench/suite_under_load.py): not even these are rerun.
REALTIME_RERUNS = 0 if os.environ.get("FES_NO_RERUNS") == "1" else 1


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """No blanket rerun. A test that may miss a real deadline on a loaded
    machine is rerun once: its module is in ``tests/realtime_modules.py``
    with the real time it depends on, or the test itself says so with
    ``@pytest.mark.realtime_flaky(reason=...)``. Anything else that fails,
    fails. A test marked ``sim_time`` runs on a simulated clock only: never
    rerun, even in a module of that list."""
    for item in items:
        mark = item.get_closest_marker("realtime_flaky")
        if mark is not None and not str(mark.kwargs.get("reason", "")).strip():
            raise pytest.UsageError(f"{item.nodeid}: realtime_flaky needs a reason=")
        sim_time = item.get_closest_marker("sim_time") is not None
        if (
            REALTIME_RERUNS
            and not sim_time
            and (mark is not None or item.path.name in REALTIME_MODULES)
        ):
            item.add_marker(pytest.mark.flaky(reruns=REALTIME_RERUNS))
    # Longest modules first (tests/module_weights.py: the parallel phase hands
    # modules out in this order); a module's own tests keep their order.
    rank = {
        name: i for i, name in enumerate(longest_first([i.path.name for i in items], load_table()))
    }
    items.sort(key=lambda item: rank[item.path.name])


# The failures a rerun hid: a rerun that passes leaves no text of its own in
# pytest's report, so what made a real-time test miss (issue 27: a rerun is
# a failure to be fixed, not a pass) is printed at the end of the run.
RERUN_LINES = 12
_reruns: list[tuple[str, str]] = []


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    # "rerun" is pytest-rerunfailures' outcome, outside pytest's own Literal.
    outcome: str = report.outcome
    if outcome == "rerun":
        text = report.longreprtext.strip().splitlines()
        _reruns.append((f"{report.nodeid} ({report.when})", "\n".join(text[-RERUN_LINES:])))


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if not _reruns:
        return
    terminalreporter.section("what the reruns hid")
    for name, text in _reruns:
        terminalreporter.write_line(f"RERUN {name}:")
        for line in text.splitlines():
            terminalreporter.write_line(f"    {line}")


@pytest.fixture(scope="session", autouse=True)
def _data_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Nothing a test runs writes into the user's data folder (session records,
    device logs, demo output): the commands and their children see this one."""
    path = tmp_path_factory.mktemp("fes-data")
    old = os.environ.get("FES_DATA_DIR")
    os.environ["FES_DATA_DIR"] = str(path)
    # Every virtual device a test starts leaves its factory with this key
    # (stimulator/clients/pairing_store.py); tests of an unpaired host remove it.
    old_key = os.environ.get(ENV_KEY)
    os.environ[ENV_KEY] = VIRTUAL_DEVICE_KEY.hex()
    try:
        yield path
    finally:
        if old is None:
            os.environ.pop("FES_DATA_DIR", None)
        else:
            os.environ["FES_DATA_DIR"] = old
        if old_key is None:
            os.environ.pop(ENV_KEY, None)
        else:
            os.environ[ENV_KEY] = old_key


@pytest.fixture(autouse=True)
def _no_collection_during_a_test() -> Iterator[None]:
    """Collect what the last test left, freeze the survivors out of the
    collector, and collect nothing while the test runs (as the host loop
    does). Why: many tests run the device, a fault proxy and the host as
    threads of this one process, and a full collection stops all of them at
    once: late in the suite one walked every object earlier tests had left
    (measured up to 220 ms per collection with gc.callbacks), and even with
    those frozen a campaign's own 100 000 objects took 40–75 ms, beside a
    busy second core long enough for the host's 250 ms device timeout."""
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


@pytest.fixture(autouse=True)
def _no_real_time_left_behind() -> Iterator[None]:
    """A test leaves its worker's thread at the scheduling, nice level, GIL
    switch interval and memory lock it found (``control.realtime.
    ThreadPolicy``). A session run in the test process used to leave it at
    SCHED_FIFO 20: the worker then ran every later test, CPU-bound ones for
    minutes, at real-time priority (stop 43, sampled from /proc during a
    loaded run). Put back, and the test that left it fails, named."""
    before = ThreadPolicy.now()
    yield
    after = ThreadPolicy.now()
    if after != before:
        before.restore()
        pytest.fail(f"the test left its worker's thread changed: {before} -> {after}")


@pytest.fixture(params=backend_params(), scope="module")
def device(request: pytest.FixtureRequest) -> Iterator[Device]:
    with BACKENDS[request.param]() as reached:
        yield reached


@pytest.fixture
def session(tmp_path: Path) -> Iterator[Session]:
    """The device and the host loop in two processes over a pty (fast configs)."""
    s = Session(tmp_path)
    try:
        yield s
    finally:
        s.close()
