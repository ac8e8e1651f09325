from __future__ import annotations

import contextlib

from hypothesis import given
from hypothesis import strategies as st

from hal.cobs import CobsError, cobs_decode, cobs_encode
from hal.crc import crc8_autosar, crc32c


def test_crc_check_values() -> None:
    # The catalogue "check" values of both CRCs over b"123456789".
    assert crc32c(b"123456789") == 0xE3069283
    assert crc8_autosar(b"123456789") == 0xDF
    assert crc32c(b"") == 0
    assert crc8_autosar(b"") == 0x00


@given(st.binary(max_size=600))
def test_cobs_round_trip_and_no_zero(data: bytes) -> None:
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data
    assert len(encoded) <= len(data) + 1 + len(data) // 254


@given(st.binary(min_size=1, max_size=40))
def test_cobs_decode_never_crashes(data: bytes) -> None:
    with contextlib.suppress(CobsError):
        cobs_decode(data)


@given(st.binary(min_size=1, max_size=11), st.data())
def test_crc32c_detects_every_error_of_up_to_three_bits(body: bytes, data: st.DataObject) -> None:
    """HD >= 4 over the longest frame (88 bits) means every 1-3 bit error is caught."""
    nbits = len(body) * 8
    positions = data.draw(st.sets(st.integers(0, nbits - 1), min_size=1, max_size=min(3, nbits)))
    corrupted = bytearray(body)
    for pos in positions:
        corrupted[pos // 8] ^= 1 << (pos % 8)
    assert crc32c(bytes(corrupted)) != crc32c(body)


@given(st.binary(min_size=9, max_size=9), st.data())
def test_crc8_autosar_detects_every_error_of_up_to_three_bits(
    body: bytes, data: st.DataObject
) -> None:
    """Poly 0x2F has HD 4 up to 119 data bits; the E2E check covers 72."""
    positions = data.draw(st.sets(st.integers(0, 71), min_size=1, max_size=3))
    corrupted = bytearray(body)
    for pos in positions:
        corrupted[pos // 8] ^= 1 << (pos % 8)
    assert crc8_autosar(bytes(corrupted)) != crc8_autosar(body)
