"""The bench plant: simulated muscles and legs driven by the pulses a
stimulator *delivered*, as a hardware-in-the-loop bench needs them. Its own
process, its own real-time clock, no knowledge of the stimulator's insides:
the pulses come from a pulse source (``hal.pulse_source``), and the muscles'
forces and the knees' angles go out as the bench's sensors (a force
transducer and a goniometer would give the same figures).

    python -m sim.bench_plant --pulses SOURCE --roles quad_l=1,quad_r=2,...

SOURCE: ``pulsesync`` (the device's own reports, sent as JSON lines on stdin
by whoever reads them: the bench), ``lsl:STREAM`` (a marker stream of
detected pulses, e.g. ``fes-demo-001-mizrahi-6ch-pulses``), ``capture:PATH`` (a sampled
current signal, live or recorded: ``hal.capture_file``).

stdin (``hal.bench_messages``, typed JSON lines): ``WalkerPhase`` (the
standing model loads a leg only upright) and, for ``pulsesync``, the
device's ``PulseSync`` reports; a line it cannot read is logged and
dropped. stdout: ``PlantReady`` (or ``PlantError``), ``RigSensors`` at
20 Hz (``force_n`` per channel, ``knee_flexion_deg`` and ``buckled`` per
leg), and a ``DeliveredPulse`` for every pulse the muscles got (the bench's
record of what was delivered).

``--publish PREFIX``: the same sensors on Lab Streaming Layer as a lab's
amplifiers would publish them (``sim.bench_sensors``: ``PREFIX-force``,
``PREFIX-knee``, ``PREFIX-emg``), for the host loop to read through its
sensor interfaces (``fes bench --link`` does this); with ``--insoles`` also
``PREFIX-insole``, the load under each foot."""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from collections import deque
from pathlib import Path

from hal import bench_messages as bench
from hal.capture_file import CaptureSource
from hal.config_loader import ConfigError
from hal.ipc_messages import IpcMessageError, encode
from hal.os_priority import realtime_or_nice
from hal.process_exit import exit_with
from hal.pulse_source import DeliveredPulse, PulseSource
from sim.plant.giat import GiatMizrahiPlant
from sim.plant_bank import PlantBank
from sim.standing_model import StandingModel

log = logging.getLogger(__name__)

STEP_S = 0.01
SENSOR_PERIOD_S = 0.05
# A first pulse this far ahead of the plant: the source's clock was not known before it
CLOCK_JUMP_S = 5.0
LATE_MARGIN_S = 0.02  # pulses may arrive this late; the muscles wait for them
DEFAULT_WIDTH_US = 300.0  # a source that does not measure widths


class StdinPulses:
    """``pulsesync``: the device's PulseSync reports, relayed as JSON lines."""

    clock = "device"

    def __init__(self) -> None:
        self._pulses: deque[DeliveredPulse] = deque()
        self._latest_s = 0.0
        self._latest_wall = time.monotonic()

    def add(self, msg: bench.PulseSync) -> None:
        pulse = DeliveredPulse(msg.channel, msg.t_s, msg.current_ma, msg.width_us)
        self._pulses.append(pulse)
        if pulse.t_s > self._latest_s:
            self._latest_s, self._latest_wall = pulse.t_s, time.monotonic()

    def poll(self) -> list[DeliveredPulse]:
        out = list(self._pulses)
        self._pulses.clear()
        return sorted(out, key=lambda p: p.t_s)

    def now_s(self) -> float:
        return self._latest_s + (time.monotonic() - self._latest_wall)

    def close(self) -> None:
        """Nothing held open."""


