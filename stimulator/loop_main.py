"""The host loop as a process of its own (the blueprint's real-time rule:
no CPU-bound thread beside it). Talks JSON lines on stdio (control.ipc)."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path
from typing import Any

from control.emg_gating import GatingSettings
from control.emg_monitor import EmgMonitor
from control.ipc import StdioIpc
from control.loop import ChannelPlan, HostLoop, try_realtime
from control.program import WalkingProgram
from hal.catalog import CONFIGS_DIR
from hal.config_loader import ConfigError, load_model
from hal.errors import LinkError
from hal.profile import HardwareProfile
from hal.protocol import EStopSource
from hal.walker import RawInput
from stimulator.client import StimulatorClient
from stimulator.patient import PatientProfile, channel_plans


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m stimulator.loop_main", description=__doc__)
    parser.add_argument("--link", required=True)
    parser.add_argument(
        "--hardware", type=Path, default=CONFIGS_DIR / "hardware" / "mizrahi-6ch.yaml"
    )
    parser.add_argument(
        "--patient", type=Path, default=CONFIGS_DIR / "patients" / "demo-patient.yaml"
    )
    parser.add_argument(
        "--program", type=Path, default=CONFIGS_DIR / "programs" / "standard-walk.yaml"
    )
    parser.add_argument("--rate-hz", type=float, default=50.0)
    parser.add_argument(
        "--emg",
        metavar="CH[,CH]",
        help="stream these channels' EMG from the device and publish M-wave features",
    )
    parser.add_argument("--emg-rate-hz", type=int, default=2500)
    args = parser.parse_args(argv)
    ipc = StdioIpc(sys.stdin, sys.stdout)
    try:
        hardware = load_model(HardwareProfile, args.hardware)
        program = load_model(WalkingProgram, args.program)
        patient = load_model(PatientProfile, args.patient)
        patient.check_against(hardware, str(args.patient))
        plans = channel_plans(patient)
    except ConfigError as exc:
        ipc.send("error", detail=str(exc))
        return 2
    try:
        stim = StimulatorClient.open(args.link, hardware)
    except LinkError as exc:
        ipc.send("error", detail=str(exc))
        return 3
    loop = HostLoop(stim, plans, program, rate_hz=args.rate_hz)
    lock = threading.Lock()

    def handle(cmd: dict[str, Any]) -> None:
        with lock:
            if cmd["cmd"] == "stop":
                loop.stop_requested = True
            elif cmd["cmd"] == "estop":
                loop.emergency_stop(EStopSource.CONSOLE, "console")
            elif cmd["cmd"] == "reset":
                loop.reset_emergency_stop()
            elif cmd["cmd"] == "status":
                ipc.send(
                    "status",
                    state=loop.state.value,
                    steps=loop.fsm.steps,
                    latched=loop.supervisor.latched,
                    commanded_ma=loop.sent_ma,
                    stats=loop.stats.summary(),
                )
            elif cmd["cmd"] == "press":
                t = loop.now_s()
                loop.press(RawInput(t, cmd["handle"], cmd["control"], True))
                timer = threading.Timer(
                    cmd["hold_s"],
                    lambda: loop.press(
                        RawInput(loop.now_s(), cmd["handle"], cmd["control"], False)
                    ),
                )
                timer.daemon = True
                timer.start()

    try:
        loop.program_device()
        if args.emg:
            _start_emg(stim, loop, plans, args.emg, args.emg_rate_hz, ipc)
        ipc.send("ready", realtime=try_realtime(), link=args.link)
        ipc.serve(handle)
        shown = 0

        def forward_events(h: HostLoop) -> bool:
            nonlocal shown
            for ev in h.events[shown:]:
                ipc.send("event", **ev)
            shown = len(h.events)
            return False

        stats = loop.run(until=forward_events)
        stim.disarm()
        ipc.send("done", stats=stats.summary())
    finally:
        stim.close()
    return 0


def _start_emg(
    stim: StimulatorClient,
    loop: HostLoop,
    plans: list[ChannelPlan],
    channels_arg: str,
    rate_hz: int,
    ipc: StdioIpc,
) -> None:
    """The hardware suppressor gets the same timing the host gate uses."""
    channels = [int(c) for c in channels_arg.split(",")]
    freq = {p.channel: p.frequency_hz for p in plans}
    settings = GatingSettings(nominal_period_ms=1000.0 / min(freq.get(c, 20.0) for c in channels))
    stim.set_suppressor(round(settings.blank_ms * 1000), round(settings.guard_ms * 1000))
    stim.set_emg_stream(channels, rate_hz)
    monitor = EmgMonitor(rate_hz, settings)
    monitor.subscribe(lambda f: ipc.send("mwave", **f.as_dict()))
    loop.attach_emg(monitor, stim.emg.drain, stim.on_pulse)


if __name__ == "__main__":
    sys.exit(main())
