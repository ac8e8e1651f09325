"""The console with a clinic's store (``fes console --store``): the page's
count of records not shipped yet, and a partition through a real console —
the server stopped mid-walk, the walk going on into the journal, the server
started: every record on the server once and in order. Two consoles on two
data folders as two laptops against one server: their interleaved sessions
of one patient both on the progress page, their concurrent profile edits
ending in one refusal naming the other. kill -9 of a console mid-shipping,
then a restart: the server ends with the journal's records, once each."""

from __future__ import annotations

import json
import signal
import sqlite3
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import pytest
import yaml
from sqlalchemy import func, select
from sqlalchemy.engine import Engine

from stimulator.store.engine import open_engine
from stimulator.store.schema import records, sessions
from stimulator.store.shipper import Shipper
from stimulator.store.url import parse
from tests.console_fixture import Console, console
from tests.postgres_server import PgServer
from tests.session_records import Rows, stand
from tests.session_records import records as journal_records


def _store(c: Console) -> dict[str, Any]:
    req = urllib.request.Request(
        c.base + "/api/store", headers={"Authorization": f"Bearer {c.token}"}
    )
    with urllib.request.urlopen(req, timeout=10) as r:
        data: dict[str, Any] = json.loads(r.read())
    return data


def _call(
    c: Console, path: str, body: Any = None, headers: dict[str, str] | None = None
) -> tuple[int, Any, dict[str, str]]:
    """Status, JSON answer and headers of a GET (or a PUT of ``body``)."""
    req = urllib.request.Request(
        c.base + path,
        data=None if body is None else json.dumps(body).encode(),
        method="GET" if body is None else "PUT",
        headers={
            "Authorization": f"Bearer {c.token}",
            "Origin": c.base,
            "Content-Type": "application/json",
            **(headers or {}),
        },
    )
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, json.loads(r.read()), dict(r.headers)
    except urllib.error.HTTPError as refused:
        return refused.code, json.loads(refused.read()), dict(refused.headers)


