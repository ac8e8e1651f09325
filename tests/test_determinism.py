"""A simulated-time scenario replays byte for byte (issue 27, item 4).

The session's randomness (the host's nonces, the device's challenges) comes
from an injected source (hal/entropy.py): the OS's CSPRNG by default, the
world's seed in simulated time (tests/sim_world.py). Run twice with one
seed, a scenario (a session opened, a stand, commands, a watchdog reset
and a new session, on a clean line and on a line that delays and reorders)
puts the same bytes on the wire at the same simulated times; with another
seed its sessions differ."""

from __future__ import annotations

import hashlib
import inspect
import os
import secrets
import subprocess
import sys
from dataclasses import dataclass, fields

import pytest

from hal.auth import HOST_NONCE_BITS, new_host_nonce
from hal.entropy import SYSTEM_ENTROPY, SystemEntropy
from hal.host_link import HostLink
from hal.protocol import Phase, ResetReason
from sim.device.context import HardwareContext
from sim.device.session import new_challenge
from sim.device_runner import DeviceRunner
from sim.fault_line import FaultyLine, LineEnd
from sim.fault_proxy import Direction, LinkFaults
from stimulator.runtime.sim_time import SimTime
from tests.safety_configs import standard_config
from tests.seeded_entropy import SeededEntropy
from tests.sim_peer import SimPeer
from tests.sim_world import START_NS, SimWorld

CLEAN = LinkFaults(schema_version=1, kind="link_faults")
# Delayed and overtaken frames (the reorder campaign's faults): whatever the
# line does is decided by its own seed, so this too replays exactly.
SHUFFLED = LinkFaults(
    schema_version=1, kind="link_faults", seed=5, delay=0.05, delay_max_ms=20.0, reorder=0.05
)


@dataclass(frozen=True)
class WireFrame:
    t_ns: int  # simulated time it was put on the line
    direction: Direction
    wire: bytes  # as encoded for the line: COBS, CRC-32C, delimiters


class RecordingLine(FaultyLine):
    """A serial line in memory that keeps every frame either end sends."""

    def __init__(self, faults: LinkFaults, clock: SimTime) -> None:
        super().__init__(faults, clock)
        self.frames: list[WireFrame] = []

    def carry(self, direction: Direction, wire: bytes, to: LineEnd) -> None:
        self.frames.append(WireFrame(self.clock_ns(), direction, bytes(wire)))
        super().carry(direction, wire, to)


@dataclass(frozen=True)
class Run:
    frames: list[WireFrame]
    session_ids: list[int | None]


def scenario(seed: int, faults: LinkFaults = CLEAN) -> Run:
    """Open a session, stand, a few commands, a watchdog reset, a new
    session; the wire as the line carried it."""
    clock = SimTime(START_NS)
    line = RecordingLine(faults, clock)
    world = SimWorld(clock=clock, line=line, seed=seed)
    sessions: list[int | None] = []
    stim = world.open_client()
    try:
        sessions.append(stim.link.session_id)
        stim.write_safety_config(standard_config())
        stim.arm()
        stim.set_phase(Phase.STAND_UP)
        for channel in (1, 2):
            stim.set_channel(channel, current_ma=150.0, pulse_width_us=300, frequency_hz=20.0)
        world.run_for(0.2)
        stim.set_phase(Phase.STANCE)
        stim.set_channel(1, current_ma=140.0)
        stim.set_ceiling(2, 200)
        world.run_for(0.3)
        world.device.restart(ResetReason.WATCHDOG)
        assert clock.run_until(lambda: stim.link.session_lost, 2.0), "the reset ended the session"
        stim.connect()
        sessions.append(stim.link.session_id)
        stim.write_safety_config(standard_config())
        world.run_for(0.3)
    finally:
        stim.close()
    return Run(list(line.frames), sessions)


