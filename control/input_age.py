"""How old a walker input is when the loop first sees it (issue 29, item 2).

A press made while the host was stalled (SIGSTOP, a swapped-out laptop, a
stuck tick) waits in a pipe or the link's buffer and reaches the loop all at
once when it runs again: two swing presses 1.5 s apart arrived in one tick
and were taken for the two-button chord, in the middle of the device's
fallback. A press older than :data:`MAX_INPUT_AGE_S` when the loop first sees
it never acts: it is dropped, counted and logged (``input dropped: right
swing press 2.1 s old``). A release is never dropped: it starts nothing
(the state machine acts on presses and repeats only) and it says the control
is up, which a dropped one would leave held (and the next press of it lost).

The age is measured in one clock. ``HostLoop.now_s()`` counts from the loop's
start on ``perf_counter``; a walker report from the device carries the
device's microseconds and the host monotonic time it arrived at; an IPC press
carries the sender's monotonic time (the same clock on one host). Each is
brought to the loop's clock as ``now_s() - (monotonic_ns() - happened_ns)``.

When a device report *arrived* is not when it was *pressed*: a host stopped
whole (receiver thread and all) reads the backlog after it resumes, every
report stamped fresh. :class:`DeviceClockFloor` estimates when, on the host
clock, the device made the report: the host-minus-device offset of the
freshest reports so far (the lower envelope of arrival minus device time,
allowed to rise by :data:`DRIFT_PPM` for the two clocks' drift); a report
whose own offset is above that was delayed by that much. The first report
of a session sets the floor (a host stalled before any report has arrived
ages that first one by its arrival only); a device restart resets it
(``HostLoop`` on DEVICE_RESET), and so does a second of reports all delayed
by more than the age (a clock that jumped without a restart seen)."""

from __future__ import annotations

from dataclasses import dataclass

# A walker press older than this when the loop first sees it never acts.
# 0.3 s: ten times the link's and the IPC's worst delivery on a loaded host
# (about 30 ms; docs/benchmarks.md, walker input -> device p99), three loop
# periods past the 100 ms the loop may stall before it withholds its
# heartbeat, and shorter than anything a patient would still mean a press
# for once the device's fallback has taken over (its hold starts at 250 ms).
MAX_INPUT_AGE_S = 0.3

# How fast the offset between the host's and the device's clocks may grow
# without a fresher report to show it (two crystals of +-50 ppm each, with
# a margin): a floor that never rose would age every report by the drift.
DRIFT_PPM = 200.0

# A device whose clock has jumped (a restart starts it again from 0) shows a
# higher offset on every report: once they have kept it for this long by
# their arrival times, it is the new offset. A backlog after a stall arrives
# within milliseconds, so it never re-anchors the floor.
REANCHOR_S = 1.0


@dataclass
class DeviceClockFloor:
    """Host monotonic time of a device report, from its device time."""

    _offset_ns: int | None = None  # host_ns - device_us * 1000 of the freshest report
    _at_ns: int = 0  # its arrival
    _high_since_ns: int | None = None  # first arrival of a run of delayed reports
    _high_offset_ns: int = 0

    def reset(self) -> None:
        """The device restarted (its clock starts again): no offset known."""
        self._offset_ns, self._high_since_ns = None, None

    def happened_ns(self, device_us: int, rx_ns: int) -> int:
        """When the report was made, on the host's monotonic clock (never
        after its arrival); each report also refines the estimate."""
        offset = rx_ns - device_us * 1000
        floor = self._floor(rx_ns)
        if floor is None or offset <= floor:
            self._offset_ns, self._at_ns, self._high_since_ns = offset, rx_ns, None
            return rx_ns
        delay = offset - floor
        if delay <= MAX_INPUT_AGE_S * 1e9:
            self._high_since_ns = None
            return rx_ns - delay
        if self._high_since_ns is None:
            self._high_since_ns, self._high_offset_ns = rx_ns, offset
        else:
            self._high_offset_ns = min(self._high_offset_ns, offset)
            if rx_ns - self._high_since_ns >= REANCHOR_S * 1e9:
                # Delayed for a second of arrivals: the device's clock moved.
                self._offset_ns, self._at_ns = self._high_offset_ns, rx_ns
                self._high_since_ns = None
                return rx_ns - (offset - self._high_offset_ns)
        return rx_ns - delay

    def _floor(self, rx_ns: int) -> int | None:
        if self._offset_ns is None:
            return None
        return self._offset_ns + int(max(0, rx_ns - self._at_ns) * DRIFT_PPM / 1e6)
