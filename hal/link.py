"""Open a frame transport from an address, the way python-can picks an
interface by name and pyserial a port by URL.

Addresses::

    serial:<pyserial URL or port>   serial:/dev/ttyUSB0, serial:COM3,
                                    serial:socket://127.0.0.1:7000,
                                    serial:spy:///dev/pts/4, serial:loop://
    can:<interface>:<channel>       can:virtual:fes0, can:slcan:/dev/pts/5,
                                    can:socketcan:can0, can:pcan:PCAN_USBBUS1
    <scheme>:<rest>                 any backend registered under the entry-point
                                    group ``fes.link_backends`` (``sim:`` is the
                                    embedded virtual stimulator)
"""

from __future__ import annotations

import socket
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any

import serial

from hal.errors import AddressError, LinkOpenError
from hal.transport import FrameTransport, SerialFrameTransport

if TYPE_CHECKING:
    from hal.can_transport import CanFrameTransport

ENTRY_POINT_GROUP = "fes.link_backends"


@dataclass(frozen=True)
class LinkSettings:
    serial_baudrate: int = 115_200
    can_bitrate: int = 500_000
    # python-can's slcan sleeps 2 s after opening a port, for USB adapters
    # that reset on open; a pty or a TCP bridge needs none.
    slcan_sleep_after_open_s: float = 0.0


def open_serial(url: str, settings: LinkSettings) -> SerialFrameTransport:
    port = serial.serial_for_url(
        url, baudrate=settings.serial_baudrate, timeout=0.01, write_timeout=0.1
    )
    port.reset_input_buffer()  # bytes queued before we attached are stale by definition
    sock = getattr(port, "_socket", None)  # pyserial's socket:// handler keeps it there
    if isinstance(sock, socket.socket):
        # Every bound frame is two writes (the frame, then its Authenticator):
        # Nagle would hold the second until the device's delayed ACK, 40 ms
        # on every command (bench/link_latency.py: TCP p50 42 ms).
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return SerialFrameTransport(port, description=f"serial:{url}@{settings.serial_baudrate}")


def open_can(interface: str, channel: str, settings: LinkSettings) -> CanFrameTransport:
    # python-can only for a CAN address: a serial session never pays its import.
    import can

    from hal.can_transport import CanFrameTransport
    from hal.slcan_bus import DelimitedSlcanBus

    kwargs: dict[str, Any] = {"interface": interface, "channel": channel}
    if interface == "slcan":
        kwargs["bitrate"] = settings.can_bitrate
        kwargs["sleep_after_open"] = settings.slcan_sleep_after_open_s
    elif interface != "virtual":
        kwargs["bitrate"] = settings.can_bitrate
    else:
        kwargs["receive_own_messages"] = False
    try:
        if interface == "slcan":
            # Every line after a delimiter too (hal/slcan_bus.py): noise on the
            # line must not spoil the next frame.
            del kwargs["interface"]
            bus: can.BusABC = DelimitedSlcanBus(**kwargs)
        else:
            bus = can.Bus(**kwargs)
    except can.CanError as exc:
        raise LinkOpenError(f"cannot open 'can:{interface}:{channel}': {exc}") from exc
    return CanFrameTransport(
        bus, description=f"can:{interface}:{channel}", bitrate=settings.can_bitrate
    )


def open_transport(address: str, settings: LinkSettings | None = None) -> FrameTransport:
    try:
        return _open(address, settings or LinkSettings())
    except (serial.SerialException, OSError) as exc:
        raise LinkOpenError(f"cannot open {address!r}: {exc}") from exc


def _open(address: str, settings: LinkSettings) -> FrameTransport:
    scheme, sep, rest = address.partition(":")
    if not sep or not rest:
        raise AddressError(
            f"link address {address!r} is not '<scheme>:<target>' "
            "(e.g. serial:/dev/ttyUSB0, can:slcan:/dev/pts/3, sim:serial)"
        )
    if scheme == "serial":
        return open_serial(rest, settings)
    if scheme == "can":
        interface, sep, channel = rest.partition(":")
        if not sep or not channel:
            raise AddressError(f"CAN address {address!r} is not 'can:<interface>:<channel>'")
        return open_can(interface, channel, settings)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == scheme:
            factory = ep.load()
            transport: FrameTransport = factory(rest, settings)
            return transport
    known = ["serial", "can", *sorted(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))]
    raise AddressError(f"unknown link scheme {scheme!r} in {address!r}; known: {known}")
