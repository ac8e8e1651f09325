"""The last stage of everything the device sends: pack a frame, seal it for
a stream, and the periodic status reports.

A model run (the exhaustive checker, tests/exhaustive_local.py) passes its
own stage that packs nothing and reports nothing: every rule still runs."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hal.catalog import Catalog
from hal.e2e import Freshness
from sim.device.data import Signals, Tx

if TYPE_CHECKING:
    from sim.device.status import StatusReporter


class PackStage:
    def __init__(self, catalog: Catalog) -> None:
        self.catalog = catalog

    def seal(self, name: str, signals: Signals, freshness: Freshness) -> Tx:
        frame_id, packed = self.catalog.pack(name, signals)
        return Tx(name, signals, (frame_id, freshness.seal(frame_id, packed)))

    def status(self, reporter: StatusReporter, now_us: int) -> list[Tx]:
        return reporter.frames(now_us)
