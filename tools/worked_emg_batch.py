"""docs/protocol.md's worked EMG batch ("EMG batches"), made by the product's
own code: three EmgSamples of the worked session (channel 1, sample indices
10, 12, 14, freshness 261-263 of the EmgSamples stream) closed by the end of
the stream, the batch's tag input and its DeviceAuthenticator, on serial,
CAN and SLCAN.

    python tools/worked_emg_batch.py     print the block the page holds

tests/test_protocol_doc.py checks the page's block against this output (the
product), tests/test_doc_peer_emg.py against the doc peer (the page alone)."""

from __future__ import annotations

from hal.auth import SessionKey, batch_tag_input
from hal.catalog import load_catalog
from hal.e2e import seal
from hal.framing import encode_frame

PAIRING_KEY = bytes(range(16))
SESSION = 0xC0FFEE42
HOST_NONCE = 0x0123456789AB1234
FIRST_FRESHNESS = 261
# (channel, sample_index, sample0, sample1): the last sample clipped (invalid)
SAMPLES = ((1, 10, 120, -35), (1, 12, 87, 240), (1, 14, -1, -32768))


def frames() -> list[bytes]:
    catalog = load_catalog()
    out = []
    for k, (channel, index, s0, s1) in enumerate(SAMPLES):
        fid, packed = catalog.pack(
            "EmgSamples", {"channel": channel, "sample_index": index, "sample0": s0, "sample1": s1}
        )
        out.append(seal(fid, packed, FIRST_FRESHNESS + k, SESSION))
    return out


def block() -> str:
    catalog = load_catalog()
    emg_id = catalog.frame_id("EmgSamples")
    tag_id = catalog.frame_id("DeviceAuthenticator")
    key = SessionKey.derive(PAIRING_KEY, SESSION, HOST_NONCE)
    batch = frames()
    last = FIRST_FRESHNESS + len(batch) - 1
    tag = key.batch_tag(emg_id, tuple(batch), last)
    _, packed = catalog.pack("DeviceAuthenticator", {"tagged_id": emg_id, "tag": tag})
    auth = seal(tag_id, packed, batch[-1][1])
    lines = []
    for k, data in enumerate(batch):
        fresh = FIRST_FRESHNESS + k
        lines.append(f"EmgSamples {k + 1}     : {data.hex(' ')}      (freshness {fresh})")
        lines.append(f"  serial         : {encode_frame(emg_id, data).hex(' ')}")
    tag_in = batch_tag_input(SESSION, emg_id, tuple(batch), last).hex(" ")
    lines.append(f"batch tag input  : {tag_in}")
    lines.append(f"DeviceAuthenticator : {auth.hex(' ')}      (tag 0x{tag:08X})")
    lines.append(f"  serial         : {encode_frame(tag_id, auth).hex(' ')}")
    lines.append(f"  CAN            : id 0x{tag_id:03X}, DLC 8, {auth.hex(' ')}")
    lines.append(f"  SLCAN (to host): t{tag_id:03X}8{auth.hex().upper()}\\r")
    return "\n".join(lines)


if __name__ == "__main__":
    print(block())
