"""The store (stimulator/store/): one schema owned by Alembic on SQLite and
PostgreSQL, append-only on both, the journal shipped to a server
idempotently and through a partition, and one-line refusals for a bad URL
or an unreachable server. Each engine case runs on both engines; the
PostgreSQL cases skip, saying why, where no server can be started
(tests/postgres_server.py)."""

from __future__ import annotations

import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from sqlalchemy import func, select, text
from sqlalchemy.exc import DBAPIError

from stimulator import exit_codes
from stimulator.commands.cli import main as fes
from stimulator.record.recorder import Recorder
from stimulator.store import migrate
from stimulator.store.engine import CONNECT_TIMEOUT_S, open_engine
from stimulator.store.errors import StoreError, StoreUrlError
from stimulator.store.schema import records, sessions
from stimulator.store.shipper import Shipper
from stimulator.store.store import open_store
from stimulator.store.url import parse, passfile, resolve
from tests.postgres_server import PgServer, store_url

__all__ = ["store_url"]  # the fixture, on both engines

# Schema 1, as stimulator/record/recorder.py wrote it before the store.
SCHEMA_1 = """
CREATE TABLE sessions (id INTEGER PRIMARY KEY, started_wall TEXT NOT NULL,
    started_host_ns INTEGER NOT NULL, patient TEXT NOT NULL, link TEXT NOT NULL,
    meta TEXT NOT NULL);
CREATE TABLE records (id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES sessions(id),
    t_host_ns INTEGER NOT NULL, t_device_us INTEGER, kind TEXT NOT NULL, payload TEXT NOT NULL);
CREATE TRIGGER records_no_update BEFORE UPDATE ON records
    BEGIN SELECT RAISE(ABORT, 'the session record is append-only'); END;
CREATE TRIGGER records_no_delete BEFORE DELETE ON records
    BEGIN SELECT RAISE(ABORT, 'the session record is append-only'); END;
CREATE TRIGGER sessions_no_update BEFORE UPDATE ON sessions
    BEGIN SELECT RAISE(ABORT, 'the session record is append-only'); END;
CREATE TRIGGER sessions_no_delete BEFORE DELETE ON sessions
    BEGIN SELECT RAISE(ABORT, 'the session record is append-only'); END;
PRAGMA user_version=1;
"""


