"""Each test module's seconds in the last measured run, so the parallel
phase hands the longest modules out first.

Why: ``python -m tests`` runs phase 1 with ``--dist loadfile`` (a module's
tests on one worker, so its module fixtures start once). xdist hands
modules out in the order it gets them, by default the most tests first;
a module with few but long tests (a console's walk, a HIL capture) then
came last and one worker ran it alone for a minute while the other idled.
Handing them out longest first (the longest-processing-time rule) leaves
the short ones to fill the end.

    python -m pytest ... --durations=0 > LOG
    python -m tests.module_weights LOG [LOG ...]     # rewrites module_weights.json

A module not in the table (a new one) counts as the table's median, so it
is neither first nor last. The weights only order the work; a stale table
costs time, never a test.
"""

from __future__ import annotations

import json
import re
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path

TABLE = Path(__file__).with_name("module_weights.json")
# pytest's --durations lines: "12.34s call     tests/test_x.py::test_y[param]"
DURATION = re.compile(r"^(\d+(?:\.\d+)?)s (?:setup|call|teardown)\s+(\S+?\.py)::")


def weights_from_logs(texts: Sequence[str]) -> dict[str, float]:
    seconds: dict[str, float] = {}
    for text in texts:
        for line in text.splitlines():
            m = DURATION.match(line.strip())
            if m is not None:
                name = Path(m.group(2)).name
                seconds[name] = seconds.get(name, 0.0) + float(m.group(1))
    return {k: round(v, 1) for k, v in sorted(seconds.items(), key=lambda kv: -kv[1])}


def load_table(path: Path = TABLE) -> dict[str, float]:
    try:
        raw = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}  # no table: xdist's own order, nothing else changes
    if not isinstance(raw, dict):
        return {}
    return {str(k): float(v) for k, v in raw.items() if isinstance(v, int | float)}


def longest_first(module_names: Sequence[str], table: dict[str, float]) -> list[str]:
    """The distinct modules, longest first; ties (and unknown modules, at the
    median) keep their collection order."""
    default = statistics.median(table.values()) if table else 0.0
    seen = list(dict.fromkeys(module_names))
    return sorted(seen, key=lambda name: -table.get(name, default))


def main(argv: list[str]) -> int:
    if not argv:
        print("usage: python -m tests.module_weights LOG [LOG ...]", file=sys.stderr)
        return 2
    weights = weights_from_logs([Path(p).read_text() for p in argv])
    if not weights:
        print("no --durations lines in the logs given", file=sys.stderr)
        return 1
    TABLE.write_text(json.dumps(weights, indent=1) + "\n")
    print(f"{len(weights)} modules, {sum(weights.values()):.0f} s, written to {TABLE}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
