"""``fes device``: the virtual stimulator as a process of its own.

    fes device --serial pty            serve a pty; prints its path
    fes device --tcp 127.0.0.1:7000    serve a TCP port (host: serial:socket://...)
    fes device --can slcan             serve a pty speaking SLCAN (host: can:slcan:PATH)
    fes device --can virtual:fes0      join a python-can virtual bus (same process only)
    fes device ... --store FILE        keep the non-volatile store (the patient's
                                       safety configuration, the program slots and
                                       the local-mode selection) in FILE across restarts
    fes device ... --walker-script S   the handle units plugged into the device press
                                       these (from the first Arm, or the local-mode
                                       selection, which arms)
    fes device ... --battery-pct P     start with the pack at P % charge
    kill -USR1 <pid>                   press the device's own emergency-stop button
    fes device ... --stop-input PATH   serve the device's wired stop input on this Unix
                                       socket (the console's STOP: hal/stop_input.py)
    fes device --rehastim2 pty         a RehaStim 2 emulator (ScienceMode2) on a pty
    fes device --rehastim2 --tcp 127.0.0.1:7001   ... on a TCP port (host: rehastim2:socket://...)

Prints one line ``READY <address for the host>`` on stdout once serving, so
scripts and tests can start it and connect."""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from types import FrameType

from hal.config_loader import ConfigError, load_model
from hal.os_priority import collect_before_threads, realtime_or_nice
from hal.process_exit import exit_with
from hal.profile import HardwareProfile, default_hardware_profile
from hal.stop_input import DeviceReport, StopInputServer
from hal.streams import FdStream
from hal.transport import FrameTransport, SerialFrameTransport
from hal.walker import load_script
from sim.battery import Pack
from sim.device_runner import DeviceRunner
from sim.nv_store import FileStore, MemoryStore
from sim.plant_feed import PlantForceFeed
from sim.pty_link import open_pty
from sim.slcan_adapter import SlcanAdapterTransport
from sim.tcp_link import TcpServerStream


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="fes device", description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--serial", metavar="pty", choices=["pty"], help="serve the device on a new pseudo-terminal"
    )
    where.add_argument("--tcp", metavar="HOST:PORT", help="serve on a TCP port (port 0: any)")
    where.add_argument(
        "--can",
        metavar="slcan|virtual:CHANNEL",
        help="slcan: emulate an SLCAN adapter on a pty; virtual:CH: python-can",
    )
    parser.add_argument(
        "--rehastim2",
        nargs="?",
        const="pty",
        choices=["pty"],
        help="emulate a HASOMED RehaStim 2 (ScienceMode2) instead: on a pty, or with --tcp",
    )
    parser.add_argument("--profile", help="hardware profile YAML (default: built-in 6-channel)")
    parser.add_argument("--log", help="append the device's own log here as JSON lines")
    parser.add_argument(
        "--store",
        help="non-volatile store file (safety configuration); default: in memory, "
        "forgotten at exit",
    )
    parser.add_argument(
        "--walker-script",
        help="walker_script YAML: the handle units press these (times from the first Arm)",
    )
    parser.add_argument(
        "--plant", action="store_true", help="attach a Giat/Mizrahi muscle to every channel"
    )
    parser.add_argument(
        "--handle-loads",
        action="store_true",
        help="with --plant: the walker's handle units have load cells, which report "
        "the patient's weight on each handle (HandleLoad, every 20 ms)",
    )
    parser.add_argument(
        "--plant-forces-out",
        action="store_true",
        help="with --plant: after READY, print the plant's forces on stdout every 100 ms, "
        "one hal.ipc_messages line each (the console's bench transducers)",
    )
    parser.add_argument(
        "--battery-pct",
        type=float,
        default=100.0,
        help="the pack's charge at start, %% (default 100: a full 500 mAh NiCd pack)",
    )
    parser.add_argument(
        "--faults", help="link_faults YAML: the device's side of the link misbehaves (frames)"
    )
    parser.add_argument(
        "--output-fault",
        action="append",
        default=[],
        metavar="CH:SCALE",
        help="a faulty output stage: channel CH delivers SCALE x its demand (bench/test)",
    )
    parser.add_argument(
        "--daq-out",
        help="write what a bench DAQ on the outputs would record (sampled current, live)",
    )
    parser.add_argument(
        "--stop-input",
        metavar="PATH",
        help="serve the wired stop input (stop category 0, latched; answered with the "
        "device's state once it took effect) on this Unix socket",
    )
    parser.add_argument(
        "--unpaired",
        action="store_true",
        help="leave the factory without a pairing key (a store's key still wins): "
        "a host must pair first (fes pair)",
    )
    parser.add_argument(
        "--pair-button",
        action="store_true",
        help="press the pairing button at start (the device takes a key for 30 s); "
        "SIGUSR2 presses it again",
    )
    parser.add_argument(
        "--accept-untagged",
        action="store_true",
        help="bench only: use bound frames on their CRC alone, without their tag "
        "(the baseline of bench/auth_cost.py)",
    )
    parser.add_argument(
        "--late-fallback-ms",
        type=int,
        default=0,
        help="a faulty device that notices a lost host this much late (bench/test)",
    )
    return parser


