"""A hostile review of the link's end-to-end protection (hal/e2e.py, the host's
reading in hal/host_link.py, the device's in sim/firmware.py).

Each ``test_fault_*`` shows one fault found: it failed on the code it was
written against (c59af28: protocol 2's first E2E input order, the host's
catch-up and session-end reading of then); its docstring says what was wrong,
why it matters and how it was fixed, and the test now pins the fix. Each
``test_withstands_*`` pins an attack the code withstood. Every test is
seeded and the whole file runs in a few seconds.

The host is built without a transport and fed with ``receive`` (the pattern
of tests/test_e2e_catch_up.py); the device is driven with real frames
(tests/firmware_driver.py)."""

from __future__ import annotations

import contextlib
import itertools

import numpy as np

from hal.auth import VIRTUAL_DEVICE_KEY
from hal.catalog import load_catalog
from hal.counters import LinkCounters
from hal.e2e import Freshness, intact, seal
from hal.errors import CommandTimeout
from hal.host_link import HostLink, LinkTiming
from hal.protocol import PROTOCOL_VERSION, DeviceState, NackCode, Phase, ResetReason
from sim.device_session import COMMAND_STREAM
from sim.firmware import Firmware, Tx
from tests.firmware_driver import Driver
from tests.test_e2e_catch_up import SESSION, _flipped, _host_in_session, _NoWire, _sealed

catalog = load_catalog()
STATUS = catalog.frame_id("DeviceStatus")
CHALLENGE = catalog.frame_id("SessionChallenge")
LIVE_STATUS = {
    "state": 1,
    "phase": 2,
    "error_flags": 0,
    "battery_pct": 80,
    "estop_source": 0,
    "host_link_ok": 1,
}


def _status(freshness: int, session: int | None = SESSION, **signals: int) -> tuple[int, bytes]:
    """A DeviceStatus as the device sends it: bound (host link ok) or session-less."""
    values = dict(LIVE_STATUS, **signals)
    if session is None:
        values["host_link_ok"] = 0
    fid, packed = catalog.pack("DeviceStatus", values)
    return fid, seal(fid, packed, freshness, session)


def _connect(d: Driver, nonce: int) -> tuple[int, bytes]:
    return d.frame(
        "Connect", {"host_nonce": nonce, "protocol_version": PROTOCOL_VERSION}, None, None
    )


def _feed(link: HostLink, out: list[Tx]) -> int:
    """Hand the device's frames to the host; the number of DeviceStatus among them."""
    statuses = 0
    for tx in out:
        statuses += tx.name == "DeviceStatus"
        link.receive(*tx.frame)
    return statuses


def _statuses_until_session_end(d: Driver, link: HostLink, limit_us: int = 8_000_000) -> int:
    """Session-less DeviceStatus (host link down) the device sends, no
    heartbeats coming, until the host sees its session end."""
    sent, t0 = 0, d.now_us
    while link.has_session and d.now_us - t0 < limit_us:
        d.now_us += 5_000
        for tx in d.fw.tick(d.now_us):
            sent += tx.name == "DeviceStatus" and not tx.signals["host_link_ok"]
            link.receive(*tx.frame)
    return sent


class _ToDevice:
    """A transport that hands the host's frames straight to the firmware (no
    receiver runs: the host hears no ack and times out at once)."""

    description = "to-device"

    def __init__(self, driver: Driver) -> None:
        self.driver = driver
        self.counters = LinkCounters()
        self.answers: list[Tx] = []  # what the device sent back

    def send(self, frame_id: int, data: bytes) -> None:
        self.answers.extend(self.driver.send((frame_id, bytes(data))))


