"""One atomic-write helper (hal.atomic_file): the old file survives a
failure mid-write, and no temporary file is left behind."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hal.atomic_file import write_atomic


def test_new_content_replaces_the_old(tmp_path: Path) -> None:
    path = tmp_path / "progress.yaml"
    path.write_text("old\n")
    write_atomic(path, "new: µ\n")
    assert path.read_text(encoding="utf-8") == "new: µ\n"
    write_atomic(path, b"\x00\x01")
    assert path.read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["progress.yaml"]


def test_the_old_file_survives_a_failure_mid_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "calibration.yaml"
    path.write_text("the clinician's calibration\n")

    def power_cut(_fd: int) -> None:  # the data is written, not yet on disk
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(os, "fsync", power_cut)
    with pytest.raises(OSError, match="Input/output"):
        write_atomic(path, "half a new calibration")
    assert path.read_text() == "the clinician's calibration\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calibration.yaml"]


def test_a_rename_that_fails_leaves_the_old_file_and_no_temporary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "nv.bin"
    path.write_bytes(b"old store")

    def refuse(_src: object, _dst: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(PermissionError):
        write_atomic(path, b"new store")
    assert path.read_bytes() == b"old store"
    assert os.listdir(tmp_path) == ["nv.bin"]
