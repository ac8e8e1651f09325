"""The ``fes`` command."""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import entry_points
from pathlib import Path

from hal.config_loader import ConfigError
from hal.errors import LinkError
from stimulator import config_check, demo

PLUGIN_GROUP = "fes.cli_commands"


def _plugins() -> dict[str, object]:
    return {ep.name: ep for ep in entry_points(group=PLUGIN_GROUP)}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fes", description="FES stimulator host")
    sub = parser.add_subparsers(dest="command", required=True)

    config = sub.add_parser("config", help="configuration files")
    config_sub = config.add_subparsers(dest="config_command", required=True)
    check = config_sub.add_parser("check", help="validate YAML files")
    check.add_argument("files", nargs="+")

    d = sub.add_parser("demo", help="short session on the simulated stimulator")
    d.add_argument(
        "--link",
        default="sim:serial",
        help="device address (default sim:serial: embedded virtual device)",
    )
    d.add_argument("--hardware", type=Path, default=demo.DEFAULT_HARDWARE)
    d.add_argument("--patient", type=Path, default=demo.DEFAULT_PATIENT)
    d.add_argument("--stance-s", type=float, default=2.0)

    # Commands that live in lower layers (the virtual device lives in sim/) are
    # found through entry points so this package never imports them directly.
    for name in _plugins():
        sub.add_parser(name, help=f"see 'fes {name} --help'", add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    plugins = _plugins()
    if argv and argv[0] in plugins:
        plugin_main = plugins[argv[0]].load()  # type: ignore[attr-defined]
        return int(plugin_main(argv[1:]))
    args = build_parser().parse_args(argv)
    try:
        if args.command == "config":
            return config_check.run(args.files)
        if args.command == "demo":
            return demo.run(args.link, args.hardware, args.patient, args.stance_s)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    except LinkError as exc:
        print(f"fes: link error: {exc}", file=sys.stderr)
        return 3
    return 2


if __name__ == "__main__":
    sys.exit(main())
