"""The wheel carries every code package: setuptools builds from the list in
pyproject.toml, so a package missing from it installs and imports from the
source tree (editable) and is absent from the wheel (`fes demo` from the
wheel then fails on import)."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_code_package_is_listed_for_the_wheel() -> None:
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(pyproject["tool"]["setuptools"]["packages"])
    found = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for top in ("hal", "control", "stimulator", "sim")
        for init in (ROOT / top).rglob("__init__.py")
    }
    assert not found - listed, f"not in pyproject.toml [tool.setuptools] packages: {found - listed}"
