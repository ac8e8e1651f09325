"""Fault campaigns (short version; the full table: bench/campaign.py). For
each fault kind at 0.1 %, 5 % and 20 % of frames, in both directions, during
a scripted walk through the fault-injecting proxy:

* no corrupted or stale command is ever applied by the device (every command
  in the device's own log is one the host sent, in the host's order, once);
* the losses are detected and counted (CRC and framing errors, alive-counter
  gaps, retries, duplicates, stale frames), never silent;
* at 0.1 % and 5 % the walk completes for the campaign's seed in simulated
  time; on real time, where the line's timing picks the frames hit, a walk
  cut short ends safely (seated or in stance, its losses counted), as the
  seeds that cut it short in simulated time show; at any rate the loop runs
  to the end;
* a cut link runs the device's fallback and the host takes over when the
  link returns.

The campaigns run in simulated time (``tests.fault_campaign.run_walk_sim``:
the device, the line and the host on one clock, the proxy's faults on a
serial line in memory, ``sim.fault_line``), so a loaded machine changes no
result. Two real-time smoke tests stay, alone in the exclusive phase: one
campaign through the real proxy between two ptys, and the frame faults on a
virtual CAN bus."""

from __future__ import annotations

import contextlib
import uuid

import can
import pytest

from hal.can_transport import CanFrameTransport
from hal.config_loader import load_model
from hal.errors import CommandError
from hal.host_link import CommandRecord
from hal.profile import HardwareProfile
from sim.device_runner import DeviceRunner
from sim.fault_proxy import FaultyTransport, LinkFaults
from stimulator.clients.client import StimulatorClient
from stimulator.prescription.patient import PatientProfile
from stimulator.runtime.demo import DEFAULT_HARDWARE, DEFAULT_PATIENT
from tests.fault_campaign import (
    WalkResult,
    campaign_script,
    faults_of,
    run_walk,
    run_walk_sim,
    score_commands,
)
from tests.waiting import eventually
from tests.walker_fixtures import FAST

HARDWARE = load_model(HardwareProfile, DEFAULT_HARDWARE)
PATIENT = load_model(PatientProfile, DEFAULT_PATIENT)
# Nothing is lost: the sequence numbers and the device's stale check absorb
# these at any rate (docs/reliability.md).
HARMLESS = ("duplicate", "delay", "reorder")
# Frames are lost: retries, the walker event's second copy and the CRCs carry
# the walk up to 5 %; at 20 % a walk may end short, but never silently.
LOSSY = ("drop", "bitflip", "truncate")
KINDS = ("drop", "bitflip", "duplicate", "delay", "reorder", "truncate")
# The short version for CI: the rate where every walk must complete and the
# one where a walk may end short; 0.1 % and 1 % are in bench/campaign.py.
RATES = (0.05, 0.2)
CORRUPTION = ("crc", "oversize", "cobs", "length")


# Found by the simulated-time campaign, deterministic for seed 7: a frame
# lost in the sit-down ramp, STANDBY refused (PHASE_RULE, current: a 0 mA
# still on its way), the host resuming the device's sit-down. The walk is
# over only when the device too says STANDBY (tests/fault_campaign.py), and
# the resumed ramp starts no higher than the host's last levels
# (control/loop.py ``_resume_levels``; it had ramped the quadriceps back up
# from 0 to 48 mA). These two cases also run on real time.
SIT_DOWN_CASES = {("drop", 0.05), ("truncate", 0.05)}


@pytest.mark.slow
@pytest.mark.sim_time
@pytest.mark.parametrize(
    ("kind", "rate"),
    [(k, r) for r in RATES for k in KINDS],
)
def test_campaign(kind: str, rate: float) -> None:
    r = run_walk_sim(kind, rate, faults_of(kind, rate, seed=7), campaign_script(), HARDWARE,
                     PATIENT, FAST)  # fmt: skip
    check_campaign(r, kind, rate)


