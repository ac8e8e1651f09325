"""fes report SESSION --out DIR: the summary a clinician files — duration,
programs run, steps, intensity and force/fatigue over time per channel,
faults and refused inputs — as report.html with report.png, and summary.json."""

from __future__ import annotations

import argparse
import html
import json
import sys
from pathlib import Path
from typing import Any

from stimulator.session_data import SessionData, SessionNotFound, load_session
from stimulator.sessions import DEFAULT_DB


def summary(data: SessionData) -> dict[str, Any]:
    ready = data.of("ready")
    programs = sorted({str(data.meta.get("program", "?"))})
    return {
        "session": data.id,
        "patient": data.patient,
        "started": data.started_wall,
        "link": data.link,
        "duration_s": round(data.duration_s, 1),
        "ended_cleanly": data.ended_cleanly,
        "programs": programs,
        "loop_starts": len(ready),
        "steps": data.steps(),
        "transitions": [e["detail"] for e in data.events("transition")],
        "faults": [
            {"t_s": e.get("t_s"), "kind": e.get("kind"), "detail": e.get("detail")}
            for e in data.events("fault", "estop", "supervisor", "controller")
        ],
        "refused": [
            {"t_s": e.get("t_s"), "detail": e.get("detail")} for e in data.events("refused")
        ],
        "commands_refused": [p for _t, _d, p in data.of("command") if p.get("outcome") != "ack"],
        "charge_mc": {str(k): round(v, 1) for k, v in data.charge_mc().items()},
    }


def plot(data: SessionData, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    for ch, (ts, v) in sorted(data.channel_series("commanded_ma").items()):
        axes[0].plot(ts, v, lw=1, label=f"ch{ch}")
    axes[0].set_ylabel("commanded (mA)")
    axes[0].legend(ncol=6, fontsize=8)
    for ch, (ts, v) in sorted(data.channel_series("force_n").items()):
        axes[1].plot(ts, v, lw=1, label=f"ch{ch}")
    axes[1].set_ylabel("force (N, bench)")
    t0: int = data.records[0][0] if data.records else 0
    mw = [(t, p) for t, _d, p in data.of("mwave") if p.get("fatigue_index") is not None]
    for ch in sorted({int(p["channel"]) for _t, p in mw}):
        pts = [((t - t0) / 1e9, p["fatigue_index"]) for t, p in mw if int(p["channel"]) == ch]
        axes[2].plot([a for a, _ in pts], [b for _, b in pts], lw=1, label=f"ch{ch}")
    axes[2].set_ylabel("fatigue index (M-wave)")
    axes[2].set_xlabel("session time (s)")
    for t, _d, p in data.of("event"):
        if p.get("kind") in ("fault", "estop", "refused"):
            for ax in axes:
                ax.axvline((t - t0) / 1e9, color="red", lw=0.6, alpha=0.6)
    fig.suptitle(
        f"session {data.id}: {data.patient}, {data.duration_s:.0f} s, {data.steps()} steps"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _table(head: list[str], items: list[list[object]]) -> str:
    cells = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in items
    )
    return f"<table><tr>{cells}</tr>{body or '<tr><td>none</td></tr>'}</table>"


def render_html(s: dict[str, Any]) -> str:
    charge = ", ".join(f"ch{k} {v} mC" for k, v in s["charge_mc"].items()) or "—"
    end = "" if s["ended_cleanly"] else " (no clean end)"
    facts = [
        ["started", s["started"]],
        ["duration", f"{s['duration_s']} s{end}"],
        ["link", s["link"]],
        ["programs", ", ".join(s["programs"])],
        ["steps", s["steps"]],
        ["charge delivered", charge],
    ]
    faults = [[f.get("t_s"), f.get("kind"), f.get("detail")] for f in s["faults"]]
    refused = [[r.get("t_s"), r.get("detail")] for r in s["refused"]]
    nacks = [
        [c.get("name"), c.get("outcome"), c.get("code"), c.get("field")]
        for c in s["commands_refused"]
    ]
    title = f"FES session {s['session']} — {html.escape(s['patient'])}"
    alt = "intensity, force and fatigue index per channel over the session"
    return "\n".join(
        [
            '<!doctype html><html lang="en"><head><meta charset="utf-8">',
            f"<title>{title}</title>",
            "<style>body{font:16px system-ui;margin:2rem;max-width:70rem}"
            "td,th{padding:.2rem .6rem;text-align:left;border-bottom:1px solid #ccc}"
            "table{border-collapse:collapse}</style></head><body>",
            f"<h1>{title}</h1>",
            _table(["", ""], facts),
            f'<h2>Intensity, force and fatigue</h2><img src="report.png" alt="{alt}" width="100%">',
            f"<h2>Faults and stops ({len(faults)})</h2>",
            _table(["t (s)", "kind", "detail"], faults),
            f"<h2>Refused inputs ({len(refused)})</h2>",
            _table(["t (s)", "detail"], refused),
            f"<h2>Commands the device refused or did not answer ({len(nacks)})</h2>",
            _table(["command", "outcome", "code", "field"], nacks),
            "</body></html>",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fes report", description=__doc__.split("\n\n")[0])
    parser.add_argument("session", type=int)
    parser.add_argument("--db", type=Path, default=DEFAULT_DB)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    try:
        data = load_session(args.db, args.session)
    except SessionNotFound as exc:
        print(f"fes report: {exc}", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    s = summary(data)
    (args.out / "summary.json").write_text(json.dumps(s, indent=1))
    plot(data, args.out / "report.png")
    (args.out / "report.html").write_text(render_html(s))
    print(f"wrote {args.out / 'report.html'} (+ report.png, summary.json)")
    return 0
