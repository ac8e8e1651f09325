"""Protocol 3's authentication, the same code at both ends: the session key
derived from the pairing key, and the AES-128-CMAC tag every bound host
frame carries in the Authenticator frame that follows it.

Why a MAC: protocol 2 bound frames with a CRC-8 over an implicit freshness,
and a CRC is linear: frames of one epoch verified again hundreds of epochs
later, every frame of one session verified in one epoch of any other, and a
node that saw one status could forge the owner's commands (issue 28). A CMAC
under a key only the paired host and the device hold closes all of it.

* **Session key** (NIST SP 800-108 KDF in counter mode, PRF AES-CMAC; the
  ``cryptography`` package's ``KBKDFCMAC``): ``K_s = KDF(K_pair, label
  "FES3 session", context challenge:u32le | host_nonce:u64le)``. The
  challenge is the device's (random, single use); the 64-bit host nonce is
  the host's, so neither end alone picks the key, and a node that saw only
  the challenge (or the whole handshake) has no key without ``K_pair``.
* **Tag**: ``CMAC(K_s, "FES3" | frame_id:u16le | the 8 message bytes |
  session_id:u32le | stream:u8 | freshness:u32le)`` truncated to its first
  32 bits (AUTOSAR SecOC truncates the same way). The freshness is the full
  32-bit value the receiver rebuilt, not the 8 bits that travel, so a frame
  recorded any number of epochs (or sessions) ago fails. The CRC-8 stays: it
  finds transmission errors before any crypto runs.

* **Device tag** (device to host): ``CMAC(K_s, "FESd" | session_id:u32le |
  frame_id:u16le | the 8 message bytes | freshness:u32le)`` truncated to 32
  bits, in the DeviceAuthenticator frame after it. Its own domain ("FESd",
  not "FES3") and field order, so a host frame's tag never verifies as a
  device frame's, nor the other way round (a node cannot reflect the
  owner's tags back to it). The device frame's freshness stream is its
  frame id, which the input already holds.

* **EMG batch tag** (device to host, hal/emg_tags.py): one tag per batch of
  up to 8 EmgSamples frames, ``CMAC(K_s, "FESb" | session_id:u32le |
  frame_id:u16le | count:u8 | the count frames' 8 bytes, in order |
  freshness of the last:u32le)`` truncated to 32 bits, in one
  DeviceAuthenticator after the batch. A domain of its own again: a batch
  of one never verifies as that frame's device tag.

The tag travels in its own frame on every transport (serial, TCP, CAN), so a
message stays 8 bytes everywhere; docs/protocol.md "Authentication" gives the
latency cost."""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field

from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.kdf.kbkdf import KBKDFCMAC, CounterLocation, Mode

from hal.entropy import SYSTEM_ENTROPY, Entropy
from hal.errors import HalError

KEY_BYTES = 16
TAG_BYTES = 4
TAG_BITS = 8 * TAG_BYTES
HOST_NONCE_BITS = 64
# Connect carries the nonce's low 16 bits (protocol 2's host_nonce), SessionOpen the rest.
CONNECT_NONCE_BITS = 16
SESSION_LABEL = b"FES3 session"
TAG_DOMAIN = b"FES3"
DEVICE_TAG_DOMAIN = b"FESd"
BATCH_TAG_DOMAIN = b"FESb"
KEY_CHECK_LABEL = b"FES3 key check"
# Tag stream numbers (the freshness streams of the host's bound frames).
STREAM_COMMANDS = 0
STREAM_HEARTBEATS = 1
# The virtual stimulator's factory-provisioned key. A simulated device only:
# the host writes it into its data folder for ``sim:`` addresses, so the
# demo, the console and the tests pair with no human; a real device's key
# only ever comes from ``fes pair`` (docs/threat-model.md).
VIRTUAL_DEVICE_KEY = bytes.fromhex("464553207669727475616c2064657631")


class AuthError(HalError, ValueError):
    """A key of the wrong size."""


def check_key(key: bytes) -> bytes:
    if len(key) != KEY_BYTES:
        raise AuthError(f"a pairing key is {KEY_BYTES} bytes, not {len(key)}")
    return bytes(key)


def new_pairing_key() -> bytes:
    # Always the OS's CSPRNG, never an injected source (hal/entropy.py).
    return secrets.token_bytes(KEY_BYTES)


def new_host_nonce(entropy: Entropy = SYSTEM_ENTROPY) -> int:
    return entropy.randbits(HOST_NONCE_BITS)


def aes_cmac(key: bytes, message: bytes) -> bytes:
    mac = cmac.CMAC(algorithms.AES(key))
    mac.update(message)
    return mac.finalize()


def key_check_value(key: bytes) -> int:
    """32 bits that prove both ends hold the same key without showing it
    (pairing's commit)."""
    return int.from_bytes(aes_cmac(check_key(key), KEY_CHECK_LABEL)[:4], "little")


