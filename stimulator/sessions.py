"""fes sessions list|show|export: the session record read back.

fes sessions list [--db fes-sessions.sqlite]
fes sessions show ID
fes sessions export ID --out DIR      records.csv, telemetry.csv, mwave.csv,
                                      and the EMG as emg.edf (EDF+) and emg.csv"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from hal.emg_source import write_csv, write_edf
from stimulator.session_data import SessionData, SessionNotFound, list_sessions, load_session

DEFAULT_DB = Path("fes-sessions.sqlite")


def show(data: SessionData) -> str:
    kinds = Counter(k for _t, _d, k, _p in data.records)
    faults = data.events("fault", "estop", "supervisor", "controller")
    refused = data.events("refused")
    commands = data.of("command")
    nacks = [p for _t, _d, p in commands if p.get("outcome") != "ack"]
    lines = [
        f"session {data.id}: patient {data.patient}, started {data.started_wall}, link {data.link}",
        f"duration {data.duration_s:.1f} s, {len(data.records)} records"
        + ("" if data.ended_cleanly else " (no clean end: the console was stopped or killed)"),
        f"steps {data.steps()}, commands {len(commands)} ({len(nacks)} refused or timed out), "
        f"faults {len(faults)}, refused inputs {len(refused)}",
        "records by kind: " + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())),
    ]
    for ev in (faults + refused)[-10:]:
        lines.append(f"  {ev.get('t_s')} s {ev.get('kind')}: {ev.get('detail')}")
    return "\n".join(lines)


def export(data: SessionData, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    path = out / "records.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_host_ns", "t_device_us", "kind", "payload"])
        for t, d, kind, payload in data.records:
            if kind not in ("telemetry", "emg", "mwave"):
                w.writerow([t, "" if d is None else d, kind, json.dumps(payload)])
    written.append(path)
    tele = data.of("telemetry")
    channels = sorted({int(c) for _t, _d, p in tele for c in (p.get("commanded_ma") or {})})
    path = out / "telemetry.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["t_host_ns", "t_device_us", "state", "device_state"]
            + [f"ch{c}_{k}" for c in channels for k in ("commanded_ma", "reported_ma", "force_n")]
        )
        for t, d, p in tele:
            row: list[object] = [t, "" if d is None else d, p.get("state"), p.get("device_state")]
            for c in channels:
                for k in ("commanded_ma", "reported_ma", "force_n"):
                    row.append((p.get(k) or {}).get(str(c), ""))
            w.writerow(row)
    written.append(path)
    mw = data.of("mwave")
    if mw:
        path = out / "mwave.csv"
        keys = ["channel", "t_s", "valid", "ptp_mv", "latency_ms", "duration_ms", "area_mv_ms"]
        keys += ["ptp_norm", "fatigue_index", "force_ratio", "reason"]
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t_host_ns", *keys])
            for t, _d, p in mw:
                w.writerow([t, *(p.get(k, "") for k in keys)])
        written.append(path)
    written += _export_emg(data, out)
    return written


def _export_emg(data: SessionData, out: Path) -> list[Path]:
    """The EMG blocks as one continuous signal per channel from the first
    block on (gaps filled with 0 in EDF, which has no NaN; blank in CSV)."""
    blocks = [p for _t, _d, p in data.of("emg")]
    if not blocks:
        return []
    fs = float(blocks[0]["sample_rate_hz"])
    t0 = min(float(b["t0_s"]) for b in blocks)
    t_end = max(float(b["t0_s"]) + len(b["samples_mv"]) / fs for b in blocks)
    n = round((t_end - t0) * fs)
    signals: dict[int, np.ndarray] = {}
    for b in blocks:
        sig = signals.setdefault(int(b["channel"]), np.full(n, np.nan))
        i = round((float(b["t0_s"]) - t0) * fs)
        vals = np.array([np.nan if v is None else v for v in b["samples_mv"]], dtype=float)
        sig[i : i + vals.size] = vals[: max(0, n - i)]
    csv_path, edf_path = out / "emg.csv", out / "emg.edf"
    write_csv(csv_path, t0, fs, signals)
    whole = int(n // fs * fs)
    write_edf(
        edf_path, fs, {c: np.nan_to_num(s[:whole]) for c, s in signals.items()}, t0, range_mv=70.0
    )
    return [csv_path, edf_path]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fes sessions", description=__doc__.split("\n\n")[0])
    parser.add_argument("action", choices=["list", "show", "export"])
    parser.add_argument("session", nargs="?", type=int)
    parser.add_argument("--db", type=Path, default=DEFAULT_DB)
    parser.add_argument("--out", type=Path, help="export: the directory to write")
    args = parser.parse_args(argv)
    try:
        if args.action == "list":
            for s in list_sessions(args.db):
                clean = "" if s["ended_cleanly"] else "  (no clean end)"
                print(
                    f"{s['id']:4d}  {s['started']}  {s['patient']:<12} {s['duration_s']:8.1f} s "
                    f"{s['records']:7d} records  {s['link']}{clean}"
                )
            return 0
        if args.session is None:
            parser.error(f"{args.action} needs a session id")
        data = load_session(args.db, args.session)
        if args.action == "show":
            print(show(data))
            return 0
        if args.out is None:
            parser.error("export needs --out DIR")
        for path in export(data, args.out):
            print(f"wrote {path}")
        return 0
    except SessionNotFound as exc:
        print(f"fes sessions: {exc}", file=sys.stderr)
        return 1