# ===================================================================== faults
def test_fault_two_bit_error_in_a_bound_frame_is_not_detected() -> None:
    """The bound E2E input is 16 bytes (128 data bits + the 8-bit CRC = a 136-bit
    codeword), past the 119 data bits up to which CRC-8/AUTOSAR keeps Hamming
    distance 4 (docs/protocol.md claims HD 4; 0x2F = (x+1)·p(x), p of period
    127). Beyond that length two bits 127 apart cancel: flipping id bit b
    (b = 0..6, all inside the 11-bit CAN id) together with CRC bit b+1 leaves
    every bound frame valid, at every freshness and for every session. 7 of the
    2 775 two-bit errors of a CAN frame's 75 protected bits (1 in 396) are
    invisible to the E2E check, in both directions, deterministically. All
    commands share one freshness stream, so the device reads the frame as a
    different command with the right freshness and applies it: the host's
    "SetChannel channel 3 to 0 mA" while standing (peroneal kept off in
    stance) becomes "SetPhase SWING_LEFT" (phase = the channel field): the
    device is in a left swing nobody asked for (its swing rules now apply to
    the left quadriceps), and acks 0x104, which the host does not match, so
    its retry is dropped as stale and it only sees CommandTimeout. The same
    pattern turns SetChannel into SetCeiling, Arm into SelectProgram, SetPhase
    into ResetEmergencyStop (applied when the kernel allows what the bits
    then say).
    On the host a ChannelStatus is used as a SuppressorStatus or SafetyStatus.
    Fixed: the session id and the freshness bits 8-31 are folded into one
    32-bit word (XOR) after the message: 13 input bytes, a 112-bit codeword,
    HD 4 over all of it (hal/e2e.py). (A first fix put the 7 implicit bytes
    *before* the message; see the next test for why that was wrong.)"""
    problems = []
    # 1. Every two-bit error of the transmitted bits (11 id bits, 64 data bits).
    rng = np.random.default_rng(1)
    fid, packed = catalog.pack(
        "SetChannel", {"channel": 3, "current_ma": 0.0, "pulse_width_us": 300, "frequency_hz": 20}
    )
    positions = [("id", b) for b in range(11)] + [("data", b) for b in range(64)]
    undetected = set()
    for freshness in (5, 300, int(rng.integers(1 << 10, 1 << 24))):
        data = seal(fid, packed, freshness, SESSION)
        for (k1, b1), (k2, b2) in itertools.combinations(positions, 2):
            new_id, raw = fid, bytearray(data)
            for kind, bit in ((k1, b1), (k2, b2)):
                if kind == "id":
                    new_id ^= 1 << bit
                else:
                    raw[bit // 8] ^= 1 << (bit % 8)
            if intact(new_id, raw, SESSION, freshness):
                undetected.add(((k1, b1), (k2, b2)))
    if undetected:
        problems.append(
            f"{len(undetected)} two-bit errors pass the bound check: {sorted(undetected)}"
        )

    # 2. The device applies the corrupted command.
    d = Driver()
    d.connect_and_arm()
    d.stand()
    d.advance(100_000)
    assert d.fw.phase is Phase.STANCE
    fid, data = d.frame(
        "SetChannel", {"channel": 3, "current_ma": 0.0, "pulse_width_us": 300, "frequency_hz": 20}
    )
    raw = bytearray(data)
    raw[0] ^= 1 << 3  # CRC bit 3, with id bit 2: 0x100 SetChannel -> 0x104 SetPhase
    out = d.send((fid ^ 1 << 2, bytes(raw)))
    if d.fw.phase is not Phase.STANCE:
        problems.append(
            f"device applied a 2-bit-corrupted SetChannel as SetPhase: phase {d.fw.phase.name}, "
            f"acks {[dict(t.signals) for t in out]}"
        )

    # 3. The host uses a corrupted ChannelStatus as another message.
    rng = np.random.default_rng(2)
    names = ("ChannelStatus", "SuppressorStatus", "SafetyStatus", "ProgramStatus")
    link = _host_in_session({catalog.frame_id(n): 1000 for n in names})
    fid, data = _sealed("ChannelStatus", 1001, rng)
    raw = bytearray(data)
    raw[0] ^= 1 << 1  # CRC bit 1, with id bit 0: 0x190 ChannelStatus -> 0x191 SuppressorStatus
    msg = link.receive(fid ^ 1, bytes(raw))
    if msg is not None:
        problems.append(f"host used a 2-bit-corrupted ChannelStatus as {msg.name}")
    assert not problems, problems


def test_fault_every_session_less_frame_verifies_bound_in_1_of_256_sessions() -> None:
    """Implicit bytes placed *before* the message (the first fix of the
    finding above) only change the CRC register's start: the bound and the
    session-less CRC of every message then differ by one constant per
    (session, epoch), and it is 0 for 1 in 256 of them. In such a session
    *every* session-less frame verifies bound: the device ran another host's
    session-less Arm as the owner's command (found by the doc peer's author
    after 222 Connects: session 0x68A74E93), and the host took the device's
    session-less session-end statuses for new bound ones for up to 256 of
    them. With the word after the message, whether a frame verifies both
    ways depends on the frame: about 1 in 256, never a whole session."""
    rng = np.random.default_rng(11)
    fid = catalog.frame_id("SetChannel")
    worst = 0
    for _ in range(1500):
        session = int(rng.integers(1, 1 << 32))
        epoch = int(rng.integers(0, 1 << 24))
        both = 0
        for _ in range(32):
            body = bytes(rng.integers(0, 256, 8, dtype=np.uint8))
            sealed_less = seal(fid, body, body[1])
            both += intact(fid, sealed_less, session, epoch << 8 | sealed_less[1])
        worst = max(worst, both)
    # 1 500 sessions of 32 frames at 1/256 each: a few frames here and there;
    # under the constant offset about 6 sessions would have all 32.
    assert worst <= 4, f"a session in which {worst} of 32 session-less frames verify bound"


def test_fault_a_repeated_bit_error_is_used_once_the_hold_has_found_it() -> None:
    """The hold assumes the confirming frame's error is independent of the
    holding frame's. It is not when the same bit is wrong in two frames in a
    row (a stuck bit in a controller mailbox, a gateway buffer or a serial
    driver, or two flips of the same bit): the CRC is linear, so if bit e of
    frame F verified at F + 256k (the catch-up, about 1 in 256 of single-bit
    flips), the same bit of F+1 verifies at F+1+256k by the ordinary rule
    against the held value, with certainty. Measured (seeded, 3 840 pairs of
    frames with the same payload bit flipped): 15 held, 15 of 15 then used;
    with a bit stuck for 400 frames, 14 of 40 runs used a corrupted frame.
    The used frame carries the corrupted bit *and* a freshness 256k too far
    on, so every genuine frame afterwards is older than the host's last and
    is dropped: 300 to more than 2 000 frames lost (DeviceStatus at 20/s:
    15 s to over 100 s with the device "lost"). A single-bit error must never
    be used (HD 4).
    Fixed: the catch-up looks no further ahead than the stream can have gone
    at its own pace while it was not heard (hal/stream_pace.py). Here, for
    every bit the unbounded catch-up held, the same bit stuck for 1 100
    frames of a stream at a steady 20 frames/s is never used."""
    rng = np.random.default_rng(5)
    cases = []
    for trial in range(8000):
        name = ("DeviceStatus", "ChannelStatus", "PulseSync", "CommandAck")[trial % 4]
        last = int(rng.integers(1 << 10, 1 << 20))
        bit = int(rng.integers(16, 80))  # a payload or CRC bit: the id stays
        first = _sealed(name, last + 1, rng)
        link = _host_in_session({first[0]: last})  # not heard for an hour: unbounded
        assert link.receive(*_flipped(*first, bit)) is None
        if link.counters["resyncs_held"]:
            cases.append((name, last, bit))
            if len(cases) == 6:
                break
    assert len(cases) == 6, "the seeded search found too few held flips"
    period_ns = 50_000_000
    for name, last, bit in cases:
        frame_id = catalog.frame_id(name)
        link = _host_in_session({frame_id: last - 41}, silent_s=0.0)
        now = 0
        for freshness in range(last - 40, last + 1):  # 2 s heard at its pace
            now += period_ns
            assert link.receive(*_sealed(name, freshness, rng), now) is not None
        used = []
        for freshness in range(last + 1, last + 1101):  # then the bit sticks
            now += period_ns
            msg = link.receive(*_flipped(*_sealed(name, freshness, rng), bit), now)
            if msg is not None:
                used.append((freshness, msg.counter, msg.bound))
            if not link.has_session:
                break
        if not link.has_session:
            # A stuck bit that clears host_link_ok: 1 in 256 of those frames
            # also verify session-less, and two such in a row read as the
            # device ending the session. The host then hands the patient to
            # the device's fallback: the safe side of a broken link, and no
            # telemetry was used.
            assert name == "DeviceStatus" and not any(bound for *_, bound in used), used
            continue
        assert not used, f"{name} bit {bit} stuck from {last + 1}: used {used[:3]}"
        # the bit clears: 1 100 frames failed, so the stream had lost its
        # place; it is caught up (held, then confirmed) on its second frame
        now += period_ns
        assert link.receive(*_sealed(name, last + 1101, rng), now) is None, name
        now += period_ns
        back = link.receive(*_sealed(name, last + 1102, rng), now)
        assert back is not None and back.counter == last + 1102, name


def test_fault_one_replayed_frame_blocks_the_catch_up_for_good() -> None:
    """After a one-way outage the host holds the value the first frame back
    (G1) finds, and any frame that fails every reading but finds a catch-up
    value *replaces* that hold. A frame the device sent during the outage (R,
    recorded by anyone on the device's side of the cut: no session id is
    needed, it is replayed as is) is found again every time, because the
    candidates are counted from the host's last value, which does not move
    while the stream is lost. Replaying R once between the device's frames
    displaces each G's hold before G+1 can confirm it: 0 of 799 genuine
    statuses used, and once the device is more than 4 × 256 frames past the
    host's last value the stream is lost for the rest of the session even
    after the replay stops (here 200 more genuine statuses, all dropped).
    DeviceStatus lost means the host declares the device lost and cannot see
    its state, e-stops or fallbacks. A replayer with frames of an old
    session does the same blindly with about 1 in 50 of them. Fixed: up to 4
    held values per stream, any of them may be confirmed, so a frame found
    again only re-adds its own (hal/e2e.py MAX_HELD)."""
    link = _host_in_session({STATUS: 1000})
    replayed = _status(1000 + 300)  # sent during the outage, never heard by the host
    used = []
    for i in range(1, 1000):
        genuine = _status(1000 + 600 + i)
        if link.receive(*genuine) is not None:
            used.append(i)
        if i < 800:
            link.receive(*replayed)  # the replayer stops after 800 frames
    assert used, (
        f"no genuine status used in 999 (the last 200 with no replay at all): "
        f"{link.counters.snapshot()}"
    )


def test_fault_session_end_is_missed_for_seconds_after_a_device_reset() -> None:
    """A device reset (watchdog, brown-out) restarts its session-less
    counters at 0, but the host judges session-less frames against the 8-bit
    values it heard before its session (the host's session-less state was created
    once and never forgotten). A device that had sent 100 session-less
    statuses before the host connected (5 s on) and resets mid-session sends
    statuses 0, 1, 2...: the host takes them as stale (delta 156..255) and
    ignores them, so it sees its session end after 102 statuses (5 s) instead
    of 2 (100 ms), without reset_reason; up to 128 statuses (6.4 s) lost for a
    counter of 127. After the reset the device's SessionChallenge counter
    restarts too: a host that had taken 4 challenges (4 sessions, or
    retries) drops the next 4, so connect() fails after its 3 attempts. The
    threat model promises "the host sees a session-less status and
    reset_reason" after a reset. Fixed: the session-less receive state is
    forgotten when a session opens, the two statuses that end it are counted
    from this session's first such status, and a SessionChallenge is matched
    by its fresh nonce, never by its counter."""
    d = Driver()
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY)  # type: ignore[arg-type]
    while d.now_us < 5_000_000:  # the host listens to a device on for 5 s
        d.now_us += 5_000
        _feed(link, d.fw.tick(d.now_us))
    for nonce in (1, 2, 3):  # three Connects before (e.g. earlier sessions)
        _feed(link, d.send(_connect(d, nonce)))
    sid = d.open_session(nonce=4)
    _feed(link, d.sent[-2:])
    link.adopt_session(sid)
    _feed(link, d.advance(1_000_000))
    d.fw = Firmware(d.fw.profile, d.fw.store, reset_reason=ResetReason.WATCHDOG)
    d.session = None
    statuses = _statuses_until_session_end(d, link)
    lost_challenges = 0
    for nonce in range(10, 20):
        out = d.send(_connect(d, nonce))
        challenge = next(tx for tx in out if tx.name == "SessionChallenge")
        if link.receive(*challenge.frame) is not None:
            break
        lost_challenges += 1
    assert (statuses, lost_challenges) == (2, 0), (
        f"after the reset: {statuses} session-less statuses until the host saw its session end, "
        f"{lost_challenges} challenges dropped before one was taken"
    )


