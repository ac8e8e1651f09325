"""``fes --help`` answers at once: it loads none of a session's modules
(scipy, numpy, pydantic, YAML, cryptography, the host loop and its
controllers, the link backends). Checked by what is imported, in a subprocess, not by a timing
that a loaded machine would make flaky."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY_PACKAGES = {
    "scipy",
    "numpy",
    "pydantic",
    "yaml",
    "cryptography",
    "cantools",
    "can",
    "matplotlib",
    "serial",
    "numba",
    "starlette",
}
HEAVY_MODULES = {
    "control.loop",
    "control.ptp_force",
    "control.emg_monitor",
    "control.program",
    "stimulator.clients.client",
    "stimulator.runtime.session_end",
    "hal.config_loader",
}

PROBE = """
import json, sys
from stimulator.commands import entry
sys.argv = ["fes"] + sys.argv[1:]
try:
    entry.main()
except SystemExit:
    pass
sys.stdout.flush()
sys.stderr.write(json.dumps(sorted(sys.modules)))
"""


def loaded_by(*args: str) -> tuple[str, set[str]]:
    result = subprocess.run(
        [sys.executable, "-c", PROBE, *args], capture_output=True, text=True, timeout=120
    )
    return result.stdout, set(json.loads(result.stderr.strip().splitlines()[-1]))


def test_fes_help_imports_no_session_module() -> None:
    out, modules = loaded_by("--help")
    assert "usage: fes" in out and "limits-demo" in out
    assert not {m for m in modules if m.split(".")[0] in HEAVY_PACKAGES}
    assert not modules & HEAVY_MODULES


def test_a_subcommands_help_imports_no_session_module() -> None:
    out, modules = loaded_by("demo", "--help")
    assert "--script" in out
    assert not {m for m in modules if m.split(".")[0] in HEAVY_PACKAGES}
    assert not modules & HEAVY_MODULES


def modules_after(code: str) -> set[str]:
    """Every module a fresh interpreter has loaded once ``code`` ran."""
    probe = f"import json, sys\n{code}\nprint(json.dumps(sorted(sys.modules)))"
    result = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True
    )
    return set(json.loads(result.stdout.strip().splitlines()[-1]))


def test_the_session_end_module_leaves_the_loop_to_its_caller() -> None:
    modules = modules_after("import stimulator.runtime.session_end")
    assert "control.loop" not in modules and "scipy" not in modules


def test_the_loop_process_starts_without_what_only_files_and_fits_need() -> None:
    """The loop process must be ready in <= 1 s of CPU (issue 27, item 7):
    EDF (edfio) is a recording's or a replay's cost and scipy a force fit's,
    not the start's."""
    modules = modules_after("import stimulator.runtime.loop_main")
    assert "stimulator.runtime.loop_main" in modules
    assert not {m for m in modules if m.split(".")[0] in ("edfio", "scipy", "mne")}
    assert "hal.edf" not in modules


def test_a_device_with_muscles_starts_without_scipy_s_optimizers() -> None:
    """Every device process with muscles (a console's, a bench's) built its
    plant through scipy.optimize's brentq: 0.2 s of CPU at its start."""
    modules = modules_after("from sim.plant.giat import GiatMizrahiPlant\nGiatMizrahiPlant()")
    assert "sim.plant.giat" in modules
    assert "scipy.optimize" not in modules
