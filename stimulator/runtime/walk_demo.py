"""``fes demo``: a short scripted session on the embedded simulated
stimulator (stand up, intensity adjust, ten alternating steps, sit down),
progress in the terminal, then a summary, the report and a PNG timeline,
and the session record (SQLite, as the console keeps it).

Where it writes: with ``--out DIR``, everything in DIR (the record as
``DIR/fes-sessions.sqlite``); without it, the report and PNG in the data
folder's ``demo/`` and the session in the data folder's record, beside the
console's sessions (stimulator/data_dir.py); ``--db`` names the record.

Ctrl-C (or SIGTERM) ends it safely: a standing patient is sat down by the
program first, then the device is disarmed, and it says so (exit code 130,
143 for SIGTERM); the record's ``session_end`` says how it ended. Its output
may go to a pipe whose reader the same Ctrl-C ended (``fes demo | tee``):
every line goes through ``safe_print``, which never raises (issue 29)."""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any
from urllib.parse import quote

from control.program import WalkingProgram
from hal.deadline import wait_until
from hal.profile import HardwareProfile
from hal.walker import WalkerScript
from stimulator import exit_codes
from stimulator.data_dir import SESSIONS_DB, demo_dir, sessions_db
from stimulator.prescription.patient import PatientProfile
from stimulator.record.recorder import Recorder
from stimulator.runtime.session_end import EndRequest, end_on_signals
from stimulator.runtime.walk_session import plot_session, run_session
from stimulator.safe_output import safe_print
from stimulator.store.shipper import Shipper, shipper_for
from stimulator.store.url import StoreUrl


def output_places(out: Path | None, db: Path | None) -> tuple[Path, Path]:
    """(folder for the report and PNG, session record)."""
    folder = out if out is not None else demo_dir()
    if db is None:
        db = folder / SESSIONS_DB if out is not None else sessions_db()
    return folder, db


def _say_outage(line: str) -> None:
    safe_print(f"fes demo: {line}", file=sys.stderr)


def _ship_the_rest(shipper: Shipper, wait_s: float = 10.0) -> None:
    """After the session: what the background thread has not shipped yet,
    waited for a little; what is left stays in the journal for the next run."""
    t0 = time.monotonic()
    wait_until(lambda: shipper.unshipped() == 0, wait_s, 0.05)
    shipping = shipper.state()
    shipper.close()
    if shipping.unshipped == 0:
        safe_print(
            f"shipped to {shipper.target.shown}: all records "
            f"({time.monotonic() - t0:.2f} s after the session ended)"
        )
    else:
        safe_print(
            f"{shipping.unshipped} records not shipped yet to {shipper.target.shown} "
            f"({shipping.last_error or 'still shipping'}); they stay in {shipper.journal} "
            "and ship with the next run"
        )


def run(
    script_path: Path,
    script: WalkerScript,
    out: Path | None,
    hardware: HardwareProfile,
    patient: PatientProfile,
    program: WalkingProgram,
    lsl: bool = False,
    db: Path | None = None,
    hardware_path: Path | None = None,
    store: StoreUrl | None = None,
) -> int:
    out_dir, db = output_places(out, db)
    out_dir.mkdir(parents=True, exist_ok=True)
    db.parent.mkdir(parents=True, exist_ok=True)
    end = EndRequest(say=lambda text: safe_print(f"fes demo: {text}"))
    with end_on_signals(end), tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "device.jsonl"
        # The walker's handles carry load cells, as an instrumented walker's do:
        # the standing controller reads them beside the device's EMG.
        address = (
            f"sim:serial?plant=1&handles=1&script={quote(str(script_path))}&log={quote(str(log))}"
        )
        if hardware_path is not None:
            # The virtual device runs the same profile as the host (its link
            # speed sets what EMG the device may stream).
            address += f"&profile={quote(str(hardware_path))}"
        safe_print(
            f"embedded virtual stimulator, patient {patient.patient_id}, program "
            f"{program.name}, script '{script.name}' ({script.duration_s:g} s); "
            "Ctrl-C ends it safely (a standing patient is sat down first)"
        )
        recorder = Recorder(db)
        # The loop writes to the journal only; a clinic's server gets it
        # from the shipper's thread, whenever it is reachable.
        shipper = None if store is None else shipper_for(db, store, _say_outage)
        session = recorder.start_session(
            patient.patient_id,
            f"{address.split('?')[0]} (embedded virtual stimulator)",
            {"program": program.name, "script": script.name, "demo": True},
        )
        ended = "the session did not start"
        try:
            report = run_session(
                address,
                hardware,
                patient,
                program,
                script.duration_s + 1.0,
                log,
                safe_print,
                recorder,
                lsl,
                end,
            )
            ended = _how(report, end)
        finally:
            recorder.flush()
            recorder.close({"ended": ended, "reason": end.why or "end of the script"})
            if shipper is not None:
                _ship_the_rest(shipper)
    report["script"] = script.name
    (out_dir / "demo-report.json").write_text(json.dumps(report, indent=1))
    roles: dict[int, str] = {c.channel: c.role for c in patient.channels}
    plot_session(report, out_dir / "demo-timeline.png", roles)
    _summary(report, patient, out_dir, db, session)
    if end.why is not None:
        safe_print(f"demo interrupted: {ended}")
        return end.exit_code
    swings = sum(1 for ev in script.events if ev.control == "swing")
    forces = report["device"]["plant_force_n"]
    held = not any(f.get("buckled_l") or f.get("buckled_r") for f in forces)
    ok = (
        report["steps"] == swings
        and report["final_state"] == "STANDBY"
        and not report["faults"]
        and held
    )
    safe_print("demo finished: " + ("ok" if ok else "NOT AS EXPECTED"))
    return exit_codes.OK if ok else exit_codes.FAILED


