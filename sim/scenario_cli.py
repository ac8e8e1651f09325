"""fes simulate SCENARIO.yaml --out RESULT.json [--out RESULT.csv] [--plot]

Runs a scenario on a muscle plant in batch and writes its time series as
JSON or CSV (the format named by each --out's extension); --plot also draws
the curves into a PNG beside the first output."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from hal.config_loader import ConfigError
from hal.process_exit import exit_with
from sim.scenario import load_scenario, run


def write_json(result: dict[str, Any], path: Path) -> None:
    doc = dict(result)
    emg = {
        name: {k: v for k, v in e.items() if not k.startswith("_")}
        for name, e in result.get("emg", {}).items()
    }
    if emg:
        doc["emg"] = emg
    path.write_text(json.dumps(doc, separators=(",", ":")))


def write_csv(result: dict[str, Any], path: Path) -> None:
    columns: list[tuple[str, list[Any]]] = [("t_s", result["t_s"])]
    for name, muscle in result["muscles"].items():
        for key, values in muscle.items():
            if isinstance(values, list) and len(values) == len(result["t_s"]):
                columns.append((f"{name}.{key}", values))
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow([c[0] for c in columns])
        writer.writerows(zip(*(c[1] for c in columns), strict=True))


def write_emg_npz(result: dict[str, Any], path: Path) -> list[Path]:
    written = []
    for name, emg in result.get("emg", {}).items():
        record = emg.get("_record")
        if record is None:
            continue
        target = path.with_name(f"{path.stem}.{name}.emg.npz")
        np.savez_compressed(
            target,
            t0_s=record.t0_s,
            sample_rate_hz=record.sample_rate_hz,
            raw_mv=record.raw_mv,
            suppressed_mv=record.suppressed_mv,
            truth_t_s=record.truth.t_s,
            truth_ptp_mv=record.truth.ptp_mv,
        )
        written.append(target)
    return written


FORMATS = {".json": "JSON", ".csv": "CSV"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="fes simulate",
        description=__doc__.split("\n\n")[1].replace("\n", " "),
        usage="fes simulate SCENARIO.yaml --out RESULT.json [--out RESULT.csv] [--plot]",
    )
    parser.add_argument("scenario", type=Path, help="scenario YAML (docs/scenarios.md)")
    parser.add_argument(
        "--out",
        type=Path,
        action="append",
        required=True,
        help="RESULT.json or RESULT.csv, by the extension (repeatable)",
    )
    parser.add_argument("--plot", action="store_true", help="also write RESULT.png")
    args = parser.parse_args(argv)
    wrong = [out for out in args.out if out.suffix.lower() not in FORMATS]
    if wrong:
        print(
            f"fes simulate: --out {wrong[0]}: unknown format {wrong[0].suffix or '(none)'!r}; "
            f"write {' or '.join(FORMATS.values())} as RESULT{' or RESULT'.join(FORMATS)}",
            file=sys.stderr,
        )
        return 2
    try:
        scenario = load_scenario(args.scenario)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    result = run(scenario, str(args.scenario))
    for out in args.out:
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.suffix.lower() == ".csv":
            write_csv(result, out)
        else:  # .json, checked above
            write_json(result, out)
        print(f"wrote {out}")
        for extra in write_emg_npz(result, out):
            print(f"wrote {extra}")
    if args.plot:
        from sim.plots import plot_result

        png = args.out[0].with_suffix(".png")
        plot_result(result, png, title=args.scenario.stem)
        print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    exit_with(main())
