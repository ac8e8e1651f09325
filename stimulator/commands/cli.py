"""The ``fes`` command.

Every subcommand ends on Ctrl-C or SIGTERM without a traceback: the ones
that stimulate (``demo``, ``bench``, ``console``, ``limits-demo``) sit a
standing patient down first and say so; the others stop and say they were
interrupted. Exit codes: stimulator/exit_codes.py."""

from __future__ import annotations

import argparse
import os
import signal
import sqlite3
import sys
from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from hal.errors import LinkError, NotPaired
from hal.process_exit import exit_with
from stimulator import exit_codes
from stimulator.commands.entry import interrupt_in
from stimulator.defaults import DEFAULT_HARDWARE, DEFAULT_PATIENT, DEFAULT_PROGRAM, DEFAULT_SCRIPT
from stimulator.safe_output import safe_print, settle_output
from stimulator.store.cli_options import add_store_option, store_failure
from stimulator.store.errors import StoreError
from stimulator.store.url import resolve as resolve_store

# Each subcommand imports what it runs when it runs (numpy, scipy, pydantic,
# the host loop): ``fes --help`` and a mistyped option answer at once.
if TYPE_CHECKING:
    from control.program import WalkingProgram
    from hal.profile import HardwareProfile
    from hal.walker import WalkerScript
    from stimulator.prescription.patient import PatientProfile

PLUGIN_GROUP = "fes.cli_commands"


def _plugins() -> dict[str, object]:
    return {ep.name: ep for ep in entry_points(group=PLUGIN_GROUP)}


def _session_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--hardware",
        type=Path,
        default=DEFAULT_HARDWARE,
        help="hardware profile YAML (default: the 6-channel stimulator)",
    )
    p.add_argument(
        "--patient",
        type=Path,
        default=DEFAULT_PATIENT,
        help="patient profile YAML (default: the demo patient)",
    )
    p.add_argument(
        "--program",
        type=Path,
        default=DEFAULT_PROGRAM,
        help="walking program YAML (default: standard-walk)",
    )


def _load_session(
    args: argparse.Namespace,
) -> tuple[HardwareProfile, PatientProfile, WalkingProgram, WalkerScript]:
    from control.program import WalkingProgram
    from hal.config_loader import load_model
    from hal.profile import HardwareProfile
    from hal.walker import WalkerScript
    from stimulator.prescription.patient import load_patient

    hardware = load_model(HardwareProfile, args.hardware)
    patient = load_patient(args.patient)
    patient.check_against(hardware, str(args.patient))
    program = load_model(WalkingProgram, args.program)
    script = load_model(WalkerScript, args.script)
    return hardware, patient, program, script


def _evaluate_main(argv: list[str]) -> int:
    from stimulator.evaluate.evaluation import main as evaluate_main

    return evaluate_main(argv)


def _calibrate_main(argv: list[str]) -> int:
    from stimulator.evaluate.calibrate import main as calibrate_main

    return calibrate_main(argv)


def _capture_lsl_main(argv: list[str]) -> int:
    from stimulator.benches.capture_publisher import main as capture_main

    return capture_main(argv)


def _console_main(argv: list[str]) -> int:
    from stimulator.console.main import main as console_main  # starlette only when asked

    return console_main(argv)


def _sessions_main(argv: list[str]) -> int:
    from stimulator.record.sessions import main as sessions_main

    return sessions_main(argv)


def _report_main(argv: list[str]) -> int:
    from stimulator.record.report import main as report_main

    return report_main(argv)


def _program_main(argv: list[str]) -> int:
    from stimulator.commands.program_cli import main as program_main

    return program_main(argv)


