"""Drive the firmware deterministically with real frames, as a protocol-3 host
would (or a buggy or hostile one: every frame can also be built by hand).

A frame ``frame`` seals for a session whose key the driver holds is
remembered with its tag: ``send`` follows it with its Authenticator, as a
host does (and as a replayer that recorded both would). Frames built by
hand, or for a session the driver has no key of, go alone.

The device's challenges come from ``seed`` (tests/seeded_entropy.py), so a
driven scenario opens the same sessions on every run."""

from __future__ import annotations

from collections.abc import Mapping

from hal.auth import (
    STREAM_COMMANDS,
    STREAM_HEARTBEATS,
    VIRTUAL_DEVICE_KEY,
    SessionKey,
    join_nonce,
)
from hal.catalog import Decoded, load_catalog
from hal.crc import crc32c
from hal.e2e import Freshness, seal
from hal.host_link import HostLink
from hal.profile import HardwareProfile, default_hardware_profile
from hal.protocol import PROTOCOL_VERSION, Control, Handle, NackCode, NackField, Phase, Region
from hal.safety_config import SafetyConfig
from sim.device.context import HardwareContext
from sim.firmware import Firmware, Tx
from sim.nv_store import MemoryStore
from tests.safety_configs import standard_config
from tests.seeded_entropy import SeededEntropy

Frame = tuple[int, bytes]


def wire_frames(tx: Tx) -> list[Frame]:
    """What the device puts on the wire for one output: the frame, and its
    DeviceAuthenticator if it is bound (protocol 3, device to host)."""
    return [tx.frame] if tx.tag_frame is None else [tx.frame, tx.tag_frame]


def deliver(link: HostLink, tx: Tx, now_ns: int | None = None) -> Decoded | None:
    """One device output handed to a host link as the wire would: the
    message the host used (of the frame, once its tag released it)."""
    used = None
    for frame in wire_frames(tx):
        used = link.receive(*frame, now_ns) or used
    return used


