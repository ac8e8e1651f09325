"""No class in the packages grows past MAX_METHODS methods (issue 27's
Show): an object that does everything is where every change costs most.
Methods are what a class body defines with ``def`` (properties included);
nested classes are counted on their own. The tests' own helpers are held to
it too: the doc peer (tests/doc_peer) is a host of its own."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("hal", "sim", "control", "stimulator", "tests")
MAX_METHODS = 40


def method_counts(path: Path) -> dict[str, int]:
    """Class name -> how many methods its body defines, for every class in a module."""
    counts = {}
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ClassDef):
            counts[node.name] = sum(
                isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)) for item in node.body
            )
    return counts


def test_no_class_in_the_packages_has_more_than_the_most_methods() -> None:
    too_big = {
        f"{path.relative_to(ROOT)}:{name}": n
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
        for name, n in method_counts(path).items()
        if n > MAX_METHODS
    }
    assert not too_big


def test_the_count_sees_methods_properties_and_nested_classes(tmp_path: Path) -> None:
    """What an oversized class looks like: the count finds it."""
    body = "".join(f"    def m{i}(self) -> None: ...\n" for i in range(MAX_METHODS))
    path = tmp_path / "probe.py"
    path.write_text(
        "class Big:\n"
        + body
        + "    @property\n    def p(self) -> int: return 0\n"
        + "    async def a(self) -> None: ...\n"
        + "    x = 1\n"
        + "    class Inner:\n        def i(self) -> None: ...\n"
    )
    assert method_counts(path) == {"Big": MAX_METHODS + 2, "Inner": 1}