def journal_with_session(folder: Path, n: int, patient: str = "p01") -> tuple[Path, str]:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "fes-sessions.sqlite"
    rec = Recorder(path)
    rec.start_session(patient, "sim:serial?plant=1", {"demo": True}, device_id="stim-A")
    for i in range(n):
        rec.record("telemetry", {"i": i, "steps": i // 10})
    rec.close({"ended": "clean"})
    assert rec.session_uuid is not None
    return path, rec.session_uuid


def server_rows(url: str, session_uuid: str) -> list[tuple[int, str, str]]:
    engine = open_engine(parse(url))
    try:
        with engine.connect() as conn:
            return [
                (int(seq), kind, payload)
                for seq, kind, payload in conn.execute(
                    select(records.c.seq, records.c.kind, records.c.payload)
                    .join(sessions, sessions.c.id == records.c.session_id)
                    .where(sessions.c.session_uuid == session_uuid)
                    .order_by(records.c.id)
                )
            ]
    finally:
        engine.dispose()


def journal_rows(path: Path) -> list[tuple[int, str, str]]:
    conn = sqlite3.connect(path)
    rows = conn.execute("SELECT seq, kind, payload FROM records ORDER BY id").fetchall()
    conn.close()
    return [(int(s), k, p) for s, k, p in rows]


def test_the_schema_is_alembics_on_both_engines_and_append_only(store_url: str) -> None:
    engine = open_engine(parse(store_url))
    try:
        with engine.begin() as conn:
            assert migrate.current(conn) == migrate.HEAD
            key = conn.execute(
                sessions.insert().values(
                    started_wall="2026-12-24T00:00:00+00:00",
                    started_host_ns=1,
                    patient="p01",
                    link="sim",
                    meta="{}",
                    session_uuid="u1",
                    laptop_id="l1",
                    device_id="d1",
                )
            ).inserted_primary_key
            assert key is not None
            sid = key[0]
            conn.execute(
                records.insert().values(
                    session_id=sid, seq=1, t_host_ns=1, kind="event", payload="{}"
                )
            )
        for sql in (
            "UPDATE records SET kind = 'x'",
            "DELETE FROM records",
            "UPDATE sessions SET patient = 'x'",
            "DELETE FROM sessions",
        ):
            with pytest.raises(DBAPIError, match="append-only"), engine.begin() as conn:
                conn.execute(text(sql))
        with engine.connect() as conn:
            assert conn.execute(select(records.c.kind)).scalars().all() == ["event"]
    finally:
        engine.dispose()


def test_a_schema_1_file_keeps_its_rows_and_gains_stable_ids(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite"
    conn = sqlite3.connect(path)
    conn.executescript(SCHEMA_1)
    conn.execute(
        "INSERT INTO sessions VALUES (1, '2026-01-01T00:00:00+00:00', 5, 'p01', 'sim', '{}')"
    )
    conn.executemany(
        "INSERT INTO records (session_id, t_host_ns, kind, payload) VALUES (1, ?, 'event', '{}')",
        [(t,) for t in (5, 6, 7)],
    )
    conn.commit()
    conn.close()
    rec = Recorder(path)  # migrates: stamped as revision 1, upgraded to HEAD
    rec.start_session("p01", "sim", {})
    rec.record("event", {})
    rec.close()
    conn = sqlite3.connect(path)
    assert conn.execute("SELECT version_num FROM alembic_version").fetchone()[0] == migrate.HEAD
    old = conn.execute("SELECT session_uuid FROM sessions WHERE id = 1").fetchone()[0]
    assert old and len(old) == 32
    assert conn.execute("SELECT seq FROM records WHERE session_id = 1 ORDER BY id").fetchall() == [
        (1,),
        (2,),
        (3,),
    ]
    with pytest.raises(sqlite3.DatabaseError, match="append-only"):
        conn.execute("DELETE FROM records")
    conn.close()
    store = open_store(str(path), path)
    assert [s["records"] for s in store.list_sessions()] == [3, 2]
    store.close()


def test_a_password_in_the_url_is_refused_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(StoreUrlError, match="pgpass"):
        parse("postgresql://clin:secret@db.clinic/fes")
    for argv in (
        ["sessions", "list", "--store", "postgresql://clin:secret@db.clinic/fes"],
        ["sessions", "list", "--store", "mysql://db.clinic/fes"],
        ["report", "1", "--out", "/tmp/x", "--store", "postgresql://clin@db.clinic"],
    ):
        assert fes(argv) == exit_codes.CONFIG
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--store" in err, err
        assert "secret" not in err


def test_an_unreachable_server_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url = f"postgresql://nobody@/fes?host={tmp_path}/no-server-here"
    assert fes(["sessions", "list", "--store", url]) == exit_codes.OUTPUT
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and url in err, err
    with pytest.raises(StoreError):
        open_engine(parse(url))


def test_shipping_is_idempotent_and_a_lost_mark_duplicates_nothing(
    tmp_path: Path, store_url: str
) -> None:
    journal, uuid_ = journal_with_session(tmp_path / "laptop", 1200)
    before_mark = tmp_path / "copy.sqlite"
    shutil.copy(journal, before_mark)  # the journal as a crash left it: shipped, unmarked
    shipper = Shipper(journal, parse(store_url), batch_rows=250)
    assert shipper.unshipped() == 1201  # with session_end
    assert shipper.ship_all() == 1201
    assert shipper.unshipped() == 0 and shipper.ship_all() == 0
    shipper.close()
    again = Shipper(before_mark, parse(store_url), batch_rows=333)
    assert again.unshipped() == 1201
    assert again.ship_all() == 1201  # sent again ...
    again.close()
    assert server_rows(store_url, uuid_) == journal_rows(journal)  # ... and stored once
    store = open_store(store_url, journal)
    listed = store.list_sessions()
    assert [(s["patient"], s["records"], s["ended_cleanly"]) for s in listed] == [
        ("p01", 1201, True)
    ]
    assert store.load_session(listed[0]["id"]).end["ended"] == "clean"
    store.close()


def test_a_session_records_the_laptop_and_the_device(tmp_path: Path, store_url: str) -> None:
    journal, uuid_ = journal_with_session(tmp_path / "laptop", 3)
    shipper = Shipper(journal, parse(store_url))
    shipper.ship_all()
    shipper.close()
    laptop = (tmp_path / "laptop" / "laptop-id").read_text().strip()
    engine = open_engine(parse(store_url))
    with engine.connect() as conn:
        row = conn.execute(
            select(sessions.c.laptop_id, sessions.c.device_id).where(
                sessions.c.session_uuid == uuid_
            )
        ).one()
    engine.dispose()
    assert tuple(row) == (laptop, "stim-A")


SHIP_FOREVER = """
import sys, time
from pathlib import Path
from stimulator.store.shipper import Shipper
from stimulator.store.url import parse, passfile, resolve
s = Shipper(Path(sys.argv[1]), parse(sys.argv[2]), batch_rows=50)
while s.ship_once():
    time.sleep(0.01)
"""


def test_kill_9_of_the_shipper_mid_batch_then_a_restart_gives_the_same_rows(
    tmp_path: Path, store_url: str
) -> None:
    journal, uuid_ = journal_with_session(tmp_path / "laptop", 3000)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    proc = subprocess.Popen([sys.executable, "-c", SHIP_FOREVER, str(journal), store_url], env=env)
    engine = open_engine(parse(store_url))
    count = select(func.count()).select_from(records)
    try:
        deadline = time.monotonic() + 60
        with engine.connect() as conn:
            while conn.execute(count).scalar_one() < 300:
                assert proc.poll() is None and time.monotonic() < deadline
                conn.rollback()  # a fresh snapshot for the next count
                time.sleep(0.02)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        engine.dispose()
    shipped = len(server_rows(store_url, uuid_))
    assert 0 < shipped < 3001  # killed mid-shipping
    shipper = Shipper(journal, parse(store_url))
    shipper.ship_all()
    shipper.close()
    assert server_rows(store_url, uuid_) == journal_rows(journal)


def test_a_partition_keeps_the_loop_going_and_everything_arrives_once_in_order(
    tmp_path: Path, pg_server: PgServer
) -> None:
    if not pg_server.own:
        pytest.skip("FES_TEST_POSTGRES_URL names a server this test cannot stop")
    url = pg_server.new_database()
    journal = tmp_path / "laptop" / "fes-sessions.sqlite"
    journal.parent.mkdir()
    rec = Recorder(journal)
    rec.start_session("p01", "sim", {})
    shipper = Shipper(journal, parse(url), period_s=0.05)
    shipper.start()
    worst_s = 0.0
    stopped = threading.Event()

    def write(n: int) -> None:
        nonlocal worst_s
        for i in range(n):
            t0 = time.perf_counter()
            rec.record("telemetry", {"i": i})
            worst_s = max(worst_s, time.perf_counter() - t0)
            time.sleep(0.001)

    try:
        write(300)
        assert rec.flush()
        pg_server.stop()
        stopped.set()
        write(300)  # the server is down: the journal takes them
        assert rec.flush()
        assert shipper.unshipped() > 0
        pg_server.start()
        stopped.clear()
        write(300)
        rec.close({"ended": "clean"})
        deadline = time.monotonic() + 30
        while shipper.unshipped():
            assert time.monotonic() < deadline, shipper.state()
            time.sleep(0.05)
        assert shipper.state().reachable is True
    finally:
        if stopped.is_set():
            pg_server.start()
        shipper.close()
    assert rec.session_uuid is not None
    rows = server_rows(url, rec.session_uuid)
    assert rows == journal_rows(journal)
    assert [seq for seq, _k, _p in rows] == list(range(1, 902))
    # record() never waits on the server: a wait behind the shipper's
    # connect would take its 3 s timeout. A tighter wall-clock bound only
    # measures how loaded the machine is (bench/store_lateness.py times it).
    assert worst_s < CONNECT_TIMEOUT_S / 3, f"record() waited {worst_s * 1e3:.1f} ms"


def test_the_store_comes_from_the_option_then_the_environment_then_the_data_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("FES_STORE", raising=False)
    default = tmp_path / "fes-sessions.sqlite"
    assert resolve(None, default).path == default
    monkeypatch.setenv("FES_STORE", "postgresql://clin@db.clinic/fes?sslmode=verify-full")
    env = resolve(None, default)
    assert (
        env.is_server and env.url == "postgresql+psycopg://clin@db.clinic/fes?sslmode=verify-full"
    )
    assert resolve(f"sqlite:///{tmp_path}/x.sqlite", default).path == tmp_path / "x.sqlite"
    with pytest.raises(StoreUrlError, match="pgpass"):
        resolve("postgresql://clin@db.clinic/fes?password=x", default)


def test_a_password_file_in_the_data_folder_only_its_owner_may_read(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("PGPASSFILE", raising=False)
    assert passfile(tmp_path) is None
    secret = tmp_path / "store.pgpass"
    secret.write_text("db.clinic:5432:fes:clin:pw\n")
    secret.chmod(0o644)
    with pytest.raises(StoreUrlError, match="chmod 600"):
        passfile(tmp_path)
    secret.chmod(0o600)
    assert passfile(tmp_path) == secret
    monkeypatch.setenv("PGPASSFILE", str(tmp_path / "elsewhere"))
    assert passfile(tmp_path) is None  # libpq's own setting wins
