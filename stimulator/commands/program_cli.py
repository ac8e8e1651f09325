"""``fes program``: training programmes stored on the stimulator (local mode).

    fes program upload PROGRAM.yaml --patient P.yaml --slot N --link ADDR
    fes program list --link ADDR
    fes program select N --local --link ADDR     run slot N on the device
    fes program select --remote --link ADDR      give the outputs back to the host
    fes program monitor --link ADDR              watch the device (local mode: all a
                                                 host may do, besides an e-stop)
    fes program dose PROGRAM.yaml --patient P.yaml

``upload`` compiles the programme with the patient's channel plan into a
device program image, checks it against the patient's safety configuration
(which it stores first if the device holds another one), and stores it in
the slot. Every command that reads a programme file refuses one whose
stand-up or exercise ramps are faster than its own limits allow
(``control.program.ramp_problems``). The CRC ``upload`` prints and ``list``
shows is the image's own CRC-32C, over its body (``ProgramImage.crc``,
``hal.program_image.listed_crc``): two images that differ in a byte (any
burst of up to 32 bits) always show different CRCs, so it tells which
programme a slot holds.
Exit codes, those of every fes command (``stimulator/exit_codes.py``, the
README): 0 done; 2 bad input (a file, a field, a value, an argument); 3 a
bad or unreachable address, or a device that does not answer; 4 the device
refused (the reason is printed); 6 this host is not paired with it. One
line on stderr, never a traceback."""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from collections.abc import Callable
from datetime import UTC, datetime
from enum import IntEnum
from pathlib import Path

from control.channel_plan import device_safety_config
from control.program import ramp_problems
from control.training import TrainingProgram, load_training_program
from hal.catalog import Decoded
from hal.config_loader import ConfigError, load_model
from hal.enums import member_or_none
from hal.errors import (
    AddressError,
    CommandRejected,
    CommandTimeout,
    DeviceLost,
    LinkOpenError,
    NotPaired,
)
from hal.process_exit import exit_with
from hal.profile import HardwareProfile
from hal.program_image import SLOT_COUNT, problems
from hal.protocol import (
    BatteryLevel,
    Control,
    DeviceState,
    Handle,
    Mode,
    NackCode,
    NackField,
    Phase,
    ProgramActivity,
)
from hal.walker_core import ProgramKind
from stimulator import exit_codes
from stimulator.clients.client import StimulatorClient
from stimulator.prescription.limits import ConfigRefused, LimitError
from stimulator.prescription.patient import PatientProfile, channel_plans
from stimulator.prescription.programs import compile_image, session_dose
from stimulator.runtime.demo import DEFAULT_HARDWARE

EXIT_BAD_INPUT = exit_codes.CONFIG
EXIT_BAD_ADDRESS = exit_codes.LINK
# A silent device is a link failure, as for every command (it exited 4, which
# every other command uses for a refusal).
EXIT_NO_ANSWER = exit_codes.LINK
EXIT_REFUSED = exit_codes.DEVICE_REFUSED


class _Fail(Exception):
    def __init__(self, code: int, text: str) -> None:
        super().__init__(text)
        self.code = code


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        # argparse's own usage errors are bad input too: one line, exit 2.
        raise _Fail(EXIT_BAD_INPUT, f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="fes program",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="action", required=True, parser_class=_Parser)
    up = sub.add_parser("upload", help="compile and store a programme in a slot")
    up.add_argument("program", type=Path)
    up.add_argument("--patient", type=Path, required=True)
    up.add_argument("--slot", type=int, required=True, help=f"1–{SLOT_COUNT}")
    up.add_argument("--link", required=True, help="device address, e.g. serial:/dev/ttyUSB0")
    up.add_argument("--hardware", type=Path, default=DEFAULT_HARDWARE)
    ls = sub.add_parser("list", help="the device's program slots")
    ls.add_argument("--link", required=True)
    ls.add_argument("--hardware", type=Path, default=DEFAULT_HARDWARE)
    sel = sub.add_parser("select", help="run a slot on the device, or go back to remote")
    sel.add_argument("slot", type=int, nargs="?")
    mode = sel.add_mutually_exclusive_group(required=True)
    mode.add_argument("--local", action="store_true", help="the device runs the slot itself")
    mode.add_argument("--remote", action="store_true", help="the host drives the outputs")
    sel.add_argument("--link", required=True)
    sel.add_argument("--hardware", type=Path, default=DEFAULT_HARDWARE)
    mon = sub.add_parser("monitor", help="print what the device does, as it does it")
    mon.add_argument("--link", required=True)
    mon.add_argument("--hardware", type=Path, default=DEFAULT_HARDWARE)
    mon.add_argument("--for-s", type=float, default=0.0, help="stop after this long (0: never)")
    dose = sub.add_parser("dose", help="what one session of a programme delivers")
    dose.add_argument("program", type=Path)
    dose.add_argument("--patient", type=Path, required=True)
    dose.add_argument("--hardware", type=Path, default=DEFAULT_HARDWARE)
    return parser


