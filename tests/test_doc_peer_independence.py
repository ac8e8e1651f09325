"""The doc peer (tests/doc_peer) is written from docs/protocol.md alone: a
second implementation of the protocol is a check on the first only while it
shares none of its code. It imports nothing of the project's packages."""

from __future__ import annotations

from pathlib import Path

from tests.test_layers import imports

ROOT = Path(__file__).resolve().parent.parent
PROJECT = {"hal", "sim", "control", "stimulator"}


def test_the_doc_peer_imports_none_of_the_project() -> None:
    modules = sorted((ROOT / "tests" / "doc_peer").glob("*.py"))
    assert len(modules) > 5
    bad = {
        str(p.relative_to(ROOT)): sorted(imports(p) & PROJECT)
        for p in modules
        if imports(p) & PROJECT
    }
    assert not bad


def test_the_check_sees_an_import_of_the_project(tmp_path: Path) -> None:
    probe = tmp_path / "probe.py"
    probe.write_text("from hal.protocol import Phase\nimport sim.device\n")
    assert imports(probe) & PROJECT == {"hal", "sim"}
