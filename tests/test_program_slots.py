"""Program slots and local mode on the device (issue 18), driven with real
frames: images validated as a whole on commit (a bad one refused with the
field at fault, the slot keeping its old image), the slot listing, selecting
only while seated, what a host may still do in local mode, and the selection
surviving a restart."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from hal.crc import crc32c
from hal.program_image import (
    HEADER,
    MAX_PROGRAM_BYTES,
    TRAILER,
    from_bytes,
    problems,
)
from hal.protocol import (
    Control,
    DeviceState,
    ErrorFlag,
    Handle,
    Mode,
    NackCode,
    NackField,
    Phase,
    ProgramActivity,
    ResetReason,
    Role,
    SlotState,
)
from hal.safety_config import ImageError
from sim.firmware import Firmware
from sim.nv_store import FileStore
from tests.firmware_driver import Driver
from tests.local_fixtures import (
    CREATED_S,
    HARDWARE,
    config_for,
    image_of,
    local_driver,
    stored_driver,
)

WALK = image_of("standard-walk")


def resealed(data: bytes | bytearray) -> bytes:
    """``data`` with its own CRC trailer made right again (a well-formed image
    whose content is at fault)."""
    body = bytes(data[: -TRAILER.size])
    return body + TRAILER.pack(crc32c(body))


def slot_bytes(d: Driver, slot: int) -> bytes | None:
    return d.fw.store.read(slot)


def frames(d: Driver, out: list, name: str) -> list[dict[str, float | int]]:  # type: ignore[type-arg]
    return [dict(t.signals) for t in out if t.name == name]


# ------------------------------------------------------------------ images
def test_an_image_round_trips_and_fits_the_patient_it_was_compiled_for() -> None:
    data = WALK.to_bytes()
    assert len(data) == MAX_PROGRAM_BYTES == HEADER.size + 8 * 6 + 4
    assert from_bytes(data) == WALK
    assert problems(WALK, config_for(), 6) == []
    for name in ("stand-with-rests", "sit-quadriceps"):
        image = image_of(name)
        assert from_bytes(image.to_bytes()) == image
        assert problems(image, config_for(name), 6) == []


def test_a_good_image_is_stored_and_listed() -> None:
    d = stored_driver()
    assert d.store_bytes(3, WALK.to_bytes()) is NackCode.ACK
    assert slot_bytes(d, 3) == WALK.to_bytes()
    out = d.send(d.frame("ListSlots", {"slot": 0}))
    assert d.code(out) is NackCode.ACK and out[0].name == "CommandAck", "the ack first"
    status = {int(s["slot"]): s for s in frames(d, out, "SlotStatus")}
    info = {int(s["slot"]): s for s in frames(d, out, "SlotInfo")}
    names = frames(d, out, "SlotName")
    assert sorted(status) == list(range(1, 9)) and len(names) == 8 * 4
    assert status[3] == {
        "slot": 3,
        "state": SlotState.VALID,
        "kind": 1,
        "version": 1,
        "image_crc": WALK.crc(),
    }
    assert info[3] == {"slot": 3, "size_bytes": MAX_PROGRAM_BYTES, "created_s": CREATED_S}
    parts = sorted((int(n["part"]), int(n["chars"])) for n in names if n["slot"] == 3)
    raw = b"".join(chars.to_bytes(5, "little") for _, chars in parts)
    assert raw.rstrip(b"\0").decode() == "standard-walk"
    assert status[1]["state"] == SlotState.EMPTY and info[1]["size_bytes"] == 0


def bad_images() -> list[tuple[str, bytes, NackField, int]]:
    """(what, image bytes, NACK detail, detail channel)."""
    good = bytearray(WALK.to_bytes())
    corrupt = bytearray(good)
    corrupt[40] ^= 0x01  # a bit flipped in the repeat period, the trailer not updated
    wrong_version = bytearray(good)
    wrong_version[0] = 2
    too_high = replace(
        WALK,
        channels=tuple(
            replace(ch, level_ma=230.0) if ch.channel == 1 else ch for ch in WALK.channels
        ),
    )
    wrong_role = replace(
        WALK,
        channels=tuple(
            replace(ch, role=Role.PERONEAL_L) if ch.channel == 5 else ch for ch in WALK.channels
        ),
    )
    long_swing = replace(WALK, core=replace(WALK.core, swing_s=1.6))
    quick_sit = replace(WALK, core=replace(WALK.core, sit_down_ramp_s=1.0))
    low_stance = replace(
        WALK,
        channels=tuple(
            replace(ch, level_ma=50.0) if ch.channel == 2 else ch for ch in WALK.channels
        ),
    )
    return [
        ("corrupt", bytes(corrupt), NackField.IMAGE_CRC, 0),
        ("wrong version", resealed(wrong_version), NackField.IMAGE_VERSION, 0),
        ("above a ceiling", too_high.to_bytes(), NackField.CEILING, 1),
        ("role not the stored one", wrong_role.to_bytes(), NackField.ROLE, 5),
        ("swing longer than stored", long_swing.to_bytes(), NackField.MAX_SWING, 0),
        ("sit-down quicker than stored", quick_sit.to_bytes(), NackField.MIN_SIT_DOWN, 0),
        ("stance below the minimum", low_stance.to_bytes(), NackField.STANCE_MIN, 2),
        ("a short length", resealed(good[:60] + good[-4:]), NackField.LENGTH, 0),
    ]


@pytest.mark.parametrize(
    ("what", "data", "field", "channel"),
    bad_images(),
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_bad_images_are_refused_and_the_slot_keeps_its_old_image(
    what: str, data: bytes, field: NackField, channel: int
) -> None:
    d = stored_driver("standard-walk")
    before = slot_bytes(d, 1)
    assert d.store_bytes(1, data) is NackCode.STORE_ERROR, what
    assert (d.last_field, d.last_channel) == (field, channel), what
    assert slot_bytes(d, 1) == before, "the old image is kept"
    out = d.send(d.frame("ListSlots", {"slot": 1}))
    status = frames(d, out, "SlotStatus")[0]
    assert status["image_crc"] == WALK.crc() and status["state"] == SlotState.VALID


def test_half_sent_wrong_crc_and_oversized_images_are_refused() -> None:
    d = stored_driver("standard-walk")
    before = slot_bytes(d, 1)
    data = image_of("stand-with-rests").to_bytes()
    assert d.cmd("StoreBegin", region=1, length_bytes=len(data)) is NackCode.ACK
    for chunk in range(10):  # of 31
        word = int.from_bytes(data[4 * chunk : 4 * chunk + 4], "little")
        assert d.cmd("StoreWrite", region=1, chunk=chunk, data=word) is NackCode.ACK
    assert d.cmd("StoreCommit", region=1, image_crc=crc32c(data)) is NackCode.STORE_ERROR
    assert d.last_field is NackField.IMAGE_INCOMPLETE
    assert d.store_bytes(1, data, crc=crc32c(data) ^ 1) is NackCode.STORE_ERROR
    assert d.last_field is NackField.IMAGE_CRC
    assert d.cmd("StoreBegin", region=1, length_bytes=MAX_PROGRAM_BYTES + 1) is NackCode.STORE_ERROR
    assert d.last_field is NackField.LENGTH
    assert d.cmd("StoreBegin", region=9, length_bytes=8) is NackCode.STORE_ERROR
    assert d.last_field is NackField.REGION
    assert slot_bytes(d, 1) == before


def test_an_image_needs_a_stored_configuration() -> None:
    d = Driver(HARDWARE)
    d.open_session()
    assert d.store_bytes(1, WALK.to_bytes()) is NackCode.STORE_ERROR
    assert d.last_field is NackField.STORE and slot_bytes(d, 1) is None


def test_slots_are_written_only_disarmed() -> None:
    d = stored_driver()
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    assert d.cmd("StoreBegin", region=2, length_bytes=124) is NackCode.BAD_STATE
    assert d.last_field is NackField.REGION


def test_a_truncated_image_is_not_an_image() -> None:
    with pytest.raises(ImageError, match="too short"):
        from_bytes(WALK.to_bytes()[:20])


# --------------------------------------------------------------- selecting
def test_select_local_arms_seated_and_the_run_button_stands() -> None:
    d = local_driver("standard-walk")
    fw = d.fw
    assert (fw.mode, fw.state, fw.phase) == (Mode.LOCAL, DeviceState.ARMED, Phase.STANDBY)
    assert fw.error_flags() & ErrorFlag.LOCAL_MODE
    d.walker(Handle.RIGHT, Control.RUN)
    d.advance(2_100_000)
    assert fw.phase is Phase.STANCE and d.output(1) == 160 and d.output(5) == 100


@pytest.mark.parametrize("phase", [Phase.STAND_UP, Phase.STANCE])
def test_switching_modes_while_standing_is_refused_with_the_reason(phase: Phase) -> None:
    d = local_driver("standard-walk")
    d.walker(Handle.RIGHT, Control.RUN)
    if phase is Phase.STANCE:
        d.advance(2_100_000)
    assert d.fw.phase is phase
    assert d.select(0, local=False) is NackCode.PHASE_RULE and d.last_field is NackField.PHASE
    assert d.select(1) is NackCode.PHASE_RULE
    assert d.fw.mode is Mode.LOCAL and d.fw.phase is phase, "nothing changed"


def test_switching_to_local_while_standing_in_remote_mode_is_refused() -> None:
    d = stored_driver("standard-walk")
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    d.stand()
    assert d.select(1) is NackCode.PHASE_RULE and d.last_field is NackField.PHASE
    assert d.fw.mode is Mode.REMOTE and d.fw.phase is Phase.STANCE


def test_selecting_during_a_seated_exercise_is_refused_until_it_is_off() -> None:
    d = local_driver("sit-quadriceps")
    d.walker(Handle.RIGHT, Control.RUN)
    d.advance(1_000_000)
    assert d.output(1) > 0 and d.fw.phase is Phase.STANDBY
    assert d.select(0, local=False) is NackCode.PHASE_RULE
    assert d.last_field is NackField.CURRENT and d.last_channel == 1


def test_other_select_refusals_name_their_reason() -> None:
    d = stored_driver("standard-walk")
    assert d.select(2) is NackCode.STORE_ERROR and d.last_field is NackField.SLOT
    assert d.select(0) is NackCode.BAD_VALUE and d.last_field is NackField.SLOT
    # A ceiling lowered below the programme's level: the image no longer fits.
    assert d.cmd("SetCeiling", channel=1, ceiling_ma=150) is NackCode.ACK
    assert d.select(1) is NackCode.STORE_ERROR
    assert (d.last_field, d.last_channel) == (NackField.CEILING, 1)
    out = d.send(d.frame("ListSlots", {"slot": 1}))
    assert frames(d, out, "SlotStatus")[0]["state"] == SlotState.INVALID
    d.send(d.frame("EmergencyStop", {"source": 1}, 0, None))
    assert d.select(1) is NackCode.ESTOP_LATCHED and d.last_field is NackField.MODE


def test_back_to_remote_seated_disarms_and_the_host_drives_again() -> None:
    d = local_driver("standard-walk")
    assert d.select(0, local=False) is NackCode.ACK
    assert (d.fw.mode, d.fw.state, d.fw.executor) == (Mode.REMOTE, DeviceState.DISARMED, None)
    assert d.cmd("Arm", armed=1) is NackCode.ACK
    assert d.set(3, 50, 200) is NackCode.ACK


# -------------------------------------------------------- a host in local mode
def test_in_local_mode_a_host_monitors_and_stops_but_does_not_drive() -> None:
    d = local_driver("standard-walk")
    refused = {
        "SetChannel": {"channel": 1, "current_ma": 100, "pulse_width_us": 300, "frequency_hz": 20},
        "SetCeiling": {"channel": 1, "ceiling_ma": 100},
        "SetSequence": {"channel": 1, "offset_us": 0},
        "Arm": {"armed": 0},
        "SetPhase": {"phase": int(Phase.STAND_UP)},
        "StoreBegin": {"region": 0, "length_bytes": 108},
    }
    for name, signals in refused.items():
        assert d.cmd(name, **signals) is NackCode.LOCAL_MODE, name
        assert d.last_field is NackField.MESSAGE
    assert d.cmd("ListSlots", slot=1) is NackCode.ACK
    out = d.advance(200_000)
    program = frames(d, out, "ProgramStatus")
    assert program and program[-1]["mode"] == Mode.LOCAL and program[-1]["slot"] == 1
    assert program[-1]["activity"] == ProgramActivity.READY
    d.walker(Handle.RIGHT, Control.RUN)
    d.advance(2_100_000)
    d.send(d.frame("EmergencyStop", {"source": 1}, 0))
    assert d.fw.state is DeviceState.ESTOP and d.output(1) == 0
    assert d.cmd("ResetEmergencyStop", confirm=0x5A) is NackCode.ACK
    assert (d.fw.state, d.fw.mode) == (DeviceState.DISARMED, Mode.LOCAL)


def test_a_lost_host_changes_nothing_in_local_mode() -> None:
    d = local_driver("standard-walk")
    d.walker(Handle.RIGHT, Control.RUN)
    d.advance(2_100_000)
    levels = [d.output(c) for c in range(1, 7)]
    d.advance(1_000_000, heartbeat_every_us=None)  # the host is gone
    assert d.fw.session is None and d.fw.counts["host_link_lost"] == 1
    assert d.fw.state is DeviceState.ARMED and d.fw.phase is Phase.STANCE
    assert [d.output(c) for c in range(1, 7)] == levels, "no fallback: nothing changed"
    d.walker(Handle.LEFT, Control.SWING)
    assert d.fw.phase is Phase.SWING_LEFT, "the patient walks on"
    assert any(e.event == "local_mode_unaffected" for e in d.fw.log)


def test_after_an_estop_reset_the_first_run_press_arms_and_the_second_stands() -> None:
    d = local_driver("standard-walk")
    d.walker(Handle.RIGHT, Control.SWING)
    d.walker(Handle.LEFT, Control.SWING)  # the chord: the walker's e-stop
    assert d.fw.state is DeviceState.ESTOP
    assert d.cmd("ResetEmergencyStop", confirm=0x5A) is NackCode.ACK
    d.walker(Handle.RIGHT, Control.RUN)
    assert d.fw.state is DeviceState.ARMED and d.fw.phase is Phase.STANDBY
    d.advance(300_000)
    d.walker(Handle.RIGHT, Control.RUN)
    assert d.fw.phase is Phase.STAND_UP


def test_the_selection_survives_a_restart_and_comes_up_disarmed(tmp_path: Path) -> None:
    path = tmp_path / "store.bin"
    d = Driver(HARDWARE, FileStore(path))
    d.open_session()
    assert d.store(config_for()) is NackCode.ACK
    assert d.store_bytes(2, WALK.to_bytes()) is NackCode.ACK
    assert d.select(2) is NackCode.ACK
    fw = Firmware(HARDWARE, FileStore(path), reset_reason=ResetReason.WATCHDOG)
    assert (fw.mode, fw.state, fw.phase) == (Mode.LOCAL, DeviceState.DISARMED, Phase.STANDBY)
    assert fw.executor is not None and fw.executor.slot == 2
    fw.walker_event(Handle.RIGHT, Control.RUN, True, 10_000)
    fw.tick(20_000)
    assert fw.state is DeviceState.ARMED and fw.phase is Phase.STANDBY, "armed, not standing"
    # A configuration the image no longer fits: the device comes up remote.
    d2 = Driver(HARDWARE, FileStore(path))
    d2.open_session()
    assert d2.select(0, local=False) is NackCode.ACK
    assert d2.select(2) is NackCode.ACK
    store = FileStore(path)
    low = config_for().with_ceiling(1, 150.0)
    store.write(0, low.to_bytes())
    fw = Firmware(HARDWARE, store)
    assert fw.mode is Mode.REMOTE and fw.executor is None
    assert any(e.event == "local_selection_dropped" for e in fw.log)
