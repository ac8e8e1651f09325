"""How far the suite's searches go: short in CI and the inner loop, deep
behind ``FES_DEEP=1`` (issue 27: the whole suite in 6 minutes on 2 cores).

The property, stateful and exhaustive tests search the same space in both
modes with the same assertions; only the number of examples, steps or the
depth changes. The CI numbers are the ones that still find the bugs each
test has found (each use says which); the deep numbers are for a release
or a change to the device's rules:

    FES_DEEP=1 python -m pytest tests/test_firmware_properties.py

Kept in one place so that one flag deepens every search, and a reader sees
every CI bound beside its deep one."""

from __future__ import annotations

import os

DEEP = os.environ.get("FES_DEEP") == "1"


def scaled(ci: int, deep: int) -> int:
    """``ci`` normally, ``deep`` under ``FES_DEEP=1``."""
    if not 0 < ci <= deep:
        raise ValueError(f"a CI bound {ci} must be positive and at most the deep one {deep}")
    return deep if DEEP else ci
