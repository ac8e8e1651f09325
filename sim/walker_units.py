"""The walker's handle units playing a script (``hal.walker.WalkerScript``):
which presses and releases are due at a time, timed from the first tick the
device is armed (so the host has set everything up). Pure: the device
runner asks it each tick and sends what it returns."""

from __future__ import annotations

from dataclasses import dataclass

from hal.protocol import Control, Handle
from hal.walker import WalkerScript


@dataclass(frozen=True)
class Edge:
    """One press (``pressed``) or release of a handle's control."""

    handle: Handle
    control: Control
    pressed: bool


class ScriptPlayer:
    """Every press and release as one edge, in time order, behind a cursor:
    a tick with nothing due costs one comparison, however long the script
    (a scan of every event each tick cost the device 32 us of each 1 ms
    tick with the latency bench's 400 presses: the bench measured its own
    handle units)."""

    def __init__(self, script: WalkerScript) -> None:
        edges: list[tuple[int, int, int, Edge]] = []
        for index, ev in enumerate(script.events):
            handle, control = Handle[ev.handle.upper()], Control[ev.control.upper()]
            edges.append((int(ev.t_s * 1e6), index, 0, Edge(handle, control, True)))
            edges.append((int((ev.t_s + ev.hold_s) * 1e6), index, 1, Edge(handle, control, False)))
        edges.sort(key=lambda e: e[0])
        self._edges = edges
        self._next = 0
        self._t0_us: int | None = None

    @property
    def finished(self) -> bool:
        return self._next >= len(self._edges)

    def due(self, now_us: int, armed: bool) -> list[Edge]:
        """The edges whose time has come by ``now_us``; the first call with
        ``armed`` starts the script's clock (nothing is due on that tick)."""
        if self.finished:
            return []
        if self._t0_us is None:
            if armed:
                self._t0_us = now_us
            return []
        rel = now_us - self._t0_us
        first = last = self._next
        while last < len(self._edges) and self._edges[last][0] <= rel:
            last += 1
        self._next = last
        # The edges of one tick in the script's order, each event's press
        # before its release (a release is never due before its press).
        return [e[3] for e in sorted(self._edges[first:last], key=lambda e: e[1:3])]
