"""One simulated clock for the tests that inject one: monotonic
nanoseconds, moved only by the test. The link (``HostLink(clock=...)``) and
the device runner (``DeviceRunner(clock_ns=...)``) call it for ns; a guard's
log (``GuardLog(clock_s=...)``) takes ``seconds``."""

from __future__ import annotations


class SimClock:
    def __init__(self, start_ns: int = 0) -> None:
        self.now_ns = start_ns

    def __call__(self) -> int:
        return self.now_ns

    def seconds(self) -> float:
        return self.now_ns / 1e9

    def advance_s(self, dt_s: float) -> None:
        self.now_ns += round(dt_s * 1e9)
