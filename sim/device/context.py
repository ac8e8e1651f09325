"""The hardware a firmware runs on: what outlives a restart.

A watchdog reset or a brown-out restarts the firmware, not the device: the
non-volatile store (configuration, program slots, the e-stop latch), the
battery pack's charge, a bench's fault settings, the counters a bench reads,
where the log goes and the random source all stay. A restart is a new ``Firmware`` on the same
``HardwareContext``; everything else (state, phase, session, outputs,
timers) starts from power-on."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from hal.auth import VIRTUAL_DEVICE_KEY
from hal.catalog import Catalog, load_catalog
from hal.emg_link import LinkKind
from hal.entropy import SYSTEM_ENTROPY, Entropy
from hal.profile import HardwareProfile
from sim.battery import Pack
from sim.nv_store import MemoryStore


@dataclass(frozen=True)
class LogEntry:
    t_us: int
    event: str
    detail: Mapping[str, float | int | str]


@dataclass
class DeviceFaults:
    """A faulty device, for benches and tests of the host's checks (never
    set in normal use): an output stage that delivers ``output_scale`` times
    the demand on a channel, a link-loss detection ``link_loss_delay_ms``
    late."""

    output_scale: dict[int, float] = field(default_factory=dict)
    link_loss_delay_ms: int = 0


@dataclass
class HardwareContext:
    profile: HardwareProfile
    store: MemoryStore = field(default_factory=MemoryStore)
    battery: Pack = field(default_factory=Pack)
    faults: DeviceFaults = field(default_factory=DeviceFaults)
    counts: dict[str, int] = field(default_factory=dict)
    log_sink: Callable[[LogEntry], object] | None = None
    link_kind: LinkKind = "serial"
    catalog: Catalog = field(default_factory=load_catalog)
    # The pairing key the virtual device leaves its factory with (used while
    # its store holds none); None: it leaves unpaired (``fes device --unpaired``).
    factory_key: bytes | None = VIRTUAL_DEVICE_KEY
    # bench/auth_cost.py only: a protocol-2-like device that uses bound
    # frames on their CRC alone, the baseline the tags' cost is measured
    # against (``fes device --accept-untagged``). Never set otherwise.
    accept_untagged: bool = False
    # The random source the challenges are drawn from (hal/entropy.py): the
    # OS's CSPRNG; a simulated-time test passes a seeded one. It is
    # hardware, so a restarted firmware draws on from where it was.
    entropy: Entropy = SYSTEM_ENTROPY

    def count(self, kind: str, n: int = 1) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + n
