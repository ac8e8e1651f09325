"""A session key's tags from its CMAC set up once (hal/auth.py) are the
tags a fresh AES-CMAC gives, in both directions and from several threads at
once (the host's sender and receiver tag and verify with one key)."""

from __future__ import annotations

import random
import threading

from hal.auth import TAG_BYTES, SessionKey, aes_cmac, device_tag_input, tag_input


def reference_tag(message: bytes, key: bytes) -> int:
    return int.from_bytes(aes_cmac(key, message)[:TAG_BYTES], "little")


def cases(seed: int, n: int) -> list[tuple[int, bytes, int, int]]:
    rng = random.Random(seed)
    return [
        (rng.randrange(0x800), rng.randbytes(8), rng.randrange(256), rng.randrange(1 << 32))
        for _ in range(n)
    ]


def test_tags_are_a_fresh_cmac_of_the_same_input() -> None:
    rng = random.Random(1)
    key = SessionKey(rng.randbytes(16), rng.randrange(1 << 32))
    for frame_id, data, stream, freshness in cases(2, 300):
        host = tag_input(frame_id, data, key.session_id, stream, freshness)
        device = device_tag_input(key.session_id, frame_id, data, freshness)
        assert key.tag(frame_id, data, stream, freshness) == reference_tag(host, key.key)
        assert key.device_tag(frame_id, data, freshness) == reference_tag(device, key.key)
        tag = key.tag(frame_id, data, stream, freshness)
        assert key.verify(frame_id, data, stream, freshness, tag)
        assert not key.verify(frame_id, data, stream, freshness, tag ^ 1)


def test_one_key_tags_right_from_several_threads_at_once() -> None:
    key = SessionKey(bytes(range(16)), 0x1234_5678)
    wrong: list[int] = []

    def work(seed: int) -> None:
        for frame_id, data, stream, freshness in cases(seed, 500):
            expected = reference_tag(
                tag_input(frame_id, data, key.session_id, stream, freshness), key.key
            )
            if key.tag(frame_id, data, stream, freshness) != expected:
                wrong.append(seed)

    threads = [threading.Thread(target=work, args=(seed,)) for seed in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert wrong == []