def derive_session_key(pairing_key: bytes, challenge: int, host_nonce: int) -> bytes:
    context = (challenge & 0xFFFFFFFF).to_bytes(4, "little") + (
        host_nonce & ((1 << HOST_NONCE_BITS) - 1)
    ).to_bytes(8, "little")
    kdf = KBKDFCMAC(
        algorithm=algorithms.AES,
        mode=Mode.CounterMode,
        length=KEY_BYTES,
        rlen=4,
        llen=4,
        location=CounterLocation.BeforeFixed,
        label=SESSION_LABEL,
        context=context,
        fixed=None,
    )
    return kdf.derive(check_key(pairing_key))


def tag_input(frame_id: int, data: bytes, session_id: int, stream: int, freshness: int) -> bytes:
    return (
        TAG_DOMAIN
        + (frame_id & 0xFFFF).to_bytes(2, "little")
        + bytes(data)
        + (session_id & 0xFFFFFFFF).to_bytes(4, "little")
        + bytes([stream & 0xFF])
        + (freshness & 0xFFFFFFFF).to_bytes(4, "little")
    )


def device_tag_input(session_id: int, frame_id: int, data: bytes, freshness: int) -> bytes:
    return (
        DEVICE_TAG_DOMAIN
        + (session_id & 0xFFFFFFFF).to_bytes(4, "little")
        + (frame_id & 0xFFFF).to_bytes(2, "little")
        + bytes(data)
        + (freshness & 0xFFFFFFFF).to_bytes(4, "little")
    )


def batch_tag_input(
    session_id: int, frame_id: int, frames: tuple[bytes, ...], last_freshness: int
) -> bytes:
    return (
        BATCH_TAG_DOMAIN
        + (session_id & 0xFFFFFFFF).to_bytes(4, "little")
        + (frame_id & 0xFFFF).to_bytes(2, "little")
        + bytes([len(frames) & 0xFF])
        + b"".join(bytes(f) for f in frames)
        + (last_freshness & 0xFFFFFFFF).to_bytes(4, "little")
    )


@dataclass(frozen=True)
class SessionKey:
    """One session's key and id: computes and checks the tags of its frames."""

    key: bytes
    session_id: int
    # The key's CMAC set up once (its AES key schedule and context): each
    # tag copies it, 0.5 us instead of 11 us for a new one, on every bound
    # frame of both directions (bench/walker_latency.py --trace).
    _keyed: cmac.CMAC = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_keyed", cmac.CMAC(algorithms.AES(self.key)))

    def _cmac(self, message: bytes) -> bytes:
        mac = self._keyed.copy()
        mac.update(message)
        return mac.finalize()

    @classmethod
    def derive(cls, pairing_key: bytes, challenge: int, host_nonce: int) -> SessionKey:
        return cls(derive_session_key(pairing_key, challenge, host_nonce), challenge)

    def tag(self, frame_id: int, data: bytes, stream: int, freshness: int) -> int:
        mac = self._cmac(tag_input(frame_id, data, self.session_id, stream, freshness))
        return int.from_bytes(mac[:TAG_BYTES], "little")

    def verify(self, frame_id: int, data: bytes, stream: int, freshness: int, tag: int) -> bool:
        # Constant time: a forger learns nothing from how long a wrong tag took.
        return secrets.compare_digest(
            self.tag(frame_id, data, stream, freshness).to_bytes(4, "little"),
            (tag & 0xFFFFFFFF).to_bytes(4, "little"),
        )

    def device_tag(self, frame_id: int, data: bytes, freshness: int) -> int:
        """The tag of a bound frame the device sends (its own direction)."""
        mac = self._cmac(device_tag_input(self.session_id, frame_id, data, freshness))
        return int.from_bytes(mac[:TAG_BYTES], "little")

    def verify_device(self, frame_id: int, data: bytes, freshness: int, tag: int) -> bool:
        return secrets.compare_digest(
            self.device_tag(frame_id, data, freshness).to_bytes(4, "little"),
            (tag & 0xFFFFFFFF).to_bytes(4, "little"),
        )

    def batch_tag(self, frame_id: int, frames: tuple[bytes, ...], last_freshness: int) -> int:
        """The tag of a batch of frames of one id the device sends (EMG)."""
        mac = aes_cmac(self.key, batch_tag_input(self.session_id, frame_id, frames, last_freshness))
        return int.from_bytes(mac[:TAG_BYTES], "little")

    def verify_batch(
        self, frame_id: int, frames: tuple[bytes, ...], last_freshness: int, tag: int
    ) -> bool:
        return secrets.compare_digest(
            self.batch_tag(frame_id, frames, last_freshness).to_bytes(4, "little"),
            (tag & 0xFFFFFFFF).to_bytes(4, "little"),
        )


def split_nonce(host_nonce: int) -> tuple[int, int]:
    """(Connect.host_nonce, SessionOpen.host_nonce_hi) of a 64-bit nonce."""
    return host_nonce & 0xFFFF, host_nonce >> CONNECT_NONCE_BITS


def join_nonce(low16: int, high48: int) -> int:
    return (high48 << CONNECT_NONCE_BITS) | (low16 & 0xFFFF)
