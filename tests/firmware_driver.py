"""Drive the firmware deterministically with real catalog frames."""

from __future__ import annotations

from hal.catalog import Decoded, load_catalog
from hal.profile import default_hardware_profile
from hal.protocol import NackCode
from sim.firmware import Firmware, Outgoing


class Driver:
    def __init__(self) -> None:
        self.fw = Firmware(default_hardware_profile())
        self.catalog = load_catalog()
        self.now_us = 0
        self.seq = 0
        self.hb = 0
        self.sent: list[Outgoing] = []

    def decoded(self, name: str, counter: int, **signals: float) -> Decoded:
        return self.catalog.decode(*self.catalog.encode(name, signals, counter))

    def raw(self, msg: Decoded) -> list[Outgoing]:
        out = self.fw.receive(msg, self.now_us)
        self.sent.extend(out)
        return out

    def cmd(self, name: str, **signals: float) -> NackCode | None:
        self.seq = (self.seq + 1) & 0xFF
        out = self.raw(self.decoded(name, self.seq, **signals))
        acks = [s for n, s in out if n == "CommandAck"]
        return NackCode(int(acks[0]["code"])) if acks else None

    def heartbeat(self) -> None:
        self.hb = (self.hb + 1) & 0xFF
        self.raw(self.decoded("HostHeartbeat", self.hb, host_time_ms=self.now_us // 1000))

    def advance(self, dt_us: int, heartbeat_every_us: int | None = 50_000) -> list[Outgoing]:
        """Move the device clock on in 1 ms ticks, heartbeating unless told not to."""
        out: list[Outgoing] = []
        end = self.now_us + dt_us
        next_hb = self.now_us
        while self.now_us < end:
            self.now_us = min(self.now_us + 1000, end)
            if heartbeat_every_us is not None and self.now_us >= next_hb:
                self.heartbeat()
                next_hb = self.now_us + heartbeat_every_us
            out.extend(self.fw.tick(self.now_us))
        self.sent.extend(out)
        return out

    def connect_and_arm(self, ceilings: dict[int, float]) -> None:
        assert self.cmd("Connect", session_nonce=1, protocol_version=1) is NackCode.ACK
        self.advance(1000)
        for ch, ceiling in ceilings.items():
            assert self.cmd("SetCeiling", channel=ch, ceiling_ma=ceiling) is NackCode.ACK
        assert self.cmd("Arm", armed=1) is NackCode.ACK