def _load(
    args: argparse.Namespace,
) -> tuple[HardwareProfile, PatientProfile | None, TrainingProgram | None]:
    hardware = load_model(HardwareProfile, args.hardware)
    patient = program = None
    if getattr(args, "patient", None) is not None:
        patient = load_model(PatientProfile, args.patient)
        patient.check_against(hardware, str(args.patient))
    if getattr(args, "program", None) is not None:
        program = load_training_program(args.program)
        too_fast = ramp_problems(program)
        if too_fast:
            raise ConfigError(str(args.program), too_fast)
    return hardware, patient, program


def _open(link: str, hardware: HardwareProfile) -> StimulatorClient:
    return StimulatorClient.open(link, hardware)


REFUSALS: dict[tuple[NackCode, NackField], str] = {
    (NackCode.PHASE_RULE, NackField.PHASE): "the patient is not seated: sit down first",
    (NackCode.PHASE_RULE, NackField.CURRENT): "a channel is still on: stop the exercise first",
    (NackCode.ESTOP_LATCHED, NackField.MODE): "the emergency stop is latched: reset it first",
    (NackCode.BAD_STATE, NackField.MODE): "the device is sitting the patient down by itself",
    (NackCode.STORE_ERROR, NackField.SLOT): "that slot is empty",
    (NackCode.NOT_CONFIGURED, NackField.STORE): "no valid safety configuration on the device",
    (NackCode.BAD_STATE, NackField.REGION): "the device is armed: disarm it first",
    (NackCode.LOCAL_MODE, NackField.MESSAGE): "the device is in local mode: "
    "'fes program select --remote' first",
}


def _refusal(exc: CommandRejected) -> str:
    known = REFUSALS.get((exc.code, exc.field))
    where = f" (channel {exc.channel})" if exc.channel else ""
    detail = f"{exc.code.name}, {exc.field.name.lower()}{where}"
    return f"{known} [{detail}]" if known else f"the device refused {exc.command}: {detail}"


def upload(args: argparse.Namespace) -> int:
    if not 1 <= args.slot <= SLOT_COUNT:
        raise _Fail(
            EXIT_BAD_INPUT, f"fes program upload: --slot {args.slot}: allowed 1–{SLOT_COUNT}"
        )
    hardware, patient, program = _load(args)
    assert patient is not None and program is not None
    plans = channel_plans(patient)
    config = device_safety_config(plans, program, hardware)
    image = compile_image(program, plans, hardware)
    found = problems(image, config, hardware.channel_count)
    if found:
        raise _Fail(
            EXIT_BAD_INPUT,
            f"{args.program}: does not fit patient {patient.patient_id}: "
            + "; ".join(str(p) for p in found),
        )
    with _open(args.link, hardware) as stim:
        report = stim.safety_report
        if report is None or report.config_crc != config.crc():
            stim.write_safety_config(config)
            print(
                f"stored the safety configuration of patient {patient.patient_id} "
                f"(CRC 0x{config.crc():08x})"
            )
        stim.upload_program(args.slot, image)
    # The image's own CRC (over its body), as ``list`` shows it.
    print(
        f"slot {args.slot}: {image.core.name} ({image.core.kind.label}), "
        f"{len(image.to_bytes())} bytes, CRC 0x{image.crc():08x}, stored"
    )
    return 0


def list_slots(args: argparse.Namespace) -> int:
    hardware, _, _ = _load(args)
    with _open(args.link, hardware) as stim:
        slots = stim.list_slots()
    print(
        f"{'slot':>4}  {'state':<19} {'kind':<5} {'name':<16} {'ver':>3} {'CRC':<10} "
        f"{'size':>5}  created (UTC)"
    )
    for s in slots:
        known = member_or_none(ProgramKind, s.kind)
        kind = known.label if known is not None else "-"
        created = (
            datetime.fromtimestamp(s.created_s, UTC).strftime("%Y-%m-%d %H:%M")
            if s.created_s
            else "-"
        )
        crc = f"0x{s.image_crc:08x}" if s.size_bytes else "-"
        print(
            f"{s.slot:>4}  {s.state.name.lower():<19} {kind:<5} {s.name or '-':<16} "
            f"{s.version or '-':>3} {crc:<10} {s.size_bytes:>5}  {created}"
        )
    return 0


