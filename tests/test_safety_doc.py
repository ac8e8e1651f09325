"""Every test docs/safety.md points at exists (a hazard row pointing at a
renamed test would be a claim nobody checks)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def names_in(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.ClassDef)}


def test_hazard_table_points_at_real_tests() -> None:
    doc = (ROOT / "docs" / "safety.md").read_text()
    current: Path | None = None
    missing = []
    checked = 0
    for file, name, bare in re.findall(r"(test_\w+\.py)(?:::(\w+))?|`::(\w+)", doc):
        if file:
            current = ROOT / "tests" / file
            if not current.exists():
                missing.append(file)
                continue
        test = name or bare
        if test and current is not None:
            checked += 1
            if test not in names_in(current):
                missing.append(f"{current.name}::{test}")
    assert checked > 30
    assert not missing