def _how(report: dict[str, Any], end: EndRequest) -> str:
    first = "sat the patient down first; " if report.get("sat_down_first") else ""
    how = f"{first}{report.get('ended')}"
    return f"{end.why}: {how}" if end.why else how


def stance_current_lines(report: dict[str, Any], patient: PatientProfile) -> list[str]:
    """Each quadriceps' current at the start and the end of the longest
    stance: on the standing controller it rises as the muscle tires."""
    rows = report["timeline"]
    spans: list[tuple[int, int]] = []
    start: int | None = None
    for i, r in enumerate(rows):
        if r["state"] == "STANCE" and start is None:
            start = i
        elif r["state"] != "STANCE" and start is not None:
            spans.append((start, i - 1))
            start = None
    if start is not None:
        spans.append((start, len(rows) - 1))
    if not spans:
        return []
    a, b = max(spans, key=lambda s: rows[s[1]]["t_s"] - rows[s[0]]["t_s"])
    # A second in: the hand-over's first moves are the controller finding its level.
    first = next((i for i in range(a, b + 1) if rows[i]["t_s"] >= rows[a]["t_s"] + 1.0), a)
    out = []
    for ch in sorted(c.channel for c in patient.channels if c.role.startswith("quad")):
        key = str(ch) if str(ch) in rows[first]["commanded_ma"] else ch
        out.append(
            f"  channel {ch} in stance  {rows[first]['commanded_ma'][key]:.0f} mA at "
            f"{rows[first]['t_s']:.0f} s -> {rows[b]['commanded_ma'][key]:.0f} mA at "
            f"{rows[b]['t_s']:.0f} s"
        )
    return out


def _summary(
    report: dict[str, Any], patient: PatientProfile, out_dir: Path, db: Path, session: int
) -> None:
    forces = report["device"]["plant_force_n"]
    quad_peak = max(
        (
            f.get(f"ch{c.channel}", 0)
            for f in forces
            for c in patient.channels
            if c.role.startswith("quad")
        ),
        default=0.0,
    )
    timing = report["timing"]
    safe_print()
    safe_print(f"steps taken          {report['steps']}")
    safe_print(f"final state          {report['final_state']}")
    safe_print(f"how it ended         {report['ended']}")
    safe_print(f"refused inputs       {len(report['refused'])}")
    safe_print(f"faults               {len(report['faults'])}")
    safe_print(f"peak quadriceps force {quad_peak:.0f} N (simulated)")
    safe_print(f"standing             {report.get('controller')}")
    for line in stance_current_lines(report, patient):
        safe_print(line)
    buckled = any(f.get("buckled_l") or f.get("buckled_r") for f in forces)
    flex = max((max(f.get("knee_l_deg", 0), f.get("knee_r_deg", 0)) for f in forces), default=0)
    safe_print(f"knees                {'BUCKLED' if buckled else 'held'} (max flexion {flex:.1f}°)")
    safe_print(
        f"loop lateness        p50 {timing['loop']['lateness_p50_ms']:.3f} ms, "
        f"p99 {timing['loop']['lateness_p99_ms']:.3f} ms"
    )
    safe_print(f"input -> device      {timing['input_to_device_ms']}")
    safe_print(f"wrote {out_dir / 'demo-report.json'} and {out_dir / 'demo-timeline.png'}")
    safe_print(f"session {session} recorded in {db}")
    safe_print(f"  fes sessions --db {db} export {session} --out DIR   (CSV and EDF+)")
    safe_print(f"  fes report {session} --db {db} --out DIR            (HTML report)")
