"""The parallel phase's order: longest modules first (tests/module_weights.py)."""

from __future__ import annotations

from pathlib import Path

from tests.module_weights import load_table, longest_first, weights_from_logs

LOG = """\
============================= slowest durations =============================
12.50s call     tests/test_b.py::test_walk[serial-pty]
2.00s setup    tests/test_b.py::test_walk[serial-pty]
3.25s call     tests/test_a.py::test_one
0.50s teardown tests/test_c.py::test_x
(3 durations < 0.005s hidden.  Use -vv to show these durations.)
"""


def test_the_log_gives_each_modules_setup_call_and_teardown_seconds() -> None:
    assert weights_from_logs([LOG, "0.50s call     tests/test_a.py::test_two\n"]) == {
        "test_b.py": 14.5,
        "test_a.py": 3.8,
        "test_c.py": 0.5,
    }


def test_longest_first_with_a_new_module_at_the_median_and_ties_in_collection_order() -> None:
    table = {"test_a.py": 1.0, "test_b.py": 50.0, "test_c.py": 10.0, "test_d.py": 10.0}
    order = longest_first(
        ["test_d.py", "test_a.py", "test_new.py", "test_a.py", "test_c.py", "test_b.py"], table
    )
    assert order == ["test_b.py", "test_d.py", "test_new.py", "test_c.py", "test_a.py"]


def test_a_missing_or_broken_table_leaves_the_collection_order(tmp_path: Path) -> None:
    assert load_table(tmp_path / "none.json") == {}
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    assert load_table(broken) == {}
    assert longest_first(["test_z.py", "test_a.py"], {}) == ["test_z.py", "test_a.py"]


def test_the_shipped_table_names_modules_that_exist() -> None:
    table = load_table()
    here = Path(__file__).parent
    assert table, "tests/module_weights.json is missing: python -m tests.module_weights LOG"
    missing = [name for name in table if not (here / name).exists()]
    assert not missing, f"stale entries (regenerate the table): {missing}"
