"""The ``sim:`` link backend: an embedded virtual stimulator in this process,
reached through the same transports as a real one.

    sim:serial                 the device on a pty, the host on its slave path
    sim:can                    the device and host on a private python-can virtual bus
    sim:serial?profile=PATH    the device loads this hardware profile
    ...&plant=1&script=PATH&log=PATH   muscles on its channels, a walker script
                               its handle units play, its log as JSON lines
    ...&store=PATH             its non-volatile store in this file (default:
                               in memory, forgotten at exit)
    ...&plant=1&handles=1      the walker's handle load cells too (HandleLoad,
                               computed from the standing patient)
"""

from __future__ import annotations

import contextlib
import uuid
from urllib.parse import parse_qs

import can

from hal.attached_device import MuscleForces
from hal.can_transport import CanFrameTransport
from hal.config_loader import load_model
from hal.errors import AddressError
from hal.link import LinkSettings, open_can, open_serial
from hal.profile import HardwareProfile, default_hardware_profile
from hal.streams import FdStream
from hal.transport import Frame, FrameTransport, SerialFrameTransport
from hal.walker import load_script
from sim.device_runner import DeviceRunner
from sim.nv_store import FileStore, MemoryStore
from sim.plant_bank import PlantBank
from sim.pty_link import open_pty


class SimTransport:
    """The host's transport, plus the embedded device it is wired to
    (satisfies ``hal.attached_device.EmbeddedDeviceTransport``)."""

    def __init__(self, wire: FrameTransport, device: DeviceRunner, extra_close: list[object]):
        self._wire = wire
        self.device = device
        self.counters = wire.counters
        self.description = f"sim({wire.description})"
        self._extra = extra_close

    @property
    def wire(self) -> FrameTransport:
        return self._wire

    def bench_muscles(self) -> MuscleForces | None:
        return self.device.plants

    def send(self, frame_id: int, data: bytes) -> None:
        self._wire.send(frame_id, data)

    def recv(self, timeout_s: float) -> Frame | None:
        return self._wire.recv(timeout_s)

    def wire_bits(self, payload_len: int) -> int:
        return self._wire.wire_bits(payload_len)

    def close(self) -> None:
        self._wire.close()
        self.device.close()
        for item in self._extra:
            close = getattr(item, "close", None)
            if close is not None:
                close()


def _configure(device: DeviceRunner, options: dict[str, list[str]]) -> list[object]:
    """?handles=1 (the handles' load cells), ?script=PATH (walker script the
    handle units play), ?log=PATH (device log as JSON lines)."""
    extra: list[object] = []
    if _flag(options, "handles"):
        from sim.handle_cells import HandleLoadCells

        device.handle_cells = HandleLoadCells()
    if options.get("script"):
        device.play_walker_script(load_script(options["script"][0]))
    if options.get("log"):
        extra.append(device.log_to(options["log"][0]))
    return extra


def _flag(options: dict[str, list[str]], name: str) -> bool:
    return options.get(name, ["0"])[0] in ("1", "true", "yes")


def _plants(options: dict[str, list[str]], profile: HardwareProfile) -> PlantBank | None:
    if not _flag(options, "plant"):
        return None
    from sim.plant.giat import GiatMizrahiPlant

    return PlantBank({c: GiatMizrahiPlant() for c in range(1, profile.channel_count + 1)})


def open_sim_transport(rest: str, settings: LinkSettings) -> SimTransport:
    kind, _, query = rest.partition("?")
    options = parse_qs(query)
    profile = (
        load_model(HardwareProfile, options["profile"][0])
        if "profile" in options
        else default_hardware_profile()
    )
    plants = _plants(options, profile)
    if _flag(options, "handles") and plants is None:  # before a pty or a bus is opened
        raise AddressError("sim backend: handles=1 needs plant=1 (a patient to stand on)")
    store = FileStore(options["store"][0]) if options.get("store") else MemoryStore()
    if kind == "serial":
        pty = open_pty()
        device = DeviceRunner(
            SerialFrameTransport(FdStream(pty.master_fd), description="sim-device-pty"),
            profile,
            plants=plants,
            store=store,
        )
        extra = _configure(device, options)
        device.start()
        host = open_serial(pty.slave_path, settings)
        return SimTransport(host, device, [_FdCloser(pty.slave_fd), *extra])
    if kind == "can":
        channel = f"fes-sim-{uuid.uuid4().hex[:8]}"
        device_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        device = DeviceRunner(
            CanFrameTransport(device_bus, description="sim-device-can"),
            profile,
            plants=plants,
            store=store,
        )
        extra = _configure(device, options)
        device.start()
        return SimTransport(open_can("virtual", channel, settings), device, extra)
    raise AddressError(f"sim backend {kind!r} unknown; use sim:serial or sim:can")


class _FdCloser:
    def __init__(self, fd: int) -> None:
        self.fd = fd

    def close(self) -> None:
        import os

        with contextlib.suppress(OSError):
            os.close(self.fd)
