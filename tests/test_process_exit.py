"""A ``python -m`` process that handled a Ctrl-C ends with its own exit code
(hal/process_exit.py): the CPython behaviour it works around, reproduced
without timing (the KeyboardInterrupt raised inside a string ``exec``, as a
dataclass's methods are built at import), and the remedy."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

MODULE = """\
import sys
from hal.process_exit import exit_with

try:
    exec("raise KeyboardInterrupt", {{}})  # a Ctrl-C while a dataclass is built
except KeyboardInterrupt:
    print("handled")
{exit}(7)
"""


def run_as_module(tmp_path: Path, exit_call: str) -> subprocess.CompletedProcess[str]:
    (tmp_path / "handled_ctrl_c.py").write_text(MODULE.format(exit=exit_call))
    return subprocess.run(
        [sys.executable, "-m", "handled_ctrl_c"],
        capture_output=True, text=True, timeout=30, cwd=tmp_path,
        env={"PYTHONPATH": f"{tmp_path}:{ROOT}", "PATH": ""},
    )  # fmt: skip


def test_sys_exit_after_a_handled_ctrl_c_in_a_string_exec_ends_by_sigint(tmp_path: Path) -> None:
    """The cause (if this fails, CPython no longer does it and
    hal/process_exit.py may go)."""
    done = run_as_module(tmp_path, "sys.exit")
    assert done.stdout.strip() == "handled", done.stderr
    assert done.returncode == -2


def test_exit_with_keeps_the_exit_code(tmp_path: Path) -> None:
    done = run_as_module(tmp_path, "exit_with")
    assert (done.returncode, done.stdout.strip()) == (7, "handled"), done.stderr


def test_every_main_of_the_packages_exits_through_exit_with() -> None:
    mains = []
    for package in ("stimulator", "sim", "control", "hal"):
        for path in sorted((ROOT / package).rglob("*.py")):
            text = path.read_text()
            if 'if __name__ == "__main__"' in text:
                tail = text[text.rindex('if __name__ == "__main__"') :]
                if "sys.exit(" in tail:
                    mains.append(str(path.relative_to(ROOT)))
    assert mains == [], f"exit through hal.process_exit.exit_with: {mains}"