def _progress_main(argv: list[str]) -> int:
    from stimulator.commands.progress_cli import main as progress_main

    return progress_main(argv)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fes", description="FES stimulator host")
    sub = parser.add_subparsers(dest="command", required=True)

    config = sub.add_parser("config", help="configuration files")
    config_sub = config.add_subparsers(
        dest="config_command", required=True, metavar="check", help="validate YAML files"
    )
    check = config_sub.add_parser("check", help="validate YAML files")
    check.add_argument("files", nargs="+", help="YAML files of any kind (by their kind key)")

    d = sub.add_parser(
        "demo",
        help="scripted walker session on the embedded virtual stimulator",
        description="A scripted walker session on the embedded virtual stimulator (muscles on "
        "every channel): stand up, six steps, 40 s on the standing controller with a margin step, "
        "sit down. Ctrl-C ends it safely: a standing patient is sat down first.",
    )
    _session_args(d)
    d.add_argument(
        "--script",
        type=Path,
        default=DEFAULT_SCRIPT,
        help="walker_script YAML: what the walker's handles press, and when "
        "(default: walk-then-stand)",
    )
    d.add_argument(
        "--out",
        type=Path,
        help="folder for the report, the PNG timeline and the session record "
        "(default: the data folder's demo/, the record in the data folder's sessions)",
    )
    d.add_argument(
        "--db", type=Path, help="session record (default: DIR/fes-sessions.sqlite with --out)"
    )
    d.add_argument("--lsl", action="store_true", help="publish the session on LSL as it runs")
    add_store_option(d)

    b = sub.add_parser(
        "bench", help="walking loop vs a device process; --link: any stimulator in the loop"
    )
    b.add_argument("script", type=Path, help="walker_script YAML")
    b.add_argument("--report", type=Path, required=True, help="REPORT.json to write")
    b.add_argument("--can", action="store_true", help="SLCAN over a pty instead of serial")
    b.add_argument("--png", action="store_true", help="also write the PNG timeline")
    b.add_argument("--faults", type=Path, help="link_faults YAML: a misbehaving link")
    b.add_argument(
        "--link",
        help="hardware in the loop: drive this stimulator (any address) instead of starting one",
    )
    b.add_argument(
        "--pulses",
        default="pulsesync",
        help="with --link: where the bench muscles learn the delivered pulses: pulsesync "
        "(the device's reports), lsl:STREAM, capture:PATH (a sampled current signal)",
    )
    b.add_argument("--cut-at", type=float, help="with --link: stall the host at this time (s)")
    b.add_argument("--cut-for", type=float, default=3.0, help="... for this long (s)")
    b.add_argument("--estop-at", type=float, help="with --link: e-stop at this time (s)")
    b.add_argument(
        "--insoles",
        action="store_true",
        help="with --link: the rig's patient wears a pressure insole per foot (on LSL)",
    )
    _session_args(b)

    lim = sub.add_parser("limits-demo", help="link, three layers of limits and the e-stop")
    lim.add_argument(
        "--link",
        default="sim:serial",
        help="device address (default sim:serial: embedded virtual device)",
    )
    lim.add_argument(
        "--hardware", type=Path, default=DEFAULT_HARDWARE, help="hardware profile YAML"
    )
    lim.add_argument("--patient", type=Path, default=DEFAULT_PATIENT, help="patient profile YAML")
    lim.add_argument("--stance-s", type=float, default=2.0, help="how long to stand (s)")

    sub.add_parser("console", help="host loop + clinician web console", add_help=False)
    sub.add_parser("sessions", help="recorded sessions: list|show|export", add_help=False)
    sub.add_parser("report", help="a session's PNG/HTML report", add_help=False)
    sub.add_parser(
        "program", help="programmes on the stimulator: upload|list|select|dose", add_help=False
    )
    sub.add_parser("evaluate", help="standing task with each intensity strategy", add_help=False)
    sub.add_parser(
        "calibrate",
        help="recruitment ramp / fatigue test -> beside the patient profile",
        add_help=False,
    )
    sub.add_parser(
        "capture-lsl", help="a current capture's pulses as an LSL marker stream", add_help=False
    )
    sub.add_parser("progress", help="training progress across sessions and weeks", add_help=False)
    sub.add_parser(
        "pair", help="pair this host with a stimulator (its button pressed)", add_help=False
    )

    # Commands that live in lower layers (the virtual device lives in sim/) are
    # found through entry points so this package never imports them directly.
    for name in _plugins():
        sub.add_parser(name, help=f"see 'fes {name} --help'", add_help=False)
    return parser


class _Terminated(BaseException):
    """SIGTERM, raised like Ctrl-C's KeyboardInterrupt in commands that do not
    stimulate (those handle both signals themselves)."""


def _interruptible(name: str, run: Callable[[], int]) -> int:
    def on_term(_signum: int, _frame: FrameType | None) -> None:
        raise _Terminated

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        try:
            return run()
        except RuntimeError as exc:
            # A signal's exception raised while a class was being built (a
            # command's modules load lazily) comes out wrapped in one
            # (entry.interrupt_in): the signal, not a traceback.
            for kind in (KeyboardInterrupt, _Terminated):
                if interrupt_in(exc, (kind,)):
                    raise kind from exc
            raise
    except KeyboardInterrupt:
        safe_print(f"fes {name}: interrupted (Ctrl-C)", file=sys.stderr)
        return exit_codes.INTERRUPTED
    except _Terminated:
        safe_print(f"fes {name}: terminated (SIGTERM)", file=sys.stderr)
        return exit_codes.TERMINATED
    except BrokenPipeError:
        # The reader went away (``fes progress ... | head``): no traceback, and
        # none at exit either when Python flushes the dead stdout.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return exit_codes.FAILED
    except NotPaired as exc:
        # One line and its own exit code, whichever command opened the link.
        safe_print(f"fes {name}: {exc}", file=sys.stderr)
        return exit_codes.NOT_PAIRED
    except OSError as exc:
        # An output path the command could not use (unwritable, a file
        # where a folder must be, a bad FES_DATA_DIR): one line, no
        # traceback; the stimulating commands have seated the patient by
        # the time they write (issue 29).
        where = exc.filename if exc.filename is not None else "a file"
        safe_print(f"fes {name}: cannot use {where}: {exc.strerror or exc}", file=sys.stderr)
        return exit_codes.OUTPUT
    except StoreError as exc:
        return store_failure(f"fes {name}", exc)
    except sqlite3.Error as exc:
        # The session record (``--db``, the data folder's): SQLite names no path.
        safe_print(f"fes {name}: the session record: {exc} (check --db)", file=sys.stderr)
        return exit_codes.OUTPUT
    finally:
        signal.signal(signal.SIGTERM, previous)
        # A reader gone by now (``fes demo | tee`` and a Ctrl-C): the exit
        # flush must not turn the command's exit code into 120.
        settle_output()


