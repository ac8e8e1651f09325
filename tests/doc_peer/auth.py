"""docs/protocol.md "Authentication", as the page gives it: the session key
(SP 800-108 counter mode, PRF AES-128-CMAC, one block) and the 32-bit tag of
a bound frame, with the ``cryptography`` package's AES-CMAC."""

from __future__ import annotations

from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

# The virtual device's factory key (docs/protocol.md "Pairing").
VIRTUAL_DEVICE_KEY = bytes.fromhex("46455320766972747561 6c2064657631".replace(" ", ""))
STREAM_COMMANDS = 0
STREAM_HEARTBEATS = 1


def _cmac(key: bytes, message: bytes) -> bytes:
    mac = cmac.CMAC(algorithms.AES(key))
    mac.update(message)
    return mac.finalize()


def session_key(pairing_key: bytes, challenge: int, host_nonce: int) -> bytes:
    block = (
        b"\x00\x00\x00\x01"
        + b"FES3 session"
        + b"\x00"
        + challenge.to_bytes(4, "little")
        + host_nonce.to_bytes(8, "little")
        + b"\x00\x00\x00\x80"
    )
    return _cmac(pairing_key, block)


def tag(key: bytes, frame_id: int, message: bytes, session_id: int, stream: int, fresh: int) -> int:
    data = (
        b"FES3"
        + frame_id.to_bytes(2, "little")
        + message
        + session_id.to_bytes(4, "little")
        + bytes([stream])
        + (fresh & 0xFFFFFFFF).to_bytes(4, "little")
    )
    return int.from_bytes(_cmac(key, data)[:4], "little")