# The device, the proxy's two threads and the host as threads of this process
# on the protocol's real timeouts, between two real ptys: run alone
# (python -m tests, phase 2). Bit flips: the real proxy's splitting of a byte
# stream and the serial ends' decoding of what it corrupts (the smoke test of
# the pty backend); drop and truncate: the two cases the simulated campaign
# found the refused STANDBY in, on real time too.
@pytest.mark.slow
@pytest.mark.exclusive
@pytest.mark.parametrize(("kind", "rate"), [("bitflip", 0.05), *sorted(SIT_DOWN_CASES)])
def test_campaign_through_the_proxy_between_two_ptys(kind: str, rate: float) -> None:
    r = run_walk(kind, rate, faults_of(kind, rate, seed=7), campaign_script(), HARDWARE,
                 PATIENT, FAST)  # fmt: skip
    check_campaign(r, kind, rate, pattern_fixed=False)


# Seeds whose 5 % of dropped frames end the simulated walk short (found by a
# sweep of seeds 0-39 at stop 44: 3 of 40 for drop, 0 of 40 for truncate):
# both copies of a press, or a command's three attempts, lost; the device's
# fallback then has the patient (one safe stop each).
SHORT_WALK_SEEDS = (1, 26, 37)


@pytest.mark.slow
@pytest.mark.sim_time
@pytest.mark.parametrize("seed", SHORT_WALK_SEEDS)
def test_a_walk_that_5_percent_of_lost_frames_cut_short_ends_safely(seed: int) -> None:
    """Whether 5 % of lost frames let a walk complete depends on which
    frames they are: on real time (the ptys' smoke test) the line's timing
    picks them, so there the walk may end short, and then it must end as
    these do."""
    r = run_walk_sim("drop", 0.05, faults_of("drop", 0.05, seed=seed), campaign_script(),
                     HARDWARE, PATIENT, FAST)  # fmt: skip
    assert not r.walk_completed and r.safe_stops >= 1, r.row()
    check_campaign(r, "drop", 0.05, pattern_fixed=False)


def check_campaign(r: WalkResult, kind: str, rate: float, pattern_fixed: bool = True) -> None:
    """``pattern_fixed``: the frames the faults hit are the seed's alone (in
    simulated time), so at 5 % the seeds the campaigns use complete the
    walk; on real time the line's timing moves them, and a walk cut short
    must only end safely (the last check)."""
    assert r.corrupted_applied == 0 and r.stale_applied == 0, r.notes
    injected = sum(r.injected.values())
    if rate <= 0.05 and pattern_fixed:
        assert r.walk_completed, (r.row(), r.notes, r.host_faults)
    if kind in HARMLESS and rate <= 0.05:
        # (At 20 % delays alone can hold the link past the device timeout.)
        # A starved 2-core machine can stall this one process (device, proxy
        # and host) past the host's 250 ms device timeout, whatever the link
        # does: the host's own recovery from that is allowed, nothing else.
        starved = ("DEVICE LOST", "the link was lost while seated")
        faults = [f for f in r.host_faults if not f.startswith(starved)]
        assert r.commands_rejected == 0 and not faults, (r.row(), r.host_faults)
    if kind in ("bitflip", "truncate") and injected:
        caught = sum(v for k, v in r.detected.items() if any(c in k for c in CORRUPTION))
        # a corrupted delimiter can merge two frames into one error: >= half
        assert caught >= injected / 2, (r.injected, r.detected)
    if kind == "drop" and injected:
        assert r.detected.get("lost_frames", 0) + r.detected.get("retries", 0) > 0
    if kind == "duplicate" and injected:
        assert r.detected.get("duplicates", 0) > 0
    if kind == "reorder" and injected > 5:
        # Two frames of one stream swapped: the later one arrives stale, or
        # (bound to a session, protocol 3) no longer verifies where it
        # arrives; a device frame swapped with its DeviceAuthenticator brings
        # the tag first, which the host counts and keeps for the frame.
        # A command's ack overtaken by a later frame is retried. Whichever it
        # hit, the reorder is seen, not silent. (Which one it hits varies from
        # run to run: the session's nonces are random, so the frames' COBS
        # lengths, and with them the line's timing, differ.)
        seen = sum(
            r.detected.get(k, 0)
            for k in ("stale", "unbound_in_session", "device_tags_without_frame", "retries")
        )
        assert seen > 0, r.detected
    if not r.walk_completed:
        # Short (both copies of a press lost, or a set-up that never armed)
        # but at rest, seated or in stance, not left in a swing or a ramp;
        # and never silent: the ends counted the losses. The deliberate copy
        # of each walker event is counted as a duplicate in every walk, so
        # duplicates are no evidence here.
        assert r.final_state in ("STANDBY", "STANCE"), (r.row(), r.host_faults)
        losses = {k: v for k, v in r.detected.items() if k != "duplicates"}
        assert losses, (r.row(), r.notes)


