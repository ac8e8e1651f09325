"""Patients across laptops (stimulator/store/documents.py,
progress_store.py): versioned documents whose concurrent edits end in one
refusal naming the other edit, and ``fes progress`` reading every laptop's
tests and sessions from one store, on both engines."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from hal.configs import CONFIGS_DIR
from stimulator.commands.cli import main as fes
from stimulator.record.progress import load_progress
from stimulator.store import documents
from stimulator.store.documents import EditConflict
from stimulator.store.engine import open_engine
from stimulator.store.progress_store import StoredProgress
from stimulator.store.shipper import Shipper
from stimulator.store.url import parse
from tests.postgres_server import store_url
from tests.test_store import journal_with_session

__all__ = ["store_url"]

PROFILE = CONFIGS_DIR / "patients" / "demo-patient.yaml"


def fes_progress(data: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """``fes progress ARGS`` in a process of its own, on data folder ``data``."""
    env = {**os.environ, "FES_DATA_DIR": str(data)}
    env.pop("FES_STORE", None)
    return subprocess.run(
        [sys.executable, "-m", "stimulator.commands.cli", "progress", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )


@pytest.fixture
def fes_progress_here(
    capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> Callable[..., subprocess.CompletedProcess[str]]:
    """``fes_progress`` in this process (fes's ``main``, as the entry point
    calls it): the same exit code and words at the file descriptors, without
    a process start and its imports of about a CPU-second each (issue 27).
    ``test_a_bad_store_for_fes_progress_is_one_line`` keeps a process of its
    own and checks the two agree."""

    def run(data: Path, *args: str) -> subprocess.CompletedProcess[str]:
        with monkeypatch.context() as env:
            env.setenv("FES_DATA_DIR", str(data))
            env.delenv("FES_STORE", raising=False)
            capfd.readouterr()
            try:
                code: int | str | None = fes(["progress", *args])
            except SystemExit as exc:  # argparse's errors, as the interpreter would exit
                code = exc.code
            out, err = capfd.readouterr()
        if isinstance(code, str):  # SystemExit("message"): printed, exit 1
            err, code = err + code + "\n", 1
        return subprocess.CompletedProcess(["progress", *args], code or 0, out, err)

    return run


def test_a_save_based_on_an_older_version_is_refused_naming_the_other_edit(
    store_url: str,
) -> None:
    engine = open_engine(parse(store_url))
    try:
        first = {"patient_id": "p01", "channels": {"1": {"ceiling_ma": 40, "role": "quad_l"}}}
        v1 = documents.save(engine, "p01", "profile", first, 0, "laptop-a")
        assert v1.version == 1
        edit_a = {**first, "channels": {"1": {"ceiling_ma": 45, "role": "quad_l"}}}
        edit_b = {**first, "note": "skin red under electrode 1"}
        assert documents.save(engine, "p01", "profile", edit_a, 1, "laptop-a").version == 2
        with pytest.raises(EditConflict) as refused:
            documents.save(engine, "p01", "profile", edit_b, 1, "laptop-b")
        conflict = refused.value
        assert conflict.other.laptop_id == "laptop-a" and conflict.other.version == 2
        assert conflict.changed == ["channels.1.ceiling_ma"]
        words = str(conflict)
        assert "laptop-a" in words and "version 2" in words and "channels.1.ceiling_ma" in words
        assert conflict.other.author in words and conflict.other.saved_wall in words
        latest = documents.latest(engine, "p01", "profile")
        assert latest is not None and latest.body == edit_a  # not overwritten
        assert [v.version for v in documents.history(engine, "p01", "profile")] == [1, 2]
        # Based on the newest version, B's edit lands.
        merged = {**edit_a, "note": edit_b["note"]}
        assert documents.save(engine, "p01", "profile", merged, 2, "laptop-b").version == 3
    finally:
        engine.dispose()


def test_two_laptops_appending_tests_at_once_end_in_one_refusal(
    tmp_path: Path, store_url: str
) -> None:
    from stimulator.record.progress import ProgressTest

    profile = tmp_path / "P.yaml"
    profile.write_text(PROFILE.read_text())
    engine = open_engine(parse(store_url))
    try:
        a = StoredProgress(engine, store_url, "laptop-a")
        b = StoredProgress(engine, store_url, "laptop-b")
        assert load_progress(profile, None, a) is None and load_progress(profile, None, b) is None
        test = {
            "session": 1,
            "date": "2026-12-01",
            "channel": 1,
            "role": "quad_l",
            "current_ma": 60.0,
            "frequency_hz": 30.0,
            "pulse_width_us": 300,
            "duration_s": 180.0,
            "knee_angle_deg": 90.0,
            "max_force_n": 800.0,
            "residual_force_n": 300.0,
            "force_impulse_n_s": 90000.0,
            "max_ptp_mv": 5.0,
            "source": "test",
        }
        a.append(profile, "demo-001", [ProgressTest.model_validate(test)])
        with pytest.raises(EditConflict, match="laptop-a"):
            b.append(profile, "demo-001", [ProgressTest.model_validate({**test, "session": 2})])
        seen = load_progress(profile, None, b)
        assert seen is not None and [t.session for t in seen.tests] == [1]
    finally:
        engine.dispose()


def test_fes_progress_shows_every_laptops_tests_and_sessions(
    tmp_path: Path,
    store_url: str,
    fes_progress_here: Callable[..., subprocess.CompletedProcess[str]],
) -> None:
    profile = tmp_path / "P.yaml"
    profile.write_text(PROFILE.read_text())  # no seed beside it: only real tests
    for laptop, session, date in (("a", "1", "2026-12-01"), ("b", "2", "2026-12-03")):
        data = tmp_path / f"laptop-{laptop}"
        journal, _uuid = journal_with_session(data, 20, patient="demo-001")
        shipper = Shipper(journal, parse(store_url))
        shipper.ship_all()
        shipper.close()
        done = fes_progress_here(
            data, str(profile), "--record-test", "--channel", "1", "--duration-s", "20",
            "--session", session, "--date", date, "--store", store_url,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        assert "saved to" in done.stdout and f"version {session}" in done.stdout
    laptop_a = tmp_path / "laptop-a"
    shown = fes_progress_here(laptop_a, str(profile), "--sessions", "--store", store_url)
    assert shown.returncode == 0, shown.stderr
    assert "2026-12-01" in shown.stdout and "2026-12-03" in shown.stdout
    assert "2 recorded sessions of demo-001" in shown.stdout
    # Without the store, laptop a's data folder has none of it (files only).
    alone = fes_progress_here(laptop_a, str(profile))
    assert alone.returncode == 1 and "no progress tests" in alone.stderr


def test_a_bad_store_for_fes_progress_is_one_line(
    tmp_path: Path, fes_progress_here: Callable[..., subprocess.CompletedProcess[str]]
) -> None:
    """In a process of its own (the real-process smoke of ``fes_progress_here``):
    the same exit code and words as in this process."""
    args = (str(PROFILE), "--store", "postgresql://a:b@h/db")
    done = fes_progress(tmp_path, *args)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "pgpass" in done.stderr
    here = fes_progress_here(tmp_path, *args)
    assert (here.returncode, here.stdout, here.stderr) == (
        done.returncode,
        done.stdout,
        done.stderr,
    )