class LslPulses:
    """``lsl:STREAM``: markers ``pulse ch<N> <mA> mA [<µs> us]`` on the LSL clock."""

    clock = "lsl"

    def __init__(self, name: str) -> None:
        from hal.lsl import pylsl

        self._pylsl = pylsl
        found = pylsl.resolve_byprop("name", name, timeout=5.0)
        if not found:
            raise ConfigError(f"lsl:{name}", ["no such LSL stream on this network"])
        self.inlet = pylsl.StreamInlet(found[0], processing_flags=pylsl.proc_clocksync)

    def poll(self) -> list[DeliveredPulse]:
        samples, stamps = self.inlet.pull_chunk(timeout=0.0)
        out = []
        for sample, stamp in zip(samples, stamps, strict=True):
            pulse = parse_marker(str(sample[0]), float(stamp))
            if pulse is not None:
                out.append(pulse)
        return sorted(out, key=lambda p: p.t_s)

    def now_s(self) -> float:
        return float(self._pylsl.local_clock())

    def close(self) -> None:
        self.inlet.close_stream()


def parse_marker(text: str, t_s: float) -> DeliveredPulse | None:
    parts = text.split()
    if len(parts) < 4 or parts[0] != "pulse" or not parts[1].startswith("ch"):
        return None
    try:
        width = float(parts[4]) if len(parts) >= 6 and parts[5] == "us" else None
        return DeliveredPulse(int(parts[1][2:]), t_s, float(parts[2]), width)
    except ValueError:
        return None


def open_source(spec: str) -> PulseSource:
    kind, _, rest = spec.partition(":")
    if spec == "pulsesync":
        return StdinPulses()
    if kind == "lsl" and rest:
        return LslPulses(rest)
    if kind == "capture" and rest:
        path, _, query = rest.partition("?")
        scale = float(query.split("=", 1)[1]) if query.startswith("ma_per_count=") else None
        return CaptureSource(Path(path), scale)
    raise ConfigError(spec, ["pulse source: pulsesync, lsl:STREAM or capture:PATH"])


class BenchPlant:
    """The rig's muscles and legs on the pulse source's clock. Their own time
    starts at ``origin_s`` (the source's time when the bench started): an LSL
    clock reads the seconds since the machine booted, and a plant started at
    0 s would first integrate all of them (hours of muscle at a whole core,
    under SCHED_FIFO: the LSL capture's publisher was starved and the bench
    saw no pulse). A source whose clock is known only from its first pulse
    (PulseSync: the device's clock) moves the origin there once."""

    def __init__(self, roles: dict[str, int], channels: list[int], origin_s: float = 0.0) -> None:
        self.bank = PlantBank({c: GiatMizrahiPlant() for c in channels})
        self.standing = StandingModel(self.bank)
        self.roles = roles
        self.phase = "STANDBY"
        self.origin_s = origin_s
        self._t_us: int | None = None
        self._seen_pulse = False

    def _plant_us(self, t_s: float) -> int:
        return round((t_s - self.origin_s) * 1e6)

    def pulses(self, pulses: list[DeliveredPulse]) -> None:
        if pulses and not self._seen_pulse:
            self._seen_pulse = True
            plant_now_s = (self._t_us or 0) / 1e6
            first_s = min(p.t_s for p in pulses) - self.origin_s
            if first_s > plant_now_s + CLOCK_JUMP_S:
                self.origin_s += first_s - plant_now_s
        for p in pulses:
            width = p.width_us if p.width_us is not None else DEFAULT_WIDTH_US
            self.bank.on_pulse(p.channel, self._plant_us(p.t_s), p.amplitude_ma, width)

    def advance(self, now_s: float) -> None:
        now_us = self._plant_us(now_s - LATE_MARGIN_S)
        if self._t_us is not None and now_us <= self._t_us:
            return
        self._t_us = now_us
        self.bank.advance(now_us, force=True)
        upright = self.phase in StandingModel.UPRIGHT
        self.standing.step(now_us, self.phase, self.roles, upright)

    def sensors(self, t_s: float) -> bench.RigSensors:
        snap = self.standing.snapshot()
        return bench.RigSensors(
            round(t_s, 4),
            {c: round(self.bank.force_n(c), 1) for c in self.bank.plants},
            {s: float(snap[f"knee_{s}_deg"]) for s in ("l", "r")},
            {s: bool(snap[f"buckled_{s}"]) for s in ("l", "r")},
        )


