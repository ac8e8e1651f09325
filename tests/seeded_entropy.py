"""A reproducible random source (``hal.entropy.Entropy``) for the tests that
run in simulated time: the same seed and stream name give the same nonces
and challenges on every run, so a scenario's frames replay byte for byte.

Here, not in hal/: production code cannot reach it, so nothing outside the
tests can draw a session's randomness from a seed."""

from __future__ import annotations

import random


class SeededEntropy:
    """``stream``: which party draws (the device, each host): each gets a
    stream of its own, so one party drawing more (a retried Connect) does
    not shift what the others draw."""

    def __init__(self, seed: int, stream: str = "") -> None:
        # A str seed is hashed with SHA-512 (random.seed version 2), never
        # with hash(): the stream does not depend on PYTHONHASHSEED.
        self._random = random.Random(f"{seed}/{stream}")

    def randbits(self, n_bits: int) -> int:
        return self._random.getrandbits(n_bits)

    def token_bytes(self, n_bytes: int) -> bytes:
        return self._random.randbytes(n_bytes)