@pytest.mark.sim_time
@pytest.mark.parametrize("faults", [CLEAN, SHUFFLED], ids=["clean", "delayed-and-reordered"])
def test_one_seed_replays_the_wire_byte_for_byte(faults: LinkFaults) -> None:
    first, second = scenario(11, faults), scenario(11, faults)
    assert len(first.frames) > 200, "the scenario exchanged frames both ways"
    assert {f.direction for f in first.frames} == {"host_to_device", "device_to_host"}
    assert None not in first.session_ids and len(set(first.session_ids)) == 2
    assert first.session_ids == second.session_ids
    assert len(first.frames) == len(second.frames)
    for n, (a, b) in enumerate(zip(first.frames, second.frames, strict=True)):
        assert a == b, f"frame {n} differs"


def wire_digest(run: Run) -> str:
    return hashlib.sha256(
        repr([(f.t_ns, f.direction, f.wire) for f in run.frames]).encode()
    ).hexdigest()


@pytest.mark.sim_time
def test_the_replay_holds_across_processes_and_hash_seeds() -> None:
    """Another interpreter, with other string hashes (set and dict orders of
    str keys), puts the same bytes on the wire."""
    code = (
        "from tests.test_determinism import SHUFFLED, scenario, wire_digest; "
        "print(wire_digest(scenario(11, SHUFFLED)))"
    )
    digests = set()
    for hash_seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        digests.add(out.stdout.strip())
    assert digests == {wire_digest(scenario(11, SHUFFLED))}


@pytest.mark.sim_time
def test_another_seed_opens_other_sessions() -> None:
    first, other = scenario(11), scenario(12)
    assert set(first.session_ids).isdisjoint(other.session_ids)
    assert [f.wire for f in first.frames] != [f.wire for f in other.frames]


@pytest.mark.sim_time
def test_each_party_of_a_world_draws_a_stream_of_its_own() -> None:
    """The device's challenge does not depend on how much a host drew
    before: each party's values come from a stream of its own."""
    challenges = []
    for drawn_before in (0, 3):
        world = SimWorld(seed=4)
        peer = SimPeer(world)
        for _ in range(drawn_before):
            peer.entropy.randbits(16)
        challenge, refusal = peer.hello()
        assert refusal is None
        challenges.append(challenge)
    assert challenges[0] is not None and challenges[0] == challenges[1]


def test_the_default_source_is_the_os_csprng(monkeypatch: pytest.MonkeyPatch) -> None:
    # Fresh values on every draw, from two sources or one.
    assert SystemEntropy().randbits(64) != SystemEntropy().randbits(64)
    assert SYSTEM_ENTROPY.token_bytes(16) != SYSTEM_ENTROPY.token_bytes(16)
    assert new_host_nonce() != new_host_nonce()
    assert new_challenge(0, 0).value != new_challenge(0, 0).value
    # And they are the ``secrets`` module's.
    monkeypatch.setattr(secrets, "randbits", lambda n_bits: 0x5EC2E7 % (1 << n_bits))
    monkeypatch.setattr(secrets, "token_bytes", lambda n_bytes: b"\x5e" * n_bytes)
    assert SYSTEM_ENTROPY.randbits(HOST_NONCE_BITS) == 0x5EC2E7
    assert SYSTEM_ENTROPY.token_bytes(3) == b"\x5e\x5e\x5e"
    assert new_host_nonce() == 0x5EC2E7


def test_production_code_draws_from_the_os_unless_told_otherwise() -> None:
    """Every place that takes a source defaults to the OS's: only a test
    passes another."""
    for takes in (HostLink, DeviceRunner, new_challenge, new_host_nonce):
        assert inspect.signature(takes).parameters["entropy"].default is SYSTEM_ENTROPY, takes
    context = {f.name: f for f in fields(HardwareContext)}
    assert context["entropy"].default is SYSTEM_ENTROPY


def test_a_seeded_source_is_reproducible_and_its_streams_differ() -> None:
    a, b = SeededEntropy(3, "device-0"), SeededEntropy(3, "device-0")
    assert [a.randbits(32) for _ in range(8)] == [b.randbits(32) for _ in range(8)]
    assert a.token_bytes(16) == b.token_bytes(16)
    draws = {SeededEntropy(3, s).randbits(64) for s in ("device-0", "host-1", "peer-1")}
    draws.add(SeededEntropy(4, "device-0").randbits(64))
    assert len(draws) == 4
    assert all(0 <= SeededEntropy(9).randbits(n) < 1 << n for n in (1, 16, 48, 64))
