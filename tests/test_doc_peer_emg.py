"""docs/protocol.md "EMG batches" by the doc peer (tests/doc_peer/emg_batches.py,
written from the page alone): the page's worked batch, byte for byte, and
the virtual firmware's own EMG read by the page's host rule, every frame
once, in order, and nothing a forger adds."""

from __future__ import annotations

from tests.doc_peer.auth import session_key
from tests.doc_peer.codec import encode_frame
from tests.doc_peer.e2e import seal
from tests.doc_peer.emg_batches import (
    DEVICE_AUTH_ID,
    EMG_ID,
    BatchReader,
    batch_tag,
    batch_tag_input,
    tag_of,
)
from tests.emg_rig import EmgRig

WORKED_KEY = bytes(range(16))
WORKED_SESSION = 0xC0FFEE42
WORKED_NONCE = 0x0123456789AB1234


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# The page's worked batch ("The worked batch"), copied from the page.
BATCH = [
    h("71 05 51 00 78 00 dd ff"),
    h("23 06 61 00 57 00 f0 00"),
    h("ae 07 71 00 ff ff 00 80"),
]
AUTH = h("79 07 00 06 da b4 95 58")


def test_worked_emg_batch_bytes() -> None:
    key = session_key(WORKED_KEY, WORKED_SESSION, WORKED_NONCE)
    for k, message in enumerate(BATCH):
        # channel 1, sample indices 10, 12, 14 ("sample_index" bits 19-31)
        word = int.from_bytes(message, "little")
        assert (word >> 16) & 0x7 == 1 and (word >> 19) & 0x1FFF == 10 + 2 * k
        assert seal(EMG_ID, word, 261 + k, WORKED_SESSION) == message
    assert encode_frame(EMG_ID, BATCH[0]) == h(
        "00 01 06 06 08 71 05 51 02 78 07 dd ff 37 be ed a1 00"
    )
    assert batch_tag_input(WORKED_SESSION, EMG_ID, BATCH, 263) == h(
        "46 45 53 62 42 ee ff c0 00 06 03 71 05 51 00 78 00 dd ff 23 06 61 00 57 00 f0 00"
        " ae 07 71 00 ff ff 00 80 07 01 00 00"
    )
    value = batch_tag(key, WORKED_SESSION, BATCH, 263)
    assert value == 0x5895B4DA
    assert tag_of(AUTH) == (EMG_ID, value) and AUTH[1] == BATCH[-1][1]
    assert encode_frame(DEVICE_AUTH_ID, AUTH) == h(
        "00 02 f6 04 08 79 07 0a 06 da b4 95 58 b7 e0 8f 97 00"
    )
    reader = BatchReader(key, WORKED_SESSION, last=260)
    for message in BATCH:
        reader.frame(message)
    assert reader.tag(AUTH) == [(261 + k, m) for k, m in enumerate(BATCH)]
    # One byte of the batch otherwise, and the page's rule reads none of it.
    reader = BatchReader(key, WORKED_SESSION, last=260)
    for message in (BATCH[0], BATCH[1][:7] + b"\x01", BATCH[2]):
        reader.frame(message)
    assert reader.tag(AUTH) == []


def test_the_page_s_rule_reads_the_firmware_s_emg_and_nothing_forged() -> None:
    rig = EmgRig()
    key = rig.open()
    rig.stream(0b11, 2500)
    wire = rig.run(300_000)
    reader = BatchReader(key.key, key.session_id)
    read: list[tuple[int, bytes]] = []
    sent: list[bytes] = []
    for t in wire:
        fid, data = t.frame
        if fid == EMG_ID:
            sent.append(data)
            reader.frame(data)
            # A forger's copy with one sample changed and its CRC right.
            forged = seal(
                EMG_ID, int.from_bytes(data, "little") ^ (1 << 40), len(sent) - 1, key.session_id
            )
            if len(sent) % 50 == 0:
                reader.frame(forged)
        elif fid == DEVICE_AUTH_ID and tag_of(data)[0] == EMG_ID:
            read.extend(reader.tag(data))
    assert len(read) > 500
    # Every frame read is one the device sent, at its own place in the stream.
    assert all(sent[fresh] == data for fresh, data in read)
    freshness = [fresh for fresh, _ in read]
    assert freshness == sorted(set(freshness))
    # The batches a forged frame went into are lost whole; the rest are read.
    assert len(sent) - len(read) <= (len(sent) // 50 + 1) * 8 + 8
