"""The two CRCs of the link protocol, table driven.

* CRC-32C (Castagnoli, reflected poly 0x82F63B78) protects each serial frame.
  The longest serial frame body is 11 bytes (88 bits); Koopman's tables give
  CRC-32C a Hamming distance of at least 6 at that length (HD 4 would already
  meet the requirement; CRC-16/CCITT would too, but 32 bits make a random
  garbage run that happens to parse as a frame 65 536 times less likely).
* CRC-8/AUTOSAR (poly 0x2F, init 0xFF, xorout 0xFF) is the end-to-end check
  inside every catalog message, over the 16-bit data ID and payload bytes 1..7
  (72 bits). Poly 0x2F (Koopman 0x97) keeps HD 4 up to 119 data bits, which is
  why AUTOSAR E2E profiles use it and why we do not use the more common 0x07.
"""

from __future__ import annotations


def _table_reflected_32(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ poly if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


def _table_msb_8(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC32C_TABLE = _table_reflected_32(0x82F63B78)
_CRC8_AUTOSAR_TABLE = _table_msb_8(0x2F)


def crc32c(data: bytes | bytearray | memoryview) -> int:
    crc = 0xFFFFFFFF
    table = _CRC32C_TABLE
    for byte in data:
        crc = table[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def crc8_autosar(data: bytes | bytearray | memoryview) -> int:
    crc = 0xFF
    table = _CRC8_AUTOSAR_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ 0xFF
