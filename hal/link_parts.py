"""What every part of the host link shares (hal/host_link.py builds it once):
the catalog, the timing, the clock, the session, the way out, the counters
and the listeners. One object, so a part's constructor names only what is
its own."""

from __future__ import annotations

from dataclasses import dataclass

from hal.catalog import Catalog
from hal.counters import LinkCounters
from hal.link_clock import NsClock
from hal.link_listeners import LinkListeners
from hal.link_sender import FrameSender
from hal.link_session import LinkSession
from hal.link_timing import LinkTiming


@dataclass(frozen=True)
class LinkParts:
    catalog: Catalog
    timing: LinkTiming
    clock: NsClock
    session: LinkSession
    sender: FrameSender
    counters: LinkCounters
    listeners: LinkListeners