class Driver:
    def __init__(
        self,
        profile: HardwareProfile | None = None,
        store: MemoryStore | None = None,
        seed: int = 0,
    ) -> None:
        hardware = HardwareContext(
            profile or default_hardware_profile(),
            store or MemoryStore(),
            entropy=SeededEntropy(seed, "device"),
        )
        self.fw = Firmware(context=hardware)
        self.catalog = load_catalog()
        self.now_us = 0
        # When tick() beats next: a host's own cadence across calls.
        self._next_beat_us = 0
        self.session: Freshness | None = None
        self.sessionless = Freshness()
        self.sent: list[Tx] = []
        self.last_ack: Mapping[str, float | int] = {}
        self.pairing_key = VIRTUAL_DEVICE_KEY
        self.keys: dict[int, SessionKey] = {}  # session id -> its key
        self.tags: dict[Frame, Frame] = {}  # a sealed frame -> its Authenticator

    # -------------------------------------------------------------- frames
    def frame(
        self,
        name: str,
        signals: Mapping[str, float | int],
        freshness: int | None = None,
        session: Freshness | str | None = "own",
    ) -> Frame:
        """A sealed frame: for our session (default), another (a Freshness),
        or session-less (None). ``freshness`` overrides the next value."""
        fresh = self.session if session == "own" else session
        fid, packed = self.catalog.pack(name, signals, strict=False)
        if not isinstance(fresh, Freshness):
            counter = self.sessionless.next_tx(fid) if freshness is None else freshness
            return fid, seal(fid, packed, counter)
        stream = "heartbeats" if name == "HostHeartbeat" else "commands"
        if name == "EmergencyStop":
            return fid, seal(fid, packed, freshness or 0, fresh.session_id)
        counter = fresh.next_tx(stream) if freshness is None else freshness
        frame = fid, seal(fid, packed, counter, fresh.session_id)
        key = self.keys.get(fresh.session_id or 0)
        if key is not None:
            tag_stream = STREAM_HEARTBEATS if stream == "heartbeats" else STREAM_COMMANDS
            self.tags[frame] = self.authenticator(frame, key.tag(*frame, tag_stream, counter))
        return frame

    def raw(self, frame_id: int, packed: bytes) -> Frame:
        """Any payload sealed as our session's next command, with its tag
        (an id the catalog does not know, say)."""
        assert self.session is not None and self.session.session_id is not None
        counter = self.session.next_tx("commands")
        frame = frame_id, seal(frame_id, packed, counter, self.session.session_id)
        key = self.keys[self.session.session_id]
        self.tags[frame] = self.authenticator(frame, key.tag(*frame, STREAM_COMMANDS, counter))
        return frame

    def authenticator(self, frame: Frame, tag: int) -> Frame:
        fid, packed = self.catalog.pack("Authenticator", {"tagged_id": frame[0], "tag": tag})
        return fid, seal(fid, packed, frame[1][1])

    def send(self, frame: Frame, tagged: bool = True) -> list[Tx]:
        """The frame, and its Authenticator if the driver sealed it for a
        session it holds the key of (``tagged`` False: the frame alone)."""
        out = self.fw.receive_frame(frame[0], frame[1], self.now_us)
        auth = self.tags.get(frame) if tagged else None
        if auth is not None:
            out = out + self.fw.receive_frame(auth[0], auth[1], self.now_us)
        self.sent.extend(out)
        return out

    def acks(self, out: list[Tx]) -> list[Decoded]:
        found = []
        for tx in out:
            if tx.frame[0] == self.catalog.frame_id("CommandAck"):
                found.append(self.catalog.unpack(tx.frame[0], tx.frame[1], tx.frame[1][1]))
        return found

    def code(self, out: list[Tx]) -> NackCode | None:
        acks = self.acks(out)
        if not acks:
            return None
        self.last_ack = acks[0].signals
        return NackCode(int(acks[0].signals["code"]))

    @property
    def last_field(self) -> NackField:
        return NackField(int(self.last_ack.get("detail", 0)))

    @property
    def last_channel(self) -> int:
        return int(self.last_ack.get("detail_channel", 0))

    # ------------------------------------------------------------- session
    def open_session(self, nonce: int = 1, nonce_hi: int = 0x0123456789AB) -> int:
        out = self.send(
            self.frame(
                "Connect", {"host_nonce": nonce, "protocol_version": PROTOCOL_VERSION}, None, None
            )
        )
        challenge = next(
            int(self.catalog.unpack(*tx.frame, 0).signals["challenge"])
            for tx in out
            if tx.name == "SessionChallenge"
        )
        session = Freshness(challenge)
        self.keys[challenge] = SessionKey.derive(
            self.pairing_key, challenge, join_nonce(nonce, nonce_hi)
        )
        code = self.code(
            self.send(self.frame("SessionOpen", {"host_nonce_hi": nonce_hi}, session=session))
        )
        assert code is NackCode.ACK, (code, self.last_field)
        self.session = session
        return challenge

    def cmd(self, name: str, **signals: float) -> NackCode | None:
        return self.code(self.send(self.frame(name, signals)))

    def heartbeat(self) -> None:
        if self.session is not None:
            self.send(self.frame("HostHeartbeat", {"host_time_ms": self.now_us // 1000}))

    def advance(self, dt_us: int, heartbeat_every_us: int | None = 50_000) -> list[Tx]:
        """Move the device clock on in 1 ms ticks, heartbeating unless told not to."""
        out: list[Tx] = []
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

    def tick(self, *, heartbeat_every_us: int | None = 50_000) -> list[Tx]:
        """One 1 ms tick, the host beating every `heartbeat_every_us` across
        calls (`advance` beats at the start of each call: a loop of 1 ms
        advances would beat every tick, the frames most of its cost)."""
        beat = heartbeat_every_us is not None and self.now_us + 1000 >= self._next_beat_us
        if beat and heartbeat_every_us is not None:
            self._next_beat_us = self.now_us + 1000 + heartbeat_every_us
        return self.advance(1000, heartbeat_every_us if beat else None)

    # ----------------------------------------------------------- set-up
    def store(self, config: SafetyConfig) -> NackCode | None:
        return self.store_bytes(int(Region.SAFETY_CONFIG), config.to_bytes())

    def store_bytes(self, region: int, image: bytes, crc: int | None = None) -> NackCode | None:
        """StoreBegin, every chunk, StoreCommit with ``crc`` (default: the right one)."""
        code = self.cmd("StoreBegin", region=region, length_bytes=len(image))
        if code is not NackCode.ACK:
            return code
        padded = image + bytes(-len(image) % 4)
        for chunk in range(len(padded) // 4):
            data = int.from_bytes(padded[4 * chunk : 4 * chunk + 4], "little")
            code = self.cmd("StoreWrite", region=region, chunk=chunk, data=data)
            if code is not NackCode.ACK:
                return code
        return self.cmd(
            "StoreCommit", region=region, image_crc=crc32c(image) if crc is None else crc
        )

    def select(self, slot: int, local: bool = True) -> NackCode | None:
        return self.cmd("SelectProgram", slot=slot, mode=int(local))

    def walker(self, handle: Handle, control: Control, hold_us: int = 100_000) -> list[Tx]:
        """A handle unit press held ``hold_us``, the device clock running."""
        self.fw.walker_event(handle, control, True, self.now_us)
        out = self.advance(hold_us)
        self.fw.walker_event(handle, control, False, self.now_us)
        return out

    def connect_and_arm(self, config: SafetyConfig | None = None) -> None:
        self.open_session()
        self.advance(1000)
        assert self.store(config or standard_config()) is NackCode.ACK, self.last_field
        assert self.cmd("Arm", armed=1) is NackCode.ACK, self.last_field

    def set(
        self, channel: int, current_ma: float, pw: int = 300, hz: float = 20
    ) -> NackCode | None:
        return self.cmd(
            "SetChannel", channel=channel, current_ma=current_ma, pulse_width_us=pw, frequency_hz=hz
        )

    def phase(self, phase: Phase) -> NackCode | None:
        return self.cmd("SetPhase", phase=int(phase))

    def stand(self, quads_ma: float = 160.0, gluteals_ma: float = 100.0) -> None:
        """Armed and configured to STANCE the way a careful host does it."""
        assert self.phase(Phase.STAND_UP) is NackCode.ACK, self.last_field
        for ch, level in ((1, quads_ma), (2, quads_ma), (5, gluteals_ma), (6, gluteals_ma)):
            assert self.set(ch, level) is NackCode.ACK, (ch, self.last_field)
        self.advance(300_000)
        assert self.phase(Phase.STANCE) is NackCode.ACK, self.last_field

    def output(self, channel: int) -> float:
        return round(self.fw.channels[channel].output_ma, 1)
