"""The non-volatile store as the device uses it: the safety configuration
(region 0), the program slots (1..8, ``hal.program_image``), the selected
mode and slot, the e-stop latch; and the staged write a host makes with
StoreBegin / StoreWrite / StoreCommit (validated as a whole, a refused image
leaves the region as it was)."""

from __future__ import annotations

import contextlib
import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from hal.crc import crc32c
from hal.program_image import MAX_PROGRAM_BYTES, SLOT_COUNT, ProgramImage, listed_crc
from hal.program_image import from_bytes as image_from_bytes
from hal.program_image import problems as image_problems
from hal.protocol import (
    ConfigState,
    DeviceState,
    EStopSource,
    Mode,
    NackCode,
    NackField,
    Region,
    SlotState,
)
from hal.safety_config import (
    MAX_IMAGE_BYTES,
    ImageError,
    Problem,
    SafetyConfig,
    from_bytes,
    problems,
)
from sim.device.data import Signals, Tx
from sim.device.kernel import Nack
from sim.device.transitions import transition
from sim.nv_store import StoreHealth

if TYPE_CHECKING:
    from sim.device.firmware import Firmware

log = logging.getLogger(__name__)

# Where the device keeps its mode and selected slot (not writable by a host:
# the protocol's region field has 4 bits).
SELECTION_REGION = 16
# Where the device keeps its e-stop latch, so that a reset (watchdog,
# brown-out) or a power cycle does not forget a stop (issue 25, item 7): one
# byte 1 (latched) or 0, the source and whether the owner sent it. Anything
# else read there is taken as latched: a latch is never guessed away.
LATCH_REGION = 17


@dataclass
class Staging:
    region: int
    data: bytearray
    written: set[int] = field(default_factory=set)

    @property
    def chunks(self) -> int:
        return (len(self.data) + 3) // 4