def _emit(msg: bench.FromPlant) -> None:
    sys.stdout.write(encode(msg))
    sys.stdout.flush()


def _take(line: str, plant: BenchPlant, source: object) -> None:
    """One line from the bench; one it cannot read is logged and dropped."""
    try:
        msg = bench.TO_PLANT.decode(line)
    except IpcMessageError as exc:
        log.warning("dropped a line from the bench: %s", exc)
        return
    if isinstance(msg, bench.WalkerPhase):
        plant.phase = msg.phase
    elif isinstance(source, StdinPulses):
        source.add(msg)
    else:
        log.warning("dropped a device pulse report: the pulses come from %s", source)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.bench_plant", description=__doc__)
    parser.add_argument("--pulses", required=True, help="pulsesync | lsl:STREAM | capture:PATH")
    parser.add_argument(
        "--roles",
        default="quad_l=1,quad_r=2,peroneal_l=3,peroneal_r=4,gluteal_l=5,gluteal_r=6",
        help="role=channel for every muscle on the rig",
    )
    parser.add_argument("--publish", metavar="PREFIX", help="publish the sensors on LSL")
    parser.add_argument(
        "--emg-roles", default="quad_l,quad_r", help="the muscles under the EMG amplifier"
    )
    parser.add_argument(
        "--insoles", action="store_true", help="with --publish: a pressure insole per foot"
    )
    args = parser.parse_args(argv)
    realtime_or_nice(15, -5)  # a bench rig's own computer: not starved by a busy host
    try:
        roles = {k: int(v) for k, v in (item.split("=") for item in args.roles.split(","))}
        source = open_source(args.pulses)
    except (ConfigError, OSError, ValueError) as exc:
        _emit(bench.PlantError(str(exc)))
        return 2
    plant = BenchPlant(roles, sorted(set(roles.values())), origin_s=source.now_s())
    outlets = None
    if args.publish:
        from sim.bench_sensors import BenchSensorOutlets  # pylsl only when asked

        emg = [roles[r] for r in args.emg_roles.split(",") if r in roles]
        outlets = BenchSensorOutlets(args.publish, plant.bank, emg, insoles=args.insoles)
    stop = threading.Event()

    def reader() -> None:
        for line in sys.stdin:
            _take(line, plant, source)
        stop.set()  # the bench went away

    threading.Thread(target=reader, name="bench-stdin", daemon=True).start()
    resolution = getattr(getattr(source, "detector", None), "resolution_us", None)
    _emit(bench.PlantReady(args.pulses, source.clock, resolution))
    next_sensors = time.monotonic()
    try:
        while not stop.is_set():
            pulses = source.poll()
            for p in pulses:
                _emit(bench.DeliveredPulse(p.channel, p.t_s, p.amplitude_ma, p.width_us))
            plant.pulses(pulses)
            now = source.now_s()
            plant.advance(now)
            if outlets is not None:
                outlets.observe(now)
                for p in pulses:
                    width = p.width_us if p.width_us is not None else DEFAULT_WIDTH_US
                    outlets.on_pulse(p.channel, p.t_s, p.amplitude_ma, width)
                outlets.advance_emg(now)
            if time.monotonic() >= next_sensors:
                next_sensors += SENSOR_PERIOD_S
                reading = plant.sensors(now)
                _emit(reading)
                if outlets is not None:
                    outlets.sensors(
                        now - LATE_MARGIN_S,
                        reading.knee_flexion_deg,
                        plant.standing.leg_loads_n(),
                    )
            stop.wait(STEP_S)
    except KeyboardInterrupt:
        pass
    finally:
        source.close()
    return 0


if __name__ == "__main__":
    exit_with(main())
