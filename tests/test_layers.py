"""Dependencies point down: stimulator -> control -> hal; sim may use hal;
nothing below stimulator imports it, and only through a backend is sim used."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN = {
    "hal": {"control", "stimulator", "sim"},
    "control": {"stimulator", "sim"},
    "stimulator": {"sim"},
    "sim": {"control", "stimulator"},
}


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_upward_imports(package: str) -> None:
    bad = {
        str(p.relative_to(ROOT)): sorted(imports(p) & FORBIDDEN[package])
        for p in (ROOT / package).rglob("*.py")
        if imports(p) & FORBIDDEN[package]
    }
    assert not bad