def _journal(db: Path) -> dict[str, list[tuple[Any, ...]]]:
    """Each session's records in a journal, by session uuid, in order."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        found: dict[str, list[tuple[Any, ...]]] = {}
        for uuid_, seq, kind, payload in conn.execute(
            "SELECT s.session_uuid, r.seq, r.kind, r.payload FROM records r "
            "JOIN sessions s ON s.id = r.session_id ORDER BY r.id"
        ):
            found.setdefault(uuid_, []).append((seq, kind, payload))
        return found
    finally:
        conn.close()


def _on_server(server: Engine) -> dict[str, list[tuple[Any, ...]]]:
    """Each session's records on the server, by session uuid, in order.
    One engine per test: ``open_engine`` runs the schema migration's check,
    which polling at 10 Hz paid for again on every look."""
    with server.connect() as conn:
        rows = conn.execute(
            select(sessions.c.session_uuid, records.c.seq, records.c.kind, records.c.payload)
            .join(sessions, sessions.c.id == records.c.session_id)
            .order_by(records.c.id)
        ).all()
    found: dict[str, list[tuple[Any, ...]]] = {}
    for uuid_, seq, kind, payload in rows:
        found.setdefault(uuid_, []).append((seq, kind, payload))
    return found


def _sessions_on_server(server: Engine) -> int:
    """How many sessions have records on the server (``len(_on_server(...))``
    without reading every record back at each look)."""
    with server.connect() as conn:
        return int(
            conn.execute(select(func.count(func.distinct(records.c.session_id)))).scalar_one()
        )


def _records_on_server(server: Engine, session_uuid: str) -> int:
    with server.connect() as conn:
        return int(
            conn.execute(
                select(func.count())
                .select_from(records.join(sessions, sessions.c.id == records.c.session_id))
                .where(sessions.c.session_uuid == session_uuid)
            ).scalar_one()
        )


def _journal_count(db: Path) -> int:
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    except sqlite3.Error:
        return 0
    try:
        return int(conn.execute("SELECT COUNT(*) FROM records").fetchone()[0])
    except sqlite3.Error:  # not created yet
        return 0
    finally:
        conn.close()


def _session_uuid(db: Path) -> str:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        (uuid_,) = conn.execute("SELECT session_uuid FROM sessions").fetchone()
        return str(uuid_)
    finally:
        conn.close()


def _wait_journal(db: Path, more_than: int, timeout_s: float = 15.0) -> Rows:
    """The journal once it holds more than ``more_than`` records, read back
    (and integrity-checked) once: a walk's record is thousands of rows, and
    reading them all at each look cost more CPU than the look."""
    _until(f"more than {more_than} records", lambda: _journal_count(db) > more_than, timeout_s)
    return journal_records(db)


def _until(what: str, pred: Any, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, what
        time.sleep(0.1)


def test_the_console_ships_through_a_partition_and_shows_what_is_not_shipped(
    tmp_path: Path, pg_server: PgServer
) -> None:
    if not pg_server.own:
        pytest.skip("FES_TEST_POSTGRES_URL names a server this test cannot stop")
    url = pg_server.new_database()
    server = open_engine(parse(url))
    stopped = False
    try:
        with console(tmp_path, "--store", url) as c:
            stand(c)
            # While the patient stands, "nothing unshipped" is a moment, not
            # a state (a loaded machine may never poll it): wait on what only
            # grows, the session's records on the server.
            _wait_journal(c.db, 0)
            uuid_ = _session_uuid(c.db)
            _until(
                "shipping",
                lambda: _store(c)["store_reachable"] and _records_on_server(server, uuid_) > 0,
            )
            assert _store(c)["store"] == url
            pg_server.stop()
            stopped = True
            before = len(_wait_journal(c.db, 0))
            rows = _wait_journal(c.db, before + 100)
            assert len(rows) > before + 100  # the walk goes on into the journal
            _until("the page says so", lambda: _store(c)["store_reachable"] is False)
            assert _store(c)["unshipped"] > 0
            pg_server.start()
            stopped = False
            server.dispose()  # its pooled connections died with the server
            _until(
                "shipped past the outage once back",
                lambda: _records_on_server(server, uuid_) > len(rows),
                60.0,
            )
            _until("the page says so again", lambda: _store(c)["store_reachable"] is True)
            c.proc.send_signal(signal.SIGINT)
            c.proc.wait(timeout=60)
            err = c.proc.stderr.read() if c.proc.stderr else ""
            out = c.proc.stdout.read() if c.proc.stdout else ""
    finally:
        if stopped:
            pg_server.start()
    outage = [line for line in (out + err).splitlines() if "recording to the journal" in line]
    assert len(outage) == 1, out + err  # one line per outage
    # What the console recorded after its last ship is shipped on its next
    # start; what was shipped is exactly the journal's start, once, in order.
    journal = sqlite3.connect(c.db)
    local = journal.execute("SELECT seq, kind, payload FROM records ORDER BY id").fetchall()
    journal.close()
    server.dispose()
    engine = open_engine(parse(url))
    with engine.connect() as conn:
        shipped = conn.execute(
            select(records.c.seq, records.c.kind, records.c.payload)
            .join(sessions, sessions.c.id == records.c.session_id)
            .where(sessions.c.session_uuid == uuid_)
            .order_by(records.c.id)
        ).all()
    engine.dispose()
    assert [tuple(r) for r in shipped] == [tuple(r) for r in local[: len(shipped)]]
    assert len(shipped) > len(rows)


def test_two_consoles_on_one_server_share_the_patient_and_refuse_one_of_two_edits(
    tmp_path: Path, pg_server: PgServer
) -> None:
    url = pg_server.new_database()
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    # Not the profile in use: nothing of it may change under a standing patient.
    name = "second-patient.yaml"
    server = open_engine(parse(url))
    with console(tmp_path / "a", "--store", url) as a, console(tmp_path / "b", "--store", url) as b:
        stand(a)
        stand(b)  # both walk at once: their records interleave on the server
        _wait_journal(b.db, 200)
        # While both walk, "nothing unshipped" is a moment, not a state:
        # wait for both sessions on the server instead.
        _until("both sessions on the server", lambda: _sessions_on_server(server) == 2, 60.0)
        status, progress, _h = _call(a, "/api/progress")
        assert status == 200, progress
        laptops = {(p / "laptop-id").read_text().strip() for p in (tmp_path / "a", tmp_path / "b")}
        assert len(laptops) == 2
        assert {s["laptop_id"] for s in progress["sessions"]} == laptops, progress["sessions"]
        assert {s["patient"] for s in progress["sessions"]} == {"demo-001"}
        # Both clinicians open the profile, then both save an edit of it.
        _s, profile_a, head_a = _call(a, f"/api/profiles/{name}")
        _s, profile_b, head_b = _call(b, f"/api/profiles/{name}")
        assert head_a["etag"] == head_b["etag"]
        profile_a["channels"][2]["frequency_hz"] = 25
        profile_b["channels"][3]["frequency_hz"] = 30
        first = _call(a, f"/api/profiles/{name}", profile_a, {"If-Match": head_a["etag"]})
        second = _call(b, f"/api/profiles/{name}", profile_b, {"If-Match": head_b["etag"]})
    assert first[0] == 200, first
    assert second[0] == 409, second
    conflict = second[1]["conflict"]
    laptop_a = (tmp_path / "a" / "laptop-id").read_text().strip()
    assert conflict["laptop_id"] == laptop_a and "channels" in conflict["changed"]
    assert laptop_a in second[1]["error"] and conflict["saved_wall"] in second[1]["error"]
    on_b = yaml.safe_load((tmp_path / "b" / "patients" / name).read_text())
    assert on_b["channels"][3]["frequency_hz"] != 30, "laptop b wrote nothing"
    # The two sessions overlapped in time: interleaved, not one after the other.
    with server.connect() as conn:
        spans = conn.execute(
            select(sessions.c.laptop_id, records.c.t_host_ns).join(
                sessions, sessions.c.id == records.c.session_id
            )
        ).all()
    server.dispose()
    by_laptop: dict[str, list[int]] = {}
    for laptop_id, t_ns in spans:
        by_laptop.setdefault(laptop_id, []).append(int(t_ns))
    (lo_a, hi_a), (lo_b, hi_b) = [(min(t), max(t)) for t in by_laptop.values()]
    assert lo_a < hi_b and lo_b < hi_a


def test_kill_9_of_the_console_mid_shipping_then_a_restart_ships_the_journal_once(
    tmp_path: Path, pg_server: PgServer
) -> None:
    url = pg_server.new_database()
    server = open_engine(parse(url))
    with console(tmp_path, "--store", url) as c:
        stand(c)
        _until("shipping under way", lambda: _sessions_on_server(server) == 1)
        _wait_journal(c.db, 300)
        c.proc.kill()  # kill -9, mid-walk and mid-shipping
        c.proc.wait(timeout=30)
    (killed,) = _journal(c.db)
    shipped = len(_on_server(server)[killed])
    assert shipped < len(_journal(c.db)[killed])  # killed mid-shipping: a part was not yet
    with console(tmp_path, "--store", url, again=True) as again:
        # The killed session is complete in the journal: the restart ships
        # the rest of it, each record once, in order.
        whole = _journal(again.db)[killed]
        _until(
            "the killed session shipped",
            lambda: _records_on_server(server, killed) >= len(whole),
            60.0,
        )
        assert _on_server(server)[killed] == whole
        again.proc.send_signal(signal.SIGINT)
        again.proc.wait(timeout=60)
    # What the restart recorded after its last ship goes on its next start;
    # shipping it now ends as a clean run would: the journal, once, in order.
    shipper = Shipper(again.db, parse(url))
    shipper.ship_all()
    shipper.close()
    assert _on_server(server) == _journal(again.db)
    assert len(_journal(again.db)) == 2
    server.dispose()
