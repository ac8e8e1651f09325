"""A virtual stimulator, its host links and the host loop on one simulated
clock (``stimulator.runtime.sim_time.SimTime``): the composition a simulated-time
test needs, built here because tests may import every layer.

Deterministic: nothing here reads the wall clock or starts a thread; the
device's randomness (plants, EMG) is seeded by the device itself, and the
session's (the device's challenges, each host's nonces) comes from the
world's ``seed`` (tests/seeded_entropy.py), one stream per party: a
scenario replays byte for byte (tests/test_determinism.py)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

from control.channel_plan import ChannelPlan
from control.loop import HostLoop
from control.program import WalkingProgram
from hal.auth import VIRTUAL_DEVICE_KEY
from hal.host_link import HostLink
from hal.memory_transport import MemoryBus, MemoryTransport
from hal.profile import HardwareProfile, default_hardware_profile
from sim.device_runner import DeviceRunner
from sim.fault_line import FaultyLine, LineEnd
from sim.plant_bank import PlantBank
from stimulator.clients.client import StimulatorClient, timing_from_profile
from stimulator.runtime.sim_time import SimTime
from tests.seeded_entropy import SeededEntropy

# Far from 0, as a host's monotonic clock is: no stamp may be mistaken for "unset".
START_NS = 1_000_000_000_000


@dataclass
class SimWorld:
    hardware: HardwareProfile = field(default_factory=default_hardware_profile)
    plants: PlantBank | None = None
    clock: SimTime = field(default_factory=lambda: SimTime(START_NS))
    bus: MemoryBus = field(default_factory=MemoryBus)
    # Another line than the bus (a ``sim.fault_line.FaultyLine`` on this
    # clock): the device on its device end, a host on its host end.
    line: FaultyLine | None = None
    # Where the session's randomness comes from (``entropy``).
    seed: int = 0
    device: DeviceRunner = field(init=False)
    _parties: itertools.count[int] = field(init=False, default_factory=itertools.count)

    def __post_init__(self) -> None:
        end = self.bus.device if self.line is None else self.line.device
        self.device = DeviceRunner(
            end,
            self.hardware,
            clock_ns=self.clock,
            plants=self.plants,
            entropy=self.entropy("device"),
        )
        self.clock.attach_device(self.device)

    def entropy(self, party: str) -> SeededEntropy:
        """A seeded random source of its own for the next party of this
        world (the device, a host, a raw peer), numbered in the order they
        join: the same seed and the same scenario draw the same values."""
        return SeededEntropy(self.seed, f"{party}-{next(self._parties)}")

    def open_client(self, alive_timeout_s: float = 2.0) -> StimulatorClient:
        """A host on the device's bus (or the line's host end), as
        ``StimulatorClient.open`` makes one."""
        transport: MemoryTransport | LineEnd = (
            self.bus.attach_host() if self.line is None else self.line.host
        )
        # The virtual device leaves its factory paired with this key.
        link = HostLink(
            transport,
            timing_from_profile(self.hardware),
            clock=self.clock,
            pairing_key=VIRTUAL_DEVICE_KEY,
            entropy=self.entropy("host"),
        )
        link.start(connect=False, heartbeat_thread=False, receiver_thread=False)
        self.clock.attach_link(link, transport)
        return StimulatorClient.over(link, self.hardware, None, alive_timeout_s, "sim-time")

    def host_loop(
        self, stim: StimulatorClient, plans: list[ChannelPlan], program: WalkingProgram
    ) -> HostLoop:
        """The product's loop on this clock; ``start`` it to let it tick."""
        return HostLoop(stim, plans, program, clock_ns=self.clock, sender_thread=False)

    def run_for(self, t_s: float) -> None:
        self.clock.run_for(t_s)