def test_fault_a_dropped_session_less_frame_delays_the_next_session_end() -> None:
    """In a session every frame that fails its bound check is tried
    session-less, and one that passes moves the host's session-less 'last'
    although it is then dropped (``unbound_in_session``). A bound DeviceStatus
    whose CRC byte is hit by a burst that makes it the session-less CRC (or any
    corruption passing the session-less check, 1 in 256, NEW for half of
    those), or one injected session-less status with host_link_ok = 1, puts
    the host's session-less window up to 127 ahead of the device's counter.
    The device's genuine session-less statuses when it later ends the session
    are then stale and ignored: here 102 of them (5 s) until the host
    notices, instead of 2, and meanwhile its commands and e-stops are sealed
    for a session the device no longer has. Fixed: in a session a
    session-less frame is judged by its CRC alone and never moves the
    session-less receive state."""
    d = Driver()
    d.advance(200_000, None)  # session-less statuses before the host connects
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY)  # type: ignore[arg-type]
    _feed(link, d.sent)
    device_counter = link.receive_view().sessionless_position(STATUS)
    assert device_counter is not None
    sid = d.open_session()
    link.adopt_session(sid)
    burst = None
    while burst is None:
        for tx in d.advance(50_000):
            fid, data = tx.frame
            if tx.name == "DeviceStatus" and (data[1] - device_counter) % 256 == 100:
                raw = bytearray(data)
                raw[0] = seal(fid, raw, raw[1])[0]  # the CRC byte hit, nothing else
                burst = fid, bytes(raw)
            link.receive(fid, data)
    assert link.receive(*burst) is None  # dropped, as it should be
    statuses = _statuses_until_session_end(d, link)
    assert statuses == 2, (
        f"{statuses} session-less statuses until the host saw the session end "
        f"(one dropped frame moved its window): {link.counters.snapshot()}"
    )


