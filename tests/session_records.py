"""Reading a session record back (the SQLite file the host loop appends to),
and driving a console while watching its record: shared by the recording,
crash, shutdown and report tests."""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hal.protocol import Phase
from tests.console_fixture import Console

Rows = list[tuple[str, dict[str, Any]]]


def records(db: Path, kind: str | None = None) -> Rows:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    q = "SELECT kind, payload FROM records" + (" WHERE kind = ?" if kind else "") + " ORDER BY id"
    rows = conn.execute(q, (kind,) if kind else ()).fetchall()
    conn.close()
    return [(k, json.loads(p)) for k, p in rows]


def post(c: Console, path: str, body: dict[str, Any]) -> int:
    import httpx2

    r = httpx2.post(
        c.base + path,
        json=body,
        headers={"Authorization": f"Bearer {c.token}", "Origin": c.base},
        timeout=5,
    )
    return r.status_code


def stand(c: Console) -> None:
    """Arm (the console starts disarmed), then the run button."""
    wait_records(c.db, lambda rows: any(k == "ready" for k, _ in rows))
    assert post(c, "/api/arm", {}) == 200
    wait_records(
        c.db,
        lambda rows: any(k == "telemetry" and p["device_state"] == "ARMED" for k, p in rows),
    )
    assert post(c, "/api/press", {"handle": "right", "control": "run"}) == 200


def wait_records(db: Path, pred: Callable[[Rows], bool], timeout: float = 15.0) -> Rows:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            rows = records(db)
        except sqlite3.Error:
            rows = []
        if pred(rows):
            return rows
        time.sleep(0.1)
    raise AssertionError("the record never showed it")


def force_panel_drawn(png: Path) -> bool:
    """The report's middle panel (force) has data lines in it, not just axes:
    coloured pixels across most of its width (a stop's red marker is one
    column; the legend's samples are a few)."""
    import matplotlib.image

    img = matplotlib.image.imread(str(png))[..., :3]
    h, w = img.shape[:2]
    panel = img[int(0.36 * h) : int(0.62 * h), int(0.1 * w) : int(0.95 * w)]
    coloured = (panel.max(axis=2) - panel.min(axis=2)) > 0.3  # not white, grey or black
    return float(coloured.any(axis=0).mean()) > 0.5


def device_log(folder: Path) -> list[dict[str, Any]]:
    """The one device log a run left in ``folder``/device-logs, its whole lines."""
    (log,) = (folder / "device-logs").glob("device-*.jsonl")
    return [json.loads(line) for line in log.read_text().splitlines() if line.endswith("}")]


def assert_the_device_sat_him_down(folder: Path) -> None:
    """The device's own log: stance, the sit-down and standby, then disarmed,
    and no fallback (the host sat him down, not the device's link loss)."""
    device = device_log(folder)
    phases = [r["phase"] for r in device if r["event"] == "SetPhase"]
    assert phases[-3:] == [Phase.STANCE, Phase.SIT_DOWN, Phase.STANDBY]
    assert [r["armed"] for r in device if r["event"] == "Arm"][-1] == 0
    assert not any(r["event"].startswith("fallback") for r in device)


def assert_sat_down_by_the_run_button(rows: Rows) -> None:
    """The record's last two transitions: the program's own sit-down."""
    moves = [p["detail"] for k, p in rows if k == "event" and p["kind"] == "transition"]
    assert moves[-2:] == [
        "STANCE -> SIT_DOWN: run button",
        "SIT_DOWN -> STANDBY: sit-down ramp complete",
    ]
