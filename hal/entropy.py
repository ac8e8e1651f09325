"""Where the protocol's random numbers come from: the host's session nonce
and the device's challenge (hal/auth.py, sim/device/session.py).

One injectable source, as the clock is one (hal/link_clock.py): the OS's
CSPRNG (``secrets``) unless a simulated-time test injects a seeded one, so
that a scenario replays byte for byte (a nonce travels in Connect and
SessionOpen, a challenge is the session id every bound frame is sealed
for, and both go into the session key behind every tag: with fresh ones
each run, frame bytes, COBS lengths and line timing change from run to
run). Production code never passes a source: every default is
``SYSTEM_ENTROPY``. Pairing keys do not come from here at all
(``hal.auth.new_pairing_key`` reads ``secrets`` itself): nothing may make a
key reproducible."""

from __future__ import annotations

import secrets
from typing import Protocol


class Entropy(Protocol):
    def randbits(self, n_bits: int) -> int:
        """A uniform integer of ``n_bits`` bits (0 <= value < 2**n_bits)."""
        ...

    def token_bytes(self, n_bytes: int) -> bytes: ...


class SystemEntropy:
    """The OS's CSPRNG, through ``secrets``: the only source outside tests."""

    def randbits(self, n_bits: int) -> int:
        return secrets.randbits(n_bits)

    def token_bytes(self, n_bytes: int) -> bytes:
        return secrets.token_bytes(n_bytes)


SYSTEM_ENTROPY: Entropy = SystemEntropy()