def select(args: argparse.Namespace) -> int:
    if args.local and args.slot is None:
        raise _Fail(EXIT_BAD_INPUT, "fes program select: --local needs a slot number")
    if args.local and not 1 <= args.slot <= SLOT_COUNT:
        raise _Fail(EXIT_BAD_INPUT, f"fes program select: slot {args.slot}: allowed 1–{SLOT_COUNT}")
    hardware, _, _ = _load(args)
    with _open(args.link, hardware) as stim:
        stim.select_program(args.slot or 0, local=bool(args.local))
    if args.local:
        print(f"slot {args.slot} selected: the device runs it (local mode); press run to start")
    else:
        print("remote mode: the host drives the outputs")
    return 0


def monitor(args: argparse.Namespace) -> int:
    """One line per change of what the device reports: its state and phase,
    the programme's progress, walker inputs, battery level. Ctrl-C ends it;
    in local mode leaving (or dying) changes nothing on the device."""
    hardware, _, _ = _load(args)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    seen: dict[str, tuple[int, ...]] = {}
    watched = {
        "DeviceStatus": ("state", "phase", "error_flags"),
        "ProgramStatus": ("mode", "slot", "activity", "steps", "count_done"),
        "BatteryStatus": ("level",),
    }

    def show(msg: Decoded, host_rx_ns: int) -> None:
        s = msg.signals
        if msg.name == "WalkerInput":
            if s["pressed"]:
                handle = Handle(int(s["handle"])).name.lower()
                control = Control(int(s["control"])).name.lower()
                print(f"walker {handle} {control}", flush=True)
            return
        fields = watched.get(msg.name)
        if fields is None:
            return
        key = tuple(int(s[f]) for f in fields)
        if seen.get(msg.name) == key:
            return
        seen[msg.name] = key
        print(
            f"{msg.name}: " + ", ".join(_describe(msg.name, f, int(s[f])) for f in fields),
            flush=True,
        )

    with _open(args.link, hardware) as stim:
        stim.link.subscribe(show)
        print(f"monitoring {args.link}", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            stop.wait(args.for_s if args.for_s > 0 else None)
    return 0


def _describe(message: str, field: str, value: int) -> str:
    names: dict[str, type[IntEnum]] = {
        "state": DeviceState,
        "phase": Phase,
        "mode": Mode,
        "activity": ProgramActivity,
        "level": BatteryLevel,
    }
    enum = names.get(field)
    member = member_or_none(enum, value) if enum is not None else None
    if member is not None:
        return f"{field} {member.name}"
    if field == "error_flags":
        return f"flags 0x{value:03x}"
    return f"{field} {value}"


def dose(args: argparse.Namespace) -> int:
    hardware, patient, program = _load(args)
    assert patient is not None and program is not None
    found = session_dose(compile_image(program, channel_plans(patient), hardware, created_s=0))
    print(
        f"{found.name} ({found.kind.label}): one session {found.duration_s / 60:.1f} min, "
        f"{found.total_mc:.0f} mC in all"
    )
    for channel, charge in sorted(found.charge_mc.items()):
        if charge > 0:
            print(f"  channel {channel}: {charge:.1f} mC")
    return 0


ACTIONS: dict[str, Callable[[argparse.Namespace], int]] = {
    "upload": upload,
    "list": list_slots,
    "select": select,
    "monitor": monitor,
    "dose": dose,
}


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return ACTIONS[args.action](args)
    except _Fail as exc:
        print(exc, file=sys.stderr)
        return exc.code
    except (ConfigError, ConfigRefused, LimitError) as exc:
        print(str(exc).replace("\n", " "), file=sys.stderr)
        return EXIT_BAD_INPUT
    except NotPaired as exc:
        print(f"fes program: {exc}", file=sys.stderr)
        return exit_codes.NOT_PAIRED
    except (AddressError, LinkOpenError) as exc:
        print(f"fes program: {exc}", file=sys.stderr)
        return EXIT_BAD_ADDRESS
    except (DeviceLost, CommandTimeout) as exc:
        print(f"fes program: the device did not answer: {exc}", file=sys.stderr)
        return EXIT_NO_ANSWER
    except CommandRejected as exc:
        print(f"fes program: {_refusal(exc)}", file=sys.stderr)
        return EXIT_REFUSED


if __name__ == "__main__":
    exit_with(main())
