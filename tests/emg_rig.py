"""The virtual stimulator's firmware and its EMG front end, ticked by hand
in simulated time as the device loop ticks them (sim/device_runner.py: the
firmware's tick, then its EMG, sealed): what goes on the wire, and when.
tests/test_emg_tags.py and bench/emg_batch_cost.py read it."""

from __future__ import annotations

from dataclasses import dataclass

from hal.auth import SessionKey
from hal.catalog import load_catalog
from hal.emg_link import LinkKind
from hal.profile import HardwareProfile, default_hardware_profile
from hal.protocol import NackCode
from sim.emg_device import DeviceEmg
from sim.firmware import Tx
from tests.firmware_driver import Driver

Frame = tuple[int, bytes]


def fast_link(kind: LinkKind = "serial") -> HardwareProfile:
    """A profile whose link carries EMG: serial at 1 Mbaud, or CAN at 1 Mbit/s."""
    profile = default_hardware_profile()
    update = {"serial_baudrate": 1_000_000} if kind == "serial" else {"can_bitrate": 1_000_000}
    return profile.model_copy(update={"link": profile.link.model_copy(update=update)})


@dataclass(frozen=True)
class Sent:
    """One frame on the wire, and when the device sent it."""

    t_us: int
    frame: Frame


class EmgRig:
    """The firmware and its EMG front end, ticked as the device loop does
    (sim/device_runner.py: the firmware's tick, then its EMG, sealed)."""

    def __init__(self, seed: int = 0, kind: LinkKind = "serial") -> None:
        self.d = Driver(fast_link(kind), seed=seed)
        self.d.fw.context.link_kind = kind
        self.emg = DeviceEmg(self.d.fw, None, seed=seed)
        self.wire: list[Sent] = []

    def open(self) -> SessionKey:
        self.d.connect_and_arm()
        session = self.d.fw.session
        assert session is not None
        return self.d.keys[session.session_id]

    def stream(self, mask: int, rate_hz: int) -> None:
        assert self.d.cmd("SetEmgStream", channel_mask=mask, sample_rate_hz=rate_hz) is NackCode.ACK

    def run(self, dt_us: int) -> list[Sent]:
        start = len(self.wire)
        end = self.d.now_us + dt_us
        while self.d.now_us < end:
            self.d.now_us += 1000
            if self.d.now_us % 50_000 == 0:
                self.d.heartbeat()
            now = self.d.now_us
            out = self.d.fw.tick(now)
            out += [self.d.fw.seal(n, s) for n, s in self.emg.produce(now)]
            self._put(now, out)
        return self.wire[start:]

    def command(self, name: str, **signals: float) -> NackCode | None:
        out = self.d.send(self.d.frame(name, signals))
        self._put(self.d.now_us, out)
        return self.d.code(out)

    def _put(self, now_us: int, out: list[Tx]) -> None:
        for tx in out:
            self.wire.append(Sent(now_us, tx.frame))
            if tx.tag_frame is not None:
                self.wire.append(Sent(now_us, tx.tag_frame))


def is_emg_tag(frame: Frame) -> bool:
    """Whether ``frame`` is a DeviceAuthenticator for EmgSamples (a batch's tag)."""
    catalog = load_catalog()
    fid, data = frame
    return fid == catalog.frame_id("DeviceAuthenticator") and int(
        catalog.unpack(fid, data, data[1]).signals["tagged_id"]
    ) == catalog.frame_id("EmgSamples")