def open_device_transport(
    args: argparse.Namespace, session_open: Callable[[], bool] = lambda: False
) -> tuple[FrameTransport, str]:
    """The transport the device serves on and the address a host opens;
    ``session_open`` tells the SLCAN adapter and the TCP listener whether
    the device has an owner session (then neither lets another writer or
    connection cut it off)."""
    if args.serial:
        pty = open_pty()
        return (
            SerialFrameTransport(FdStream(pty.master_fd), description="device-pty"),
            f"serial:{pty.slave_path}",
        )
    if args.tcp:
        host, _, port = args.tcp.rpartition(":")
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise SystemExit("fes device: --tcp serves on loopback only (127.0.0.1)")
        stream = TcpServerStream(host, int(port), session_open=session_open)
        addr, bound = stream.address
        return (
            SerialFrameTransport(stream, description="device-tcp"),
            f"serial:socket://{addr}:{bound}",
        )
    kind, _, channel = args.can.partition(":")
    if kind == "slcan":
        pty = open_pty()
        adapter = SlcanAdapterTransport(FdStream(pty.master_fd), session_open=session_open)
        return adapter, f"can:slcan:{pty.slave_path}"
    if kind == "virtual" and channel:
        # python-can only for a CAN device: 0.1 s of CPU a serial one skips.
        import can

        from hal.can_transport import CanFrameTransport

        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        return CanFrameTransport(bus, description="device-can"), f"can:virtual:{channel}"
    raise SystemExit(f"fes device: --can {args.can!r}: use slcan or virtual:CHANNEL")


# The virtual stimulator stands in for hardware with a CPU of its own: a busy
# laptop must not starve it (its lateness would look like link faults). Below
# the host loop's priority (20), above everything normal.
DEVICE_FIFO_PRIORITY = 15


def device_report(runner: DeviceRunner) -> DeviceReport:
    """The stop input's feedback line: the device's state as its firmware
    holds it (read from another thread; each field is one attribute read)."""
    fw = runner.firmware
    return DeviceReport(
        state=fw.state.name,
        estop_source=fw.estop_source.name,
        max_output_ma=max((ch.output_ma for ch in list(fw.channels.values())), default=0.0),
        device_time_us=runner.now_us(),
    )


def serve_stop_input(path: str, runner: DeviceRunner) -> StopInputServer:
    """The wired stop input of the virtual stimulator: wired to the device's
    stop circuit beside its own button (what ``kill -USR1`` presses), so the
    device reports it as DEVICE_BUTTON; pressed on the device's own thread
    at its next tick."""
    return StopInputServer(path, runner.press_estop_button, lambda: device_report(runner))