class Slots:
    def __init__(self, fw: Firmware) -> None:
        self.fw = fw
        self.staging: Staging | None = None
        self.latch_unwritten = False  # latched, but the store has not taken it yet

    # -------------------------------------------------------- configuration
    def load_config(self) -> None:
        fw = self.fw
        fw.config, fw.config_why = None, ""
        if fw.store.health is StoreHealth.CORRUPT:
            fw.config_state, fw.config_why = ConfigState.CORRUPT, fw.store.why
        else:
            raw = fw.store.read(Region.SAFETY_CONFIG)
            if raw is None:
                fw.config_state = ConfigState.NONE
            else:
                self.adopt(raw)
        for ch in fw.channels.values():
            ch.safety = fw.config.channel(ch.channel) if fw.config is not None else None
        fw.status.safety_changed = True

    def adopt(self, raw: bytes) -> None:
        fw = self.fw
        try:
            config = from_bytes(raw)
        except ImageError as exc:
            version = exc.problem.field is NackField.IMAGE_VERSION
            fw.config_state = ConfigState.UNSUPPORTED_VERSION if version else ConfigState.INVALID
            fw.config_why = str(exc)
            return
        found = problems(config, fw.profile.channel_count, fw.profile.ranges.current.max_ma)
        if found:
            fw.config_state, fw.config_why = ConfigState.INVALID, str(found[0])
            return
        fw.config, fw.config_state = config, ConfigState.VALID

    def store_config(self, config: SafetyConfig, now_us: int) -> None:
        fw = self.fw
        fw.store.write(Region.SAFETY_CONFIG, config.to_bytes())
        self.load_config()
        for ch in fw.channels.values():
            ch.target_ma = min(ch.target_ma, ch.ceiling_ma)
            ch.output_ma = min(ch.output_ma, ch.ceiling_ma)
        fw.log_event(now_us, "config_stored", crc=config.crc())

    # ------------------------------------------------------- program slots
    def slot_image(self, slot: int) -> tuple[SlotState, ProgramImage | None, Problem | None]:
        """What slot ``slot`` holds, judged against the configuration stored now."""
        raw = self.fw.store.read(slot)
        if raw is None:
            return SlotState.EMPTY, None, None
        try:
            image = image_from_bytes(raw)
        except ImageError as exc:
            version = exc.problem.field is NackField.IMAGE_VERSION
            state = SlotState.UNSUPPORTED_VERSION if version else SlotState.CORRUPT
            return state, None, exc.problem
        found = self.image_problems(image)
        if found:
            return SlotState.INVALID, image, found[0]
        return SlotState.VALID, image, None

    def image_problems(self, image: ProgramImage) -> list[Problem]:
        fw = self.fw
        ranges = fw.profile.ranges
        return image_problems(
            image,
            fw.config if fw.config_state is ConfigState.VALID else None,
            fw.profile.channel_count,
            (ranges.pulse_width.min_us, ranges.pulse_width.max_us),
            (ranges.frequency.min_hz, ranges.frequency.max_hz),
        )

    def slot_frames(self, slot: int) -> list[Tx]:
        """What ListSlots reports of one slot."""
        fw = self.fw
        raw = fw.store.read(slot) or b""
        state, image, _ = self.slot_image(slot)
        version = raw[0] if raw else 0
        kind = raw[1] if len(raw) > 1 else 0
        out = [
            fw.seal(
                "SlotStatus",
                {
                    "slot": slot,
                    "state": int(state),
                    "kind": min(kind, 15),
                    "version": min(version, 15),
                    "image_crc": listed_crc(raw),
                },
            ),
            fw.seal(
                "SlotInfo",
                {
                    "slot": slot,
                    "size_bytes": min(len(raw), 4095),
                    "created_s": image.created_s if image is not None else 0,
                },
            ),
        ]
        name = image.core.name.encode("utf-8") if image is not None else b""
        name = name.ljust(20, b"\0")
        for part in range(4):
            chars = int.from_bytes(name[5 * part : 5 * part + 5], "little")
            out.append(fw.seal("SlotName", {"slot": slot, "part": part, "chars": chars}))
        return out

    # ------------------------------------------------- selection and latch
    def load_selection(self) -> None:
        """At power-on: back in the mode and slot last selected, DISARMED (the
        first run press arms), if that slot still fits the stored configuration."""
        raw = self.fw.store.read(SELECTION_REGION)
        if raw is None or len(raw) != 2 or raw[0] != Mode.LOCAL:
            return
        slot = raw[1]
        state, image, problem = (
            self.slot_image(slot)
            if 1 <= slot <= SLOT_COUNT
            else (
                SlotState.EMPTY,
                None,
                None,
            )
        )
        if state is not SlotState.VALID or image is None:
            self.fw.log_event(
                0, "local_selection_dropped", slot=slot, state=state.name, why=str(problem)
            )
            return
        self.fw.local.enter(slot, image, 0)

    def persist_selection(self) -> None:
        fw = self.fw
        slot = fw.executor.slot if fw.executor is not None else 0
        fw.store.write(SELECTION_REGION, bytes([int(fw.mode), slot]))

    def load_latch(self) -> None:
        fw = self.fw
        raw = fw.store.read(LATCH_REGION)
        if fw.store.health is StoreHealth.CORRUPT:
            # A store that cannot be read may hold a latch: never guessed
            # away. Latched, and written again as soon as the store takes it.
            raw, self.latch_unwritten = b"", True
        if raw is None or raw == b"\x00":
            return
        source, by_owner = EStopSource.UNSPECIFIED, False
        if len(raw) == 3 and raw[0] == 1:
            with contextlib.suppress(ValueError):
                source = EStopSource(raw[1])
            by_owner = raw[2] == 1
        transition(fw, DeviceState.ESTOP, 0, "latch kept")
        fw.estop_source, fw.estop_by_owner = source, by_owner
        if fw.executor is not None:
            fw.executor.core.armed = False
            fw.executor.core.emergency_stop(0.0, "e-stop latched before the restart")
        fw.log_event(0, "estop_latch_kept", source=source.name, by_owner=int(by_owner))

    def persist_latch(self, latched: bool) -> None:
        fw = self.fw
        record = (
            bytes([1, int(fw.estop_source) & 0xFF, int(fw.estop_by_owner)]) if latched else b"\x00"
        )
        try:
            fw.store.write(LATCH_REGION, record)
            self.latch_unwritten = False
        except OSError as exc:
            # The outputs are off already; a store that cannot be written is
            # reported (error flag), retried every tick while latched, and the
            # latch holds in memory meanwhile.
            fw.count("store_errors")
            if not self.latch_unwritten:
                log.error("e-stop latch not stored: %s", exc)
            self.latch_unwritten = latched

    def retry_latch(self) -> None:
        """A tick: a latch the store did not take is written again."""
        if self.latch_unwritten and self.fw.state is DeviceState.ESTOP:
            self.persist_latch(True)

    # ------------------------------------------------------ a staged write
    def region(self, s: Signals) -> int:
        region = int(s["region"])
        if not 0 <= region <= SLOT_COUNT:
            raise Nack(NackCode.STORE_ERROR, NackField.REGION)
        if self.fw.state is not DeviceState.DISARMED:
            # The configuration that guards a session never changes under it.
            raise Nack(NackCode.BAD_STATE, NackField.REGION)
        return region

    def begin(self, s: Signals) -> None:
        region = self.region(s)
        length = int(s["length_bytes"])
        limit = MAX_IMAGE_BYTES if region == Region.SAFETY_CONFIG else MAX_PROGRAM_BYTES
        if not 1 <= length <= limit:
            raise Nack(NackCode.STORE_ERROR, NackField.LENGTH)
        self.staging = Staging(region, bytearray(length))

    def staged(self, s: Signals) -> Staging:
        region = self.region(s)
        staging = self.staging
        if staging is None or staging.region != region:
            raise Nack(NackCode.STORE_ERROR, NackField.REGION)
        return staging

    def write(self, s: Signals) -> None:
        staging = self.staged(s)
        chunk = int(s["chunk"])
        if chunk >= staging.chunks:
            raise Nack(NackCode.STORE_ERROR, NackField.CHUNK)
        part = int(s["data"]).to_bytes(4, "little")
        start = chunk * 4
        end = min(start + 4, len(staging.data))
        staging.data[start:end] = part[: end - start]
        staging.written.add(chunk)

    def commit(self, s: Signals, now_us: int) -> None:
        fw = self.fw
        staging = self.staged(s)
        self.staging = None  # a failed commit leaves the store, and the staging, empty
        if len(staging.written) != staging.chunks:
            raise Nack(NackCode.STORE_ERROR, NackField.IMAGE_INCOMPLETE)
        image = bytes(staging.data)
        if crc32c(image) != int(s["image_crc"]):
            raise Nack(NackCode.STORE_ERROR, NackField.IMAGE_CRC)
        if staging.region != Region.SAFETY_CONFIG:
            self.commit_program(staging.region, image, now_us)
            return
        try:
            config = from_bytes(image)
        except ImageError as exc:
            raise Nack(NackCode.STORE_ERROR, exc.problem.field, exc.problem.channel) from None
        found = problems(config, fw.profile.channel_count, fw.profile.ranges.current.max_ma)
        if found:
            raise Nack(NackCode.STORE_ERROR, found[0].field, found[0].channel)
        self.store_config(config, now_us)

    def commit_program(self, slot: int, raw: bytes, now_us: int) -> None:
        """A program image, validated as a whole against the stored safety
        configuration; a refused one leaves the slot as it was."""
        try:
            image = image_from_bytes(raw)
        except ImageError as exc:
            raise Nack(NackCode.STORE_ERROR, exc.problem.field, exc.problem.channel) from None
        found = self.image_problems(image)
        if found:
            self.fw.log_event(now_us, "program_refused", slot=slot, why=str(found[0]))
            raise Nack(NackCode.STORE_ERROR, found[0].field, found[0].channel)
        self.fw.store.write(slot, raw)
        self.fw.log_event(
            now_us,
            "program_stored",
            slot=slot,
            program=image.core.name,
            kind=image.core.kind.label,
            crc=listed_crc(raw),
        )
