"""Alive-counter / sequence checks, the same rule at both ends.

Counters are 8 bit. Against the last accepted value of the same stream, a
difference (mod 256) of 0 is a duplicate, 1..127 is new (gaps are losses,
which the sender's retry or the next periodic message covers), 128..255 is
stale (reordered or replayed) and dropped."""

from __future__ import annotations

from enum import Enum


class Verdict(Enum):
    NEW = "new"
    DUPLICATE = "duplicates"
    STALE = "stale"


def judge(last: int | None, counter: int) -> Verdict:
    if last is None:
        return Verdict.NEW
    delta = (counter - last) & 0xFF
    if delta == 0:
        return Verdict.DUPLICATE
    if delta < 128:
        return Verdict.NEW
    return Verdict.STALE


class CounterTracker:
    """Last accepted counter per stream key; ``accept`` updates it only on NEW."""

    def __init__(self) -> None:
        self._last: dict[object, int] = {}
        self.lost = 0  # frames missing between accepted ones (counter gaps)

    def accept(self, key: object, counter: int) -> Verdict:
        last = self._last.get(key)
        verdict = judge(last, counter)
        if verdict is Verdict.NEW:
            if last is not None:
                self.lost += ((counter - last) & 0xFF) - 1
            self._last[key] = counter
        return verdict

    def reset(self, key: object, counter: int | None = None) -> None:
        if counter is None:
            self._last.pop(key, None)
        else:
            self._last[key] = counter
