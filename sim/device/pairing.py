"""The device's pairing key and how it is set: only in standby, with no
session, and within a window opened by the pairing button on the device
(physical presence: a node on the link alone can never pair, re-key or
unpair).

The key lives in the non-volatile store (region ``PAIRING_REGION``, outside
the protocol's store regions, never readable over the link). A store without
that record holds the factory key (the virtual device's
``HardwareContext.factory_key``); an empty record means unpaired.

Pair frames (session-less, each acked session-less): step 0..3 carry key
bytes 4·step..4·step+3, step 4 commits the staged key if ``data`` is its key
check value (hal/auth.py), step 5 unpairs. A commit or an unpair closes the
window."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from hal.auth import KEY_BYTES, key_check_value
from hal.protocol import DeviceState, NackCode, NackField, Phase
from sim.errors import SimError

if TYPE_CHECKING:
    from sim.device.firmware import Firmware

PAIRING_REGION = 0x40
PAIRING_WINDOW_US = 30_000_000
KEY_PARTS = KEY_BYTES // 4
STEP_COMMIT = KEY_PARTS
STEP_UNPAIR = KEY_PARTS + 1


@dataclass
class PairingRefused(SimError):
    code: NackCode
    field: NackField


@dataclass
class Pairing:
    fw: Firmware
    window_until_us: int | None = None
    staged: dict[int, bytes] = field(default_factory=dict)

    @property
    def key(self) -> bytes | None:
        """The key sessions are opened with (None: unpaired)."""
        stored = self.fw.store.read(PAIRING_REGION)
        if stored is None:
            return self.fw.context.factory_key
        return stored if len(stored) == KEY_BYTES else None

    def press_button(self, now_us: int) -> None:
        self.window_until_us = now_us + PAIRING_WINDOW_US
        self.staged = {}
        self.fw.log_event(now_us, "pairing_window", seconds=PAIRING_WINDOW_US // 1_000_000)

    def window_open(self, now_us: int) -> bool:
        return self.window_until_us is not None and now_us <= self.window_until_us

    def step(self, step: int, data: int, now_us: int) -> None:
        """One Pair frame; PairingRefused says why it was refused."""
        fw = self.fw
        standby = (
            fw.session is None
            and fw.phase is Phase.STANDBY
            and fw.state in (DeviceState.DISARMED, DeviceState.ESTOP, DeviceState.ARMED)
            and all(ch.output_ma == 0 for ch in fw.channels.values())
        )
        if not standby:
            raise PairingRefused(NackCode.BAD_STATE, NackField.PHASE)
        if not self.window_open(now_us):
            raise PairingRefused(NackCode.BAD_STATE, NackField.PAIRING)
        if step < KEY_PARTS:
            self.staged[step] = data.to_bytes(4, "little")
            return
        if step == STEP_COMMIT:
            if len(self.staged) != KEY_PARTS:
                raise PairingRefused(NackCode.BAD_VALUE, NackField.PAIRING)
            key = b"".join(self.staged[i] for i in range(KEY_PARTS))
            if key_check_value(key) != data:
                raise PairingRefused(NackCode.BAD_VALUE, NackField.PAIRING)
            fw.store.write(PAIRING_REGION, key)
            fw.log_event(now_us, "paired")
        elif step == STEP_UNPAIR:
            fw.store.write(PAIRING_REGION, b"")
            fw.log_event(now_us, "unpaired")
        else:
            raise PairingRefused(NackCode.BAD_VALUE, NackField.PAIRING)
        self.window_until_us, self.staged = None, {}
