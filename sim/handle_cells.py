"""The load cells in the virtual walker's handle units (issue 26, item 3):
what they read of the patient the device stands, sent as HandleLoad every
20 ms (docs/protocol.md).

The force on each handle is the standing model's (``handle_loads_n``: the
rig's arms when the device stands an evaluation patient, the median
patient's in ``sim.standing_model.StandingModel`` otherwise, the same knee
and behaviour) plus the cell's own noise, white and seeded: 0.5 % of a
1000 N cell's span by default (5 N SD), a mid-range strain-gauge cell with
its amplifier as fitted to a walker. A cell may be absent or made to fail
(``fail``): its handle then reports no reading, with its state."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hal.handle_load import (
    MAX_LOAD_N,
    PERIOD_US,
    HandleCell,
    HandleLoads,
    LoadCellState,
    signals_of,
)

SIDES = ("l", "r")


class HandleLoadSource(Protocol):
    """A standing model the cells stand on: the true vertical force on each
    handle (left, right) now, in N."""

    def handle_loads_n(self) -> tuple[float, float]: ...


@dataclass
class HandleLoadCells:
    """Both handles' cells: ``sample`` once per HandleLoad period gives the
    message's signals (None: not yet due). ``states`` per side ("l", "r"):
    ABSENT for a handle built without a cell."""

    seed: int = 0
    noise_sd_n: float = 5.0
    states: dict[str, LoadCellState] = field(
        default_factory=lambda: dict.fromkeys(SIDES, LoadCellState.OK)
    )
    _rng: np.random.Generator = field(init=False)
    _next_us: int | None = field(default=None, init=False)
    sent: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        if self.noise_sd_n < 0:
            raise ValueError(f"noise_sd_n {self.noise_sd_n}: must be >= 0")
        self._rng = np.random.default_rng([self.seed, 26, 3])

    def fail(self, side: str, state: LoadCellState = LoadCellState.FAULT) -> None:
        """A cell goes wrong (or, with OK, recovers): thread-safe enough for
        a test or a bench between device ticks (one dict store)."""
        if side not in SIDES:
            raise ValueError(f"side {side!r}: l or r")
        self.states[side] = state

    def due(self, now_us: int) -> bool:
        return self._next_us is None or now_us >= self._next_us

    def sample(self, now_us: int, source: HandleLoadSource) -> Mapping[str, float | int] | None:
        """The HandleLoad signals if one is due at ``now_us``, else None. The
        period keeps its phase: a late tick does not shift the next one."""
        if not self.due(now_us):
            return None
        self._next_us = (
            now_us + PERIOD_US if self._next_us is None else max(self._next_us + PERIOD_US, now_us)
        )
        true_n = source.handle_loads_n()
        cells = []
        for side, force_n in zip(SIDES, true_n, strict=True):
            # A draw for every cell every period, read or not, so a fault on
            # one handle leaves the other's noise sequence as it was.
            noise_n = self.noise_sd_n * float(self._rng.standard_normal())
            state = self.states[side]
            if state is LoadCellState.OK:
                cells.append(HandleCell.reading(min(max(force_n + noise_n, 0.0), MAX_LOAD_N)))
            else:
                cells.append(HandleCell.none(state))
        self.sent += 1
        return signals_of(HandleLoads(cells[0], cells[1]))
