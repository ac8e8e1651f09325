"""The exceptions of ``hal``. Every decode failure has its own class so the
receiver can count it under its own name. The tree (``except HalError``
catches all of hal's; the ``ValueError``/``RuntimeError`` bases are kept for
callers that catch those)::

    HalError
    +-- LinkError                    the link layer
    |   +-- AddressError (ValueError)    an address naming no backend
    |   +-- LinkOpenError                the port/socket/adapter did not open
    |   +-- FrameError                   a received frame was not acted on
    |   |   +-- CobsFrameError, FrameCrcError, FrameLengthError,
    |   |   |   OversizeFrameError, UnknownMessageError, E2ECrcError,
    |   |   |   SignalDecodeError, WrongDirectionError,
    |   |   |   DeviceFrameNotAuthentic (a device frame whose tag failed or never came)
    |   +-- CommandError                 a command did not take effect
    |   |   +-- CommandRejected (Refused)    the device NACKed it
    |   |   |   +-- ScienceModeRejected      (hal.sciencemode2.link)
    |   |   +-- CommandTimeout               no ack: the device state is unknown
    |   +-- DeviceLost                   no valid status within the timeout
    |   +-- NotPaired                    no pairing key for the device, or not its key
    +-- SignalRangeError (ValueError)  a value a message's signal cannot carry (hal.catalog_spec)
    +-- ConfigError (ValueError)     a configuration file (hal.config_loader)
    +-- CobsError (ValueError)       a COBS chunk that does not decode (hal.cobs)
    +-- PacketError (ValueError)     a ScienceMode2 packet (hal.sciencemode2.packet)
    +-- ImageError (ValueError)      a stored image (hal.safety_config)
    +-- EmgFileError (ValueError)    an EMG recording file (hal.emg_source)
    +-- LslEmgError (RuntimeError)   an LSL EMG stream (hal.lsl_emg)
    +-- LslSensorError (RuntimeError)  an LSL sensor stream (hal.lsl_sensors)
    +-- AuthError (ValueError)     a pairing or session key of the wrong size (hal.auth)
    +-- IpcMessageError (ValueError)  a line between processes, not a message (hal.ipc_messages)

``Refused`` is not in one layer's tree: it marks a request refused by a limit
in any layer (the device's NACK here, ``stimulator.prescription.limits.LimitError`` and
``ConfigRefused``, ``stimulator.clients.rehastim2_client.NoFallbackError``), so that
``except Refused`` catches every limit refusal and nothing else.
"""

from __future__ import annotations

from typing import ClassVar

from hal.counters import Count
from hal.protocol import NackCode, NackField


class HalError(Exception):
    """The root of everything ``hal`` raises (the tree is in this module's docstring)."""


class Refused(Exception):
    """A request refused because it is outside a limit (a ceiling, a range,
    a dose cap, a state that forbids it); nothing was changed or sent. A
    base beside each layer's root: ``except Refused`` catches the device's
    NACK and the application's limit checks alike."""


class LinkError(HalError):
    """Base of everything the link layer raises."""


class AddressError(LinkError, ValueError):
    """An address that does not name any backend."""


class LinkOpenError(LinkError):
    """The port, socket or adapter named by an address could not be opened."""


class FrameError(LinkError):
    """A received frame was not acted on. ``kind`` is the counter it goes under."""

    kind: ClassVar[Count] = Count.FRAME_ERROR


class CobsFrameError(FrameError):
    kind: ClassVar[Count] = Count.COBS_ERRORS


class FrameCrcError(FrameError):
    kind: ClassVar[Count] = Count.FRAME_CRC_ERRORS


class FrameLengthError(FrameError):
    kind: ClassVar[Count] = Count.LENGTH_ERRORS


class OversizeFrameError(FrameError):
    kind: ClassVar[Count] = Count.OVERSIZE_FRAMES


class UnknownMessageError(FrameError):
    kind: ClassVar[Count] = Count.UNKNOWN_IDS


class E2ECrcError(FrameError):
    kind: ClassVar[Count] = Count.E2E_CRC_ERRORS


class SignalDecodeError(FrameError):
    kind: ClassVar[Count] = Count.DECODE_ERRORS


class WrongDirectionError(FrameError):
    kind: ClassVar[Count] = Count.WRONG_DIRECTION


class DeviceFrameNotAuthentic(FrameError):
    """A bound device frame whose tag did not verify, or never came
    (protocol 3; raised only to be logged)."""

    kind: ClassVar[Count] = Count.DEVICE_TAG_FAILURES


class CommandError(LinkError):
    """A command did not take effect."""


class CommandRejected(CommandError, Refused):
    """The device answered with a NACK; nothing changed on the device."""

    def __init__(self, command: str, code: NackCode, field: NackField, channel: int | None = None):
        self.command = command
        self.code = code
        self.field = field
        self.channel = channel
        where = f" on channel {channel}" if channel is not None else ""
        super().__init__(f"device rejected {command}{where}: {code.name} ({field.name.lower()})")


class CommandTimeout(CommandError):
    """No ack after every retry: the command's effect on the device is unknown
    (the caller must treat the device state as unknown, not as unchanged)."""


class NotPaired(LinkError):
    """This host holds no pairing key for the device, or the device refused
    the one it holds (protocol 3): ``fes pair --link ADDR`` pairs them."""


class DeviceLost(LinkError):
    """No valid device status within the heartbeat timeout."""