def test_fault_a_duplicate_bound_status_resets_the_session_end_evidence() -> None:
    """The host's bound reading set the session-less evidence count back to 0 for
    any bound DeviceStatus that verifies, also a DUPLICATE or STALE one that is
    then dropped. A bound status delivered twice (a duplicated frame, a gateway
    that re-sends its buffer after the device reset) or replayed (no session
    id needed) between the device's session-less statuses keeps the host from
    ever seeing two in a row: one repeat per status period hides the end of
    the session indefinitely, so the host never reconnects to take over the
    device's fallback. Fixed: only a NEW bound DeviceStatus resets the count."""
    link = _host_in_session({STATUS: 500})
    old_bound = _status(498)  # heard before: stale now
    assert link.receive(*_status(501)) is not None
    for counter in range(40, 60):  # the device ended the session
        link.receive(*_status(counter, session=None))
        link.receive(*old_bound)
    assert not link.has_session, (
        f"20 session-less statuses did not end the session: {link.counters.snapshot()}"
    )


def test_fault_an_emergency_stop_of_a_session_that_just_ended_is_dropped() -> None:
    """The host seals its e-stop bound to the session it believes it has
    (``HostLink.emergency_stop``) and the device honours an e-stop only if it
    verifies for its *current* owner's session or session-less
    (``Firmware._emergency_stop_frame``). Between the device ending the
    session (heartbeat timeout: a host that stalled 250 ms) and the host
    hearing two session-less statuses (100 ms at best, seconds with the two
    findings above), every e-stop the host sends, all 3 copies and all
    retries, is dropped as a CRC error: the standing patient stays in the
    fallback (160 mA on the quadriceps) and the host gets CommandTimeout.
    "EmergencyStop is honoured from anyone" does not hold for a host with a
    stale session, nor for the previous owner once another host opened a new
    one. Fixed (host): the copies go bound, session-less, bound, and the
    session-less ack of an e-stop is taken in a session; the device keeps the
    first stop's source and owner flag."""
    d = Driver()
    d.connect_and_arm()
    d.stand()
    assert d.session is not None
    timing = LinkTiming(ack_timeout_s=0.001, max_retries=2)
    host = HostLink(_ToDevice(d), timing, pairing_key=VIRTUAL_DEVICE_KEY)  # type: ignore[arg-type]
    assert d.session.session_id is not None
    host.adopt_session(d.session.session_id)
    d.advance(300_000, heartbeat_every_us=None)  # the host stalled: the device ended the session
    assert d.fw.session is None and d.fw.state is DeviceState.FALLBACK_HOLD
    with contextlib.suppress(CommandTimeout):
        host.emergency_stop(1)  # 3 attempts of 3 copies, as the host sends them
    state: DeviceState = d.fw.state
    assert state is DeviceState.ESTOP, (
        f"the host's e-stop was dropped: state {d.fw.state.name}, device counts {d.fw.counts}"
    )
    assert not d.fw.estop_by_owner  # the session-less copy stopped it
    # Its ack came session-less, and the host (still believing in its
    # session) takes it: the stop does not look unanswered.
    acks = [tx for tx in host.transport.answers if tx.name == "CommandAck"]  # type: ignore[attr-defined]
    taken = [host.receive(*tx.frame) for tx in acks]
    assert any(m is not None and m.name == "CommandAck" for m in taken), acks