@pytest.mark.slow
@pytest.mark.sim_time
def test_a_cut_link_runs_the_fallback_and_the_host_takes_over() -> None:
    faults = faults_of("cut", 0.6, seed=1, cut_at_s=2.0)
    r = run_walk_sim("cut", 0.6, faults, campaign_script(steps=3), HARDWARE, PATIENT, FAST)
    assert r.safe_stops >= 1, "the device held the stance on its own"
    assert r.recovered, "the host hears the device again"
    assert any("taking over" in f for f in r.host_faults), r.host_faults
    assert r.corrupted_applied == 0 and r.stale_applied == 0
    assert r.final_state == "STANDBY", "the walk ended seated"


# The device's CAN bus, its wrapper and the host as threads of this process on
# the protocol's real timeouts: run alone (python -m tests, phase 2).
@pytest.mark.exclusive
def test_can_frames_with_faults_never_apply_a_corrupted_command() -> None:
    """The frame-level wrapper on the device's CAN side: 10 % bit flips and
    drops in both directions; the E2E CRC-8 catches every flip."""
    channel = f"faulty-{uuid.uuid4().hex[:6]}"
    faults = LinkFaults.model_validate(
        {"schema_version": 1, "kind": "link_faults", "seed": 3, "bitflip": 0.1, "drop": 0.05}
    )
    faulty = FaultyTransport(CanFrameTransport(can.Bus(interface="virtual", channel=channel)),
                             faults)  # fmt: skip
    # Faults start once the host listens and holds its session: a frame
    # flipped before the host's bus existed reached nobody (counted as a
    # flip nobody caught), and a connect handshake through 15 % losses per
    # frame failed its three tries in about 1 run of 20. The claim is about
    # commands in a session.
    for injector in faulty.injectors.values():
        injector.active = False
    device = DeviceRunner(faulty, HARDWARE).start()
    sent: list[CommandRecord] = []
    # Every reason an end drops a frame for its content. A flip of id bit 0
    # turns HostHeartbeat (0x080) and DeviceStatus (0x081) into each other
    # (wrong_direction); a flipped frame that verifies at another epoch is
    # held, not used (resyncs_held).
    kinds = ("e2e_crc_errors", "foreign_frames", "commands_without_session",
             "unbound_in_session", "unknown_ids", "decode_errors", "wrong_direction",
             "length_errors", "resyncs_held")  # fmt: skip

    def flips() -> int:
        return sum(c.get("bitflip", 0) for c in faulty.counts().values())

    def caught(host: dict[str, int]) -> int:
        return sum(host.get(k, 0) + device.counters.get(k, 0) for k in kinds)

    try:
        with StimulatorClient.open(f"can:virtual:{channel}", HARDWARE) as stim:
            stim.link.on_command(sent.append)
            for injector in faulty.injectors.values():
                injector.active = True
            for k in range(40):
                # a timed-out command is the link's to lose
                with contextlib.suppress(CommandError):
                    stim.set_sequence(1 + k % 6, 50 + k)
            # Stop flipping, both ends still listening: a flipped frame still
            # in flight is then received and judged, not lost in the close
            # (a status frame flipped after the host closed was counted as a
            # flip nobody caught, 29 of 30, in a loaded CI run).
            for injector in faulty.injectors.values():
                injector.active = False
            eventually(lambda: caught(stim.link.counters.snapshot()) >= flips(), 10.0)
            counters = stim.link.counters.snapshot()
    finally:
        device.close()
    applied = [
        {**e.detail, "event": e.event, "t_us": e.t_us}
        for e in device.firmware.log
        if e.event == "SetSequence"
    ]
    corrupted, stale, notes = score_commands(sent, applied)
    assert corrupted == 0 and stale == 0, notes
    # Caught at the E2E check: a flipped frame fails its session (and mostly
    # the session-less check too; the few that pass that are refused
    # NOT_OWNER by the device, dropped by the host, never applied). Such a
    # refusal is itself session-less, so the host counts it too
    # (unbound_in_session): one flip, two counts, hence ">=". That each flip
    # is dropped and counted once at the host: tests/test_e2e_catch_up.py.
    flipped = flips()
    assert flipped > 5 and caught(counters) >= flipped, (flipped, counters, device.counters)