def run(args: argparse.Namespace) -> int:
    try:
        profile = (
            load_model(HardwareProfile, args.profile)
            if args.profile
            else default_hardware_profile()
        )
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    try:
        script = load_script(args.walker_script) if args.walker_script else None
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    if not 0.0 <= args.battery_pct <= 100.0:
        print(f"fes device: --battery-pct {args.battery_pct:g}: allowed 0–100 %", file=sys.stderr)
        return 2
    if args.plant_forces_out and not args.plant:
        print("fes device: --plant-forces-out needs --plant (no plant, no forces)", file=sys.stderr)
        return 2
    if args.handle_loads and not args.plant:
        print("fes device: --handle-loads needs --plant (a patient to stand on)", file=sys.stderr)
        return 2
    faults = None
    if args.faults:
        from sim.fault_proxy import FaultyTransport, load_faults

        try:
            faults = load_faults(args.faults)
        except ConfigError as exc:
            print(exc, file=sys.stderr)
            return 2
    runners: list[DeviceRunner] = []
    transport, address = open_device_transport(
        args, lambda: bool(runners) and runners[0].firmware.session is not None
    )
    if faults is not None:
        transport = FaultyTransport(transport, faults)
    plants = None
    if args.plant:
        from sim.plant.giat import GiatMizrahiPlant
        from sim.plant_bank import PlantBank

        plants = PlantBank({c: GiatMizrahiPlant() for c in range(1, profile.channel_count + 1)})
    store = FileStore(args.store) if args.store else MemoryStore()
    runner = DeviceRunner(
        transport, profile, plants=plants, store=store, battery=Pack(soc=args.battery_pct / 100)
    )
    runners.append(runner)
    if args.handle_loads:
        from sim.handle_cells import HandleLoadCells

        runner.handle_cells = HandleLoadCells()
    try:
        for spec in args.output_fault:
            channel, _, scale = spec.partition(":")
            runner.faults.output_scale[int(channel)] = float(scale)
    except ValueError:
        print(
            f"fes device: --output-fault {spec!r}: use CHANNEL:SCALE, e.g. 2:0.5", file=sys.stderr
        )
        return 2
    runner.faults.link_loss_delay_ms = max(0, args.late_fallback_ms)
    if args.unpaired:
        runner.context.factory_key = None
    runner.context.accept_untagged = args.accept_untagged
    if args.pair_button:
        runner.press_pairing_button()
    if args.daq_out:
        from sim.daq_tap import DaqSettings, DaqTap

        channels = list(range(1, profile.channel_count + 1))
        try:
            runner.daq = DaqTap(Path(args.daq_out), channels, DaqSettings())
        except OSError as exc:
            print(f"fes device: --daq-out {args.daq_out}: {exc.strerror}", file=sys.stderr)
            return 2
    log_file = runner.log_to(args.log) if args.log else None
    if script is not None:
        runner.play_walker_script(script)
    done = threading.Event()
    ended_by: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        ended_by.append(signum)
        done.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGUSR1, lambda signum, frame: runner.press_estop_button())
    signal.signal(signal.SIGUSR2, lambda signum, frame: runner.press_pairing_button())
    # Real-time priority from here, for the device's thread (which inherits
    # it), not for the start-up: building the muscles and the knee (numba's
    # cached kernels loaded, 1-2 CPU-s) at SCHED_FIFO takes a core from every
    # normal process for that long: a console's start could stall another
    # session's host (a test's, beside it) past its 3 x 100 ms for an ack.
    realtime_or_nice(DEVICE_FIFO_PRIORITY, -5)
    # The device's thread must never wait for a walk of the whole heap
    # (hal.os_priority): a silent device is a lost link to its host.
    collect_before_threads()
    runner.start()
    try:
        stop_input = serve_stop_input(args.stop_input, runner) if args.stop_input else None
    except OSError as exc:
        runner.close()
        print(f"fes device: --stop-input {args.stop_input}: {exc.strerror}", file=sys.stderr)
        return 2
    print(f"READY {address}", flush=True)
    feed = PlantForceFeed(sys.stdout) if args.plant_forces_out else None
    if feed is not None:  # after READY: the reader takes that line first
        runner.plant_force_listeners.append(feed.put)
    done.wait()
    if stop_input is not None:
        stop_input.close()
    runner.close()
    if feed is not None:
        feed.close()
    if runner.daq is not None:
        runner.daq.close()
    if log_file is not None:
        log_file.close()
    with contextlib.suppress(OSError):  # a closed pipe must not end it otherwise
        print(f"device counters: {runner.counters}", file=sys.stderr, flush=True)
    # The shell's convention, as the README says: 130 Ctrl-C, 143 SIGTERM.
    return 128 + ended_by[0] if ended_by else 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.rehastim2:
        if args.serial or args.can:
            parser.error("--rehastim2 serves a pty, or a TCP port with --tcp")
        if args.stop_input:
            parser.error("--stop-input: the RehaStim 2 emulator has no stop input")
        from sim.rehastim2_main import serve

        return serve(args.tcp, args.log)
    if not (args.serial or args.tcp or args.can):
        parser.error("one of --serial, --tcp, --can or --rehastim2 is required")
    return run(args)


if __name__ == "__main__":
    exit_with(main())