# ============================================================ withstood attacks
def test_withstands_every_single_bit_error_of_every_command() -> None:
    """The device has no catch-up: every single-bit flip (the 11 id bits and
    the 64 data bits) of every command, at freshness values in several
    epochs, is dropped or NACKed session-less, never applied, and the
    command stream does not move."""
    d = Driver()
    d.connect_and_arm()
    session = d.fw.session
    assert session is not None and d.session is not None
    commands: dict[str, dict[str, float | int]] = {
        "SetChannel": {"channel": 3, "current_ma": 40.0, "pulse_width_us": 300, "frequency_hz": 20},
        "SetCeiling": {"channel": 1, "ceiling_ma": 200.0},
        "Arm": {"armed": 1},
        "SetPhase": {"phase": int(Phase.STAND_UP)},
        "ResetEmergencyStop": {"confirm": 0x5A},
        "CloseSession": {"reason": 0},
        "SelectProgram": {"slot": 1, "mode": 1},
    }
    used = []
    for last in (0, 127, 255, 256, 3400, 70_000):
        session.freshness.accept(COMMAND_STREAM, last)
        for name, signals in commands.items():
            fid, data = d.frame(name, signals, last + 1)
            for bit in range(11 + 64):
                flipped_id, raw = fid, bytearray(data)
                if bit < 11:
                    flipped_id ^= 1 << bit
                else:
                    raw[(bit - 11) // 8] ^= 1 << ((bit - 11) % 8)
                applied = d.fw.counts.get("commands_applied", 0)
                d.send((flipped_id, bytes(raw)))
                if (
                    d.fw.counts.get("commands_applied", 0) != applied
                    or session.freshness.last_rx(COMMAND_STREAM) != last
                ):
                    used.append((last, name, bit))
                    session.freshness.accept(COMMAND_STREAM, last)
    assert not used, used[:10]


def test_withstands_replays_and_commands_of_other_sessions_and_non_owners() -> None:
    """Replaying every command of a session after 600 more (from 1 to 600
    commands old, across two wraps of the low byte) applies none at the
    ordinary rate or better (0 here; a frame 256k + d back passes at most 1 in
    256); commands sealed for another session pass 1 in 256 (the documented
    residual, 1 of 1024 here); a non-owner's session-less commands are NACKed
    NOT_OWNER and never applied."""
    d = Driver()
    d.connect_and_arm()
    recorded = []
    for k in range(600):
        frame = d.frame(
            "SetChannel",
            {"channel": 3, "current_ma": float(k % 50), "pulse_width_us": 300, "frequency_hz": 20},
        )
        assert d.code(d.send(frame)) is NackCode.ACK
        recorded.append(frame)
    applied = d.fw.counts["commands_applied"]
    for frame in recorded:
        d.send(frame)
    assert d.fw.counts["commands_applied"] == applied, "a replayed command was applied"

    rng = np.random.default_rng(9)
    other_applied = 0
    for k in range(1024):
        other = Freshness(int(rng.integers(1, 1 << 32)))
        other.accept(COMMAND_STREAM, 0)
        frame = d.frame(
            "SetChannel",
            {"channel": 4, "current_ma": float(k % 40), "pulse_width_us": 300, "frequency_hz": 20},
            int(rng.integers(0, 1 << 12)),
            session=other,
        )
        before = d.fw.counts["commands_applied"]
        d.send(frame)
        other_applied += d.fw.counts["commands_applied"] != before
    assert other_applied <= 12, f"{other_applied} of 1024 other-session commands applied"

    before = d.fw.counts["commands_applied"]
    out = d.send(d.frame("Arm", {"armed": 0}, 7, None))
    assert d.code(out) is NackCode.NOT_OWNER
    assert d.fw.counts["commands_applied"] == before


def _holding(first: tuple[int, bytes], last: int, bit: int) -> HostLink:
    """A host that heard the stream up to ``last`` an hour ago, then
    ``first`` with ``bit`` flipped (the catch-up value it found, if any, held)."""
    link = _host_in_session({first[0]: last})
    link.receive(*_flipped(*first, bit))
    return link


def test_withstands_two_different_single_bit_errors_on_consecutive_frames() -> None:
    """A wrong hold from one single-bit flip is not confirmed by a frame with
    a different single-bit flip (their sum is a 2-bit error within HD 4), nor
    by the genuine next frame, which reads normally and drops the hold."""
    rng = np.random.default_rng(21)
    held = 0
    for trial in range(3000):
        name = ("DeviceStatus", "ChannelStatus", "PulseSync")[trial % 3]
        last = int(rng.integers(0, 1 << 20))
        bit = int(rng.integers(16, 80))
        first, second = _sealed(name, last + 1, rng), _sealed(name, last + 2, rng)
        link = _holding(first, last, bit)
        if not link.counters["resyncs_held"]:
            continue
        held += 1
        state = link.receive_view()
        assert state.held
        for other in range(16, 80):
            if other == bit:
                continue
            link = _holding(first, last, bit)
            assert link.receive_view() == state
            assert link.receive(*_flipped(*second, other)) is None, (name, last, bit, other)
        link = _holding(first, last, bit)
        ok = link.receive(*second)
        assert ok is not None and ok.counter == last + 2 and link.receive_view().held == ()
        if held == 6:
            break
    assert held == 6


def test_withstands_random_injection_and_old_frames_during_the_catch_up() -> None:
    """After a one-way outage, an injector without the session id (random
    frames on the stream's id, 4 between each two of the device's) and a
    replayer of frames from before the outage do not keep the stream lost: a
    random frame displaces the hold at most 5 in 256 times, an old frame
    never (its value is below the host's last, where the catch-up does not
    look). The stream is back within a few frames."""
    rng = np.random.default_rng(4)
    link = _host_in_session({STATUS: 2000})
    old = [_status(v) for v in range(1800, 2001, 10)]
    first_used = None
    for i in range(1, 60):
        if link.receive(*_status(2000 + 700 + i)) is not None and first_used is None:
            first_used = i
        for _ in range(4):
            junk = bytes(rng.integers(0, 256, 8, dtype=np.uint8))
            link.receive(STATUS, junk)
        link.receive(*old[i % len(old)])
    assert first_used is not None and first_used <= 6, (first_used, link.counters.snapshot())


def test_withstands_a_single_forged_session_end_and_needs_two_in_a_row() -> None:
    """One session-less status with host_link_ok 0 (a corrupt bound frame
    passing the session-less check, or one forged) does not end the host's
    session; a NEW bound status in between starts the count again; two in a
    row do end it. (Two forged ones also do: session-less frames carry no
    secret, so a node that can inject can end the host's session, which
    the threat model counts with e-stop and jamming as a denial anyone can
    cause.)"""
    link = _host_in_session({STATUS: 100})
    link.receive(*_status(10, session=None))
    assert link.has_session
    assert link.receive(*_status(101)) is not None
    link.receive(*_status(11, session=None))
    assert link.has_session
    link.receive(*_status(12, session=None))
    assert not link.has_session and link.session_lost


def test_withstands_a_replayed_session_open_and_replayed_heartbeats() -> None:
    """A replayed SessionOpen (its challenge used) opens nothing; a heartbeat
    replayed over and over does not keep the session alive."""
    d = Driver()
    challenge = d.open_session()
    opening = Freshness(challenge)
    replay = d.frame("SessionOpen", {"host_nonce_hi": 0x0123456789AB}, 0, opening)
    heartbeat = d.frame("HostHeartbeat", {"host_time_ms": 1})
    d.send(heartbeat)
    for _ in range(40):  # 400 ms of the same heartbeat every 10 ms
        d.advance(10_000, heartbeat_every_us=None)
        d.send(heartbeat)
    assert d.fw.session is None, "a repeated heartbeat kept the session"
    assert d.code(d.send(replay)) is NackCode.BAD_SESSION and d.fw.session is None


def test_withstands_stale_and_duplicate_telemetry() -> None:
    """Device frames 1..127 behind the host's last are stale, an exact repeat
    is a duplicate, one from 256 frames ago fails its check (or, at most 1 in
    256 for multi-bit high-bit differences, verifies as stale): none is
    handed on, and the stream is not moved."""
    link = _host_in_session({STATUS: 5000})
    for back in (1, 2, 64, 127, 128, 200, 255, 256, 257, 512, 1024):
        verdict_before = link.receive_view().position(STATUS)
        assert link.receive(*_status(5000 - back)) is None, back
        assert link.has_session and link.receive_view().position(STATUS) == verdict_before
    assert link.receive(*_status(5000)) is None  # a duplicate
    assert link.receive(*_status(5001)) is not None
    assert link.counters["stale"] >= 4 and link.counters["duplicates"] == 1