def _pair_main(argv: list[str]) -> int:
    from stimulator.commands import pair_cli

    return pair_cli.main(argv)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    name = argv[0] if argv else "fes"
    return _interruptible(name, lambda: _dispatch(argv))


def _dispatch(argv: list[str]) -> int:
    plugins = _plugins()
    own = {
        "evaluate": _evaluate_main,
        "calibrate": _calibrate_main,
        "console": _console_main,
        "sessions": _sessions_main,
        "report": _report_main,
        "capture-lsl": _capture_lsl_main,
        "program": _program_main,
        "progress": _progress_main,
        "pair": _pair_main,
    }
    if argv and argv[0] in own:
        return own[argv[0]](argv[1:])
    if argv and argv[0] in plugins:
        plugin_main = plugins[argv[0]].load()  # type: ignore[attr-defined]
        return int(plugin_main(argv[1:]))
    args = build_parser().parse_args(argv)
    from hal.config_loader import ConfigError

    try:
        if args.command == "config":
            from stimulator.commands import config_check

            return config_check.run(args.files)
        if args.command == "limits-demo":
            from stimulator.runtime import demo

            return demo.run(args.link, args.hardware, args.patient, args.stance_s)
        if args.command == "demo":
            from stimulator.runtime import walk_demo

            store = resolve_store(args.store, walk_demo.output_places(args.out, args.db)[1])
            hardware, patient, program, script = _load_session(args)
            return walk_demo.run(
                args.script,
                script,
                args.out,
                hardware,
                patient,
                program,
                args.lsl,
                args.db,
                args.hardware,
                store,
            )
        if args.command == "bench" and args.link:
            from stimulator.benches import hil_bench

            hardware, patient, program, script = _load_session(args)
            return hil_bench.run(
                script,
                args.report,
                args.link,
                args.pulses,
                (args.hardware, args.patient, args.program),
                hardware,
                patient,
                program,
                args.png,
                (args.cut_at, args.cut_for) if args.cut_at is not None else None,
                args.estop_at,
                args.insoles,
            )
        if args.command == "bench":
            # The hardware-in-the-loop options mean nothing to the loop
            # against a device process: said, not silently ignored.
            only_hil = [
                flag
                for flag, given in (
                    ("--insoles", args.insoles),
                    ("--cut-at", args.cut_at is not None),
                    ("--estop-at", args.estop_at is not None),
                )
                if given
            ]
            if only_hil:
                safe_print(f"fes bench: {', '.join(only_hil)} needs --link", file=sys.stderr)
                return exit_codes.CONFIG
            from stimulator.benches import bench
            from stimulator.runtime.session_end import EndRequest, end_on_signals

            hardware, patient, program, script = _load_session(args)
            end = EndRequest(say=lambda text: safe_print(f"fes bench: {text}"))
            with end_on_signals(end):
                code = bench.run(
                    args.script,
                    script,
                    args.report,
                    args.can,
                    hardware,
                    patient,
                    program,
                    args.png,
                    args.faults,
                    end,
                )
            return end.exit_code if end.why else code
    except ConfigError as exc:
        return exit_codes.config_failure(exc)
    except NotPaired:
        raise  # one line and its own exit code (_interruptible)
    except LinkError as exc:
        print(f"fes: link error: {exc}", file=sys.stderr)
        return exit_codes.LINK
    return exit_codes.CONFIG


if __name__ == "__main__":
    # Run as a module (the tests' way in, and a bench engineer's): the
    # guards' warnings as the ``fes`` entry point prints them, one line each
    # without a traceback (a piped demo under load printed one, stop 36).
    from stimulator.safe_output import log_to_terminal

    log_to_terminal()
    exit_with(main())
