"""A second hostile review of the link's end-to-end protection, at a5a1834:
hal/e2e.py, the pace bound of hal/stream_pace.py, the host's reading in
hal/host_link.py (then ``_accept``, ``_unbound``, ``_bound``, ``_hello``; now
hal/link_verifier.py) and the device's in sim/firmware.py.

Each ``test_fault_*`` failed on that code: its docstring says what was wrong,
why it matters for the patient, how often (measured) and the fix proposed;
the fix that went in (the next commit) is the one proposed unless the
docstring's last sentence says otherwise, and the test now pins it. Each
``test_withstands_*`` pins an attack or fault the code withstood. The faults
pinned by tests/test_e2e_attack.py and tests/test_e2e_catch_up.py are not
repeated. Everything is seeded; the file runs in a few seconds.

Patterns as there: a HostLink without transport fed with
``receive(frame_id, data, now_ns)`` on the test's own clock (a session opened
at t = 0), the device driven with real frames (tests/firmware_driver.py)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

import sim.device.sessions
from hal.auth import VIRTUAL_DEVICE_KEY
from hal.catalog import Decoded, load_catalog
from hal.counters import LinkCounters
from hal.e2e import intact, seal
from hal.entropy import Entropy
from hal.errors import CommandRejected, CommandTimeout
from hal.host_link import HostLink, LinkTiming
from hal.link_verifier import Accepted, LinkVerifier
from hal.protocol import DeviceState, NackCode, Phase, ResetReason
from sim.device_session import COMMAND_STREAM, Challenge, new_challenge
from sim.firmware import Firmware, Tx
from tests.firmware_driver import Driver, Frame, deliver
from tests.test_e2e_attack import LIVE_STATUS, _connect, _status
from tests.test_e2e_catch_up import SESSION, _flipped, _host_in_session, _NoWire

catalog = load_catalog()
STATUS = catalog.frame_id("DeviceStatus")
PULSE = catalog.frame_id("PulseSync")
ESTOP = catalog.frame_id("EmergencyStop")
SET_CHANNEL = catalog.frame_id("SetChannel")
MS = 1_000_000  # ns
OFF = {"channel": 3, "current_ma": 0.0, "pulse_width_us": 300, "frequency_hz": 20}


def _host(session_id: int, last: dict[int, int] | None = None) -> HostLink:
    """A host in a session that opened at t = 0 on the test's clock, its
    streams heard up to ``last``."""
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY)  # type: ignore[arg-type]
    link.adopt_session(session_id, 0, last)
    return link


def _feed(link: HostLink, out: list[Tx], now_ns: int) -> list[Decoded]:
    """The device's frames handed to the host; the messages it used."""
    used = []
    for tx in out:
        msg = deliver(link, tx, now_ns)
        if msg is not None:
            used.append(msg)
    return used


def _run(d: Driver, link: HostLink, dt_us: int, deliver: bool = True) -> list[Decoded]:
    """The device clock on by ``dt_us`` (heartbeats going to the device); its
    frames reach the host as they are sent, unless a one-way outage drops them."""
    used: list[Decoded] = []
    end = d.now_us + dt_us
    while d.now_us < end:
        out = d.advance(5_000)
        if deliver:
            used += _feed(link, out, d.now_us * 1000)
    return used


def _pulse(freshness: int, device_time_us: int, current_ma: float = 160.0) -> Frame:
    fid, packed = catalog.pack(
        "PulseSync",
        {"channel": 1, "current_ma": current_ma, "device_time_us": device_time_us & 0xFFFFFFFF},
    )
    return fid, seal(fid, packed, freshness, SESSION)


def _fix_challenge(monkeypatch: pytest.MonkeyPatch, session_id: int) -> None:
    """The device's next challenges (session ids) are ``session_id``: the
    search for a case is then deterministic."""

    def fixed(host_nonce: int, now_us: int, entropy: Entropy) -> Challenge:
        return Challenge(session_id, host_nonce, now_us)

    monkeypatch.setattr(sim.device.sessions, "new_challenge", fixed)


class _Wire:
    """A transport that hands the host's frames to the firmware and the
    device's answers straight back to the host's receiver (synchronously:
    the host registers what it waits for before it sends). ``extra``: other
    nodes' frames that reach the device with each of ours; ``reach`` False:
    ours do not get through; ``replay``: frames delivered to the host on
    each of our sends whatever happened to it."""

    description = "wire"

    def __init__(self, driver: Driver) -> None:
        self.driver = driver
        self.counters = LinkCounters()
        self.link: HostLink | None = None
        self.reach = True
        self.extra: list[Frame] = []
        self.replay: list[Frame] = []
        self.sent: list[Frame] = []  # ours, as sent

    def send(self, frame_id: int, data: bytes) -> None:
        self.sent.append((frame_id, bytes(data)))
        out: list[Tx] = []
        if self.reach:
            out = self.driver.send((frame_id, bytes(data)))
            for frame in self.extra:
                out = self.driver.send(frame) + out
        if self.link is not None:
            for tx in out:
                deliver(self.link, tx)
            for frame in self.replay:
                self.link.receive(*frame)


# ===================================================================== faults
def test_fault_a_session_less_ack_moves_the_hosts_ack_window(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """In a session the host reads every CommandAck bound first ("Which
    reading wins"), and a session-less one that happens to verify for the
    session (1 in 256) with a counter byte 1..127 ahead of the host's last
    ack is taken as a NEW bound ack: the session's CommandAck ``last`` jumps
    up to 127 ahead of the device's genuine ack stream. Every genuine ack
    after it is then STALE and dropped, the retries get the identical (stale)
    ack frame, and each command ends in CommandTimeout although the device
    applied it, for the next 1..126 commands (63 on average). Session-less
    acks in a live session are routine now: every EmergencyStop sends a
    session-less copy and the device acks it session-less, and a second host
    that tries to connect (StimulatorClient.connect retries NOT_OWNER for 2 s:
    about 40 Connects) gets 40 session-less NOT_OWNER refusals on the shared
    bus. Measured (seeded, the real firmware): a second host's 40 Connects
    made our host drop its next 10 command acks (all applied) in 10 of 100
    sessions; per session-less ack, 45 in 20 000 (1 in 444; an e-stop's
    session-less copy is one such ack). The same happens while a session is
    being opened: another node's refused Connect answered during our
    SessionOpen verifies for the opening session 1 in 256 (any counter byte
    is NEW there), and the SessionOpen ack is then stale: connect() times
    out (found by accident, twice, while writing the Connect test below).
    A loop whose commands all time out cannot drive or
    protect a standing patient (its state of the device is "unknown").
    Fix (done, host and device): a frame that verifies bound with a gap (delta > 1) *and* verifies
    session-less is ambiguous: do not move the stream with it (drop it, or
    read it session-less); the genuine next ack (delta 1) is unaffected."""
    rng = np.random.default_rng(12)
    hit = []
    for trial in range(100):
        sid = int(rng.integers(1, 1 << 32))
        _fix_challenge(monkeypatch, sid)
        d = Driver()
        d.open_session()
        link = _host(sid)
        _feed(link, d.sent, 0)
        for nonce in range(40):  # the second host's connect(): refused NOT_OWNER
            _feed(link, d.send(_connect(d, nonce)), 0)
        applied = d.fw.counts.get("commands_applied", 0)
        dropped = 0
        for _ in range(10):
            out = d.send(d.frame("SetChannel", OFF))
            dropped += sum(tx.name == "CommandAck" and deliver(link, tx, 0) is None for tx in out)
        if dropped:
            hit.append((trial, f"{sid:08x}", dropped, d.fw.counts["commands_applied"] - applied))
    assert not hit, (
        f"in {len(hit)} of 100 sessions a second host's refused Connects made our host drop "
        f"its own acks (trial, session, acks dropped of 10, commands applied): {hit[:4]}"
    )


def test_a_refusal_for_another_host_does_not_move_a_session_being_opened() -> None:
    """The opening half of the fault above: while our SessionOpen waits for
    its ack, a session-less refusal the device sends another node that
    happens to verify for the opening session (any counter byte is NEW on a
    stream not heard yet) took the ack stream, and the genuine SessionOpen
    ack (freshness 0) was stale: connect() timed out. Now it must continue
    the stream (freshness 0 for a first frame) to be read bound."""
    rng = np.random.default_rng(17)
    ack_id = catalog.frame_id("CommandAck")
    refusal = {"acked_id": 0x0F0, "acked_seq": 3, "code": int(NackCode.NOT_OWNER)}
    found = None
    while found is None:
        sid = int(rng.integers(1, 1 << 32))
        for counter in range(1, 256):
            _, packed = catalog.pack("CommandAck", {**refusal, "acked_seq": counter % 200})
            data = seal(ack_id, packed, counter)
            if intact(ack_id, data, sid, counter):
                found = sid, data
                break
    sid, data = found
    verifier = LinkVerifier(catalog, LinkTiming().max_stream_rate_hz, 0)
    verifier.begin_opening(sid)
    verifier.accept(ack_id, data, 0)
    assert verifier.view().opening_position(ack_id) is None, (
        "the refusal moved the opening session's acks"
    )
    ok = {"acked_id": 0x0F2, "acked_seq": 0, "code": 0}
    _, packed = catalog.pack("CommandAck", ok)
    verdict = verifier.accept(ack_id, seal(ack_id, packed, 0, sid), 0)
    assert isinstance(verdict, Accepted) and verdict.message.bound


def test_fault_a_pause_in_a_stream_makes_its_pace_too_low_for_the_catch_up(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``StreamPace.frames_per_s`` measures from the oldest sample kept, and a
    sample is dropped only once the *next* one is 5 s old: after a pause the
    first sample is from before it, so for 5 s after a stream resumes its pace
    is measured over the pause too. PulseSync pauses whenever the outputs are
    0 (seated, between calibrations, disarmed, after a stop), and EMG streams
    pause between SetEmgStream requests. Here (the real firmware): 3 s of
    calibration pulses (20/s), 5 s seated, stand-up (4 channels, 80 pulses/s),
    1 s later a 2 s device->host outage (160 frames): the host's pace is 13/s,
    its catch-up bound 1.2 x 13/s x silence + 16 grows slower than the stream
    (80/s), so PulseSync is never read again in the session (the stream had
    not sped up during the outage at all, which is what hal/stream_pace.py
    says is the only way to lose it: "a stream may send fewer frames than its
    pace says (it paused), never many more"). Measured (synthetic, 80/s before
    and after a pause, 2 s outage): pauses of 2 s or more lose the stream for
    good for any outage starting 0.5..4.5 s after the resume; a rise from 20
    to 80/s heard for up to 3 s before the outage too. PulseSync feeds the
    EMG gating and the clock alignment; it stays lost until a new session,
    which nothing opens for a lost stream. Fix (done): measure the pace over the
    stream's present run only (restart the samples when the stream was
    silent for longer than, say, 4 of its periods or SAMPLE_SPACING_NS; built:
    1 s), and
    take the larger of a short-window (1 s) and the long-window rate."""
    _fix_challenge(monkeypatch, 0x3C5A9617)
    d = Driver()
    d.connect_and_arm()
    assert d.fw.session is not None
    link = _host(d.fw.session.session_id)
    _feed(link, d.sent, d.now_us * 1000)
    assert d.set(1, 30.0) is NackCode.ACK  # calibration of one quadriceps
    heard = _run(d, link, 3_000_000)
    assert sum(m.name == "PulseSync" for m in heard) >= 55
    assert d.set(1, 0.0) is NackCode.ACK  # seated, outputs off
    _run(d, link, 5_000_000)
    assert d.phase(Phase.STAND_UP) is NackCode.ACK
    for ch, level in ((1, 160.0), (2, 160.0), (5, 100.0), (6, 100.0)):
        assert d.set(ch, level) is NackCode.ACK
    heard = _run(d, link, 1_000_000)
    assert sum(m.name == "PulseSync" for m in heard) >= 70  # 80 pulses/s, all read
    _run(d, link, 2_000_000, deliver=False)  # one-way outage
    after = _run(d, link, 8_000_000)
    statuses = sum(m.name == "DeviceStatus" for m in after)
    pulses = sum(m.name == "PulseSync" for m in after)
    pace = link.stream_rate_hz(PULSE)
    assert statuses > 100  # the link is back: the device's status is read
    assert pulses > 0, (
        f"PulseSync never read in 8 s after a 2 s outage (640 sent; host pace {pace}/s; "
        f"{link.counters.snapshot()})"
    )


def test_fault_a_stream_never_heard_has_no_bound_on_its_readings() -> None:
    """A stream with no good frame yet in the session (PulseSync before the
    first pulse, EMG before SetEmgStream, every stream after a reconnect) has
    no measured pace, so its catch-up is bounded only by 4 000 frames/s since
    the session opened, and its *ordinary* reading ignores ``min_ahead``
    (``Freshness.check`` exempts ``last is None``), although docs/protocol.md
    says "any new reading, the ordinary one too, must be at least that many
    frames on". A fixed error pattern present from the stream's first frame
    (a stuck bit in a mailbox or gateway buffer: the class the pace bound was
    built for) is then used, by both paths:
    * stuck-at-1 of data byte 6 bit 7 (PulseSync device_time_us bit 24): at
      the stream's epoch 3 the catch-up finds epoch 4 (word bits 0-2 with the
      flip: a 4-bit pattern CRC-8 passes), holds it, the next frame (same
      error) confirms it: 255 frames used, each pulse reported 16.8 s late and
      256 frames ahead (the genuine stream is then stale until it passes it);
    * stuck-at-1 of current_ma bit 11 (+204.8 mA: 160 mA reads 364.8 mA): at
      epoch 21 (frame 5 376, 67 s at 80 pulses/s) the ordinary reading at
      epoch 0 verifies, no hold at all: 256 pulses used at 364.8 mA. The same
      bit of ChannelStatus is used the same way after a reconnect, where the
      host's DeviceWatch then sees 200 mA over-delivery on a standing patient
      (its action: e-stop).
    Measured over the 64 data bits (PulseSync at 80/s, the bit wrong from the
    stream's first frame): 3 bits used within its first 4 096 frames; 16 of
    the 64 verify by the ordinary reading at some epoch below 64 (16 384
    frames: 8 s of EMG at 2 000 frames/s).
    Fix (done): apply ``min_ahead`` to the ordinary reading of a never-heard stream
    too (as ``_resync`` does: floor -1), and do not catch up a never-heard
    stream whose frames keep arriving and failing (``arrived`` >= 128: it is
    corrupted, not lost; a one-way outage at its start has no arrivals and is
    still found). Both checked with a monkeypatch: this test then passes, and
    so does test_a_stream_whose_first_frames_were_all_lost_is_found_too."""
    problems = []
    for bit, frames in ((71, 1100), (46, 5632)):
        link = _host(SESSION)
        used = []
        for f in range(frames):
            now = 12_500_000 * (f + 1)
            raw = _flipped(*_pulse(f, f * 12_500), bit)
            msg = link.receive(*raw, now)
            if msg is not None:
                used.append(
                    (f, msg.counter, msg.signals["current_ma"], msg.signals["device_time_us"])
                )
        if used:
            problems.append(
                f"bit {bit}: {len(used)} corrupted pulses used, first (sent, read as, mA, "
                f"device us) {used[0]}"
            )
    assert not problems, problems


def test_fault_failed_arrivals_that_verify_stale_are_not_counted() -> None:
    """``StreamPace.arrived`` counts only frames that failed *every* reading;
    a frame that verifies as STALE or DUPLICATE (dropped through ``_bound``)
    is not counted, although it arrived. A fixed error that makes the frames
    read 256 back verify (data byte 6 bit 7 when the stream's epoch goes from
    ...011 to ...100: the word changes in bits 0-2, with the flip a 4-bit
    pattern) keeps the count below 128 over a whole wrap, so ``min_new``
    stays 1 and, one wrap on, the frames verify by the ordinary rule 256
    frames *behind* the stream and are used. Here DeviceStatus at a steady
    20/s, heard for 2 s, then the bit stuck for 400 frames: 99 statuses used
    with estop_source 128 and a freshness 256 too low (the same bit is
    PulseSync device_time_us bit 24, ChannelStatus frequency bit 3). The
    fault tests/test_e2e_attack.py says is fixed ("a bit stuck for 1 100
    frames of a steady stream is never used") comes back: in its own seeded
    search (seed 5), 3 of the first 40 held cases are used (74 to 114
    frames), all bit 71; for that bit 1 stuck onset in 16 (1 epoch in 8, half
    of the offsets); over random bits none in 400 seeded runs (about 1 in
    1 000 from the patterns: bits 71, 34, 57, 46, 59). Fix (done): count every
    frame of the stream that arrives and does not move it (fails, stale,
    duplicate) in ``arrived``; the pace cap already bounds what replays can
    add."""
    epoch = 8 * 100 + 4  # ...100
    last = 256 * epoch - 100
    link = _host(SESSION, {STATUS: last - 41})
    now = 0
    for freshness in range(last - 40, last + 1):  # 2 s at 20 frames/s
        now += 50 * MS
        assert link.receive(*_status(freshness), now) is not None
    used = []
    for freshness in range(last + 1, last + 401):  # the bit sticks
        now += 50 * MS
        msg = link.receive(*_flipped(*_status(freshness), 71), now)
        if msg is not None:
            used.append((freshness, msg.counter, msg.signals["estop_source"]))
    assert not used, (
        f"{len(used)} statuses with a stuck bit used, first (sent, read as, estop_source) "
        f"{used[0]}; {link.counters.snapshot()}"
    )


def test_fault_frames_injected_after_an_outage_keep_the_stream_lost() -> None:
    """``StreamPace.min_new`` counts every frame that arrived on the stream's
    id and failed, capped by what the stream can have sent at 1.2 x its pace
    (4 000/s while the pace is unknown). Frames injected on the id (an old
    session's statuses replayed: no session id needed) fill that count
    whenever the cap is slack: once they outnumber the frames the stream
    really sent, ``min_new`` is above the genuine stream and stays there (the
    genuine frames that follow are counted too, and the cap grows faster than
    the stream), so the stream is refused for the rest of the session, long
    after the injection stopped. Two cases, DeviceStatus, 60 s of the genuine
    stream after one burst: (a) after a 10 s one-way outage (200 frames), a
    burst of 220; (b) no outage: a burst of 150 within the stream's first
    0.5 s, i.e. right after every SessionOpen (pace unknown). None read in
    either; the host has the device "lost" for the whole session while it
    stands the patient, and nothing reconnects (the session is not lost).
    Measured: (a) with 150/200/400 frames lost, a burst of lost + 20 or more:
    lost for good every time, lost or fewer: back on the second frame; (b)
    150, 200 or 400 injected after 1 or 5 statuses: lost for good; after 12
    (0.6 s, pace measured): no effect. hal/stream_pace.py says "a replayer
    between the device's frames ... changes nothing". A node that can inject
    can also end the session with two forged statuses, but the host then
    reconnects; this outlives the burst and the host never recovers on its
    own. Fix (done, its first half; a mitigation: a node that injects can
    forge anything): count
    an arrival only if its counter byte continues the previous arrival's
    (built with 1..4 on; proposed 1..16: a stream with a stuck bit does, random or replayed frames
    mostly do not), and let a stream refused for longer than a few seconds
    while its frames arrive end the session (the host reconnects)."""
    rng = np.random.default_rng(3)
    problems = []
    for case, heard, lost, burst in (("after an outage", 100, 200, 220), ("new", 1, 0, 150)):
        link = _host(SESSION)
        now, freshness = 0, 0
        for _ in range(heard):
            now += 50 * MS
            assert link.receive(*_status(freshness), now) is not None
            freshness += 1
        now, freshness = now + lost * 50 * MS, freshness + lost  # the outage
        rx = link.counters["frames_rx"]
        for _ in range(burst):  # one burst, replayed from an old session
            link.receive(*_status(int(rng.integers(0, 3000)), session=0x0BAD5EED), now)
        assert link.counters["frames_rx"] == rx  # none of them was used
        used = 0
        for _ in range(1200):  # 60 s of the genuine stream
            now += 50 * MS
            used += link.receive(*_status(freshness), now) is not None
            freshness += 1
        if not used:
            problems.append(f"{case}: no genuine status read in 60 s after the burst")
    assert not problems, problems


def test_fault_one_forged_status_hides_the_session_end_for_128_periods() -> None:
    """The two session-less statuses that end a session are judged by the
    8-bit rule against the *first* one heard since the last new bound status
    (the host's session-end evidence). One session-less status with host_link_ok 0 and
    a counter up to 127 ahead of the device's (forged: the device's
    session-less counter is public before the session; or a corrupt frame
    passing the session-less check with that bit, or the device's own last
    status before a reset) makes the device's genuine statuses STALE when it
    then ends the session: the host sees the end after k + 2 statuses for a
    frame k ahead instead of 2 (here 129: 6.4 s). Injected right after each
    bound status it costs one frame per period and waits for the end; in the
    meantime the host believes it holds a session the device has ended (its
    commands time out, it does not take over the device's fallback) and
    sees the device "lost". Measured: k = 1, 50, 127 -> 3, 52, 129 statuses.
    Fix (done): when a session-less end status is STALE against the evidence,
    start the evidence again from it (count 1): two genuine statuses in a
    row then always end the session, and a forger can only end it (which it
    can anyway), not hide the end."""
    device_counter = 100
    link = _host_in_session({STATUS: 500})
    assert link.receive(*_status(501)) is not None
    link.receive(*_status((device_counter + 127) % 256, session=None))  # the one forged frame
    statuses = 0
    while link.has_session and statuses < 300:  # the device ends the session
        link.receive(*_status((device_counter + statuses) % 256, session=None))
        statuses += 1
    assert statuses <= 3, f"the session end was seen after {statuses} session-less statuses"


def test_fault_a_device_reset_after_the_session_ended_hides_its_statuses(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Out of a session the host judges session-less frames by the 8-bit
    rule against what it heard last (docs/protocol.md item 7a), and a device
    reset restarts the device's counters at 0. After the device ended the
    session (heartbeat timeout: a host stall; or the host handed the patient
    to the fallback with ``close_session`` and keeps listening), a reset
    (watchdog, brown-out during the fallback) makes every status stale
    until the device's counter passes the host's: here 73 statuses (3.6 s;
    the SafetyStatus with reset_reason 3.5 s), during which the host has the
    device "lost" and cannot tell that it reset. Measured over the
    device's counter at the reset (the host listened 0..12 s before its
    session): for 129 of the 256 values the statuses are lost until the
    counter passes it, c + 2 statuses (up to 6.5 s); otherwise 1. The fault
    fixed for a reset *in* a session (tests/test_e2e_attack.py) remains out
    of one. Fix (done, its first form; the second status is read): as in a
    session, let two session-less frames of a stream in
    a row (the second 1..127 after the first) restart its counter, whatever
    the host heard before; or forget the session-less state of a stream whose
    frames have been stale for more than a few periods."""
    _fix_challenge(monkeypatch, 0x71D2E04B)
    d = Driver()
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY)  # type: ignore[arg-type]
    while d.now_us < 3_000_000:  # the host listens before its session
        d.now_us += 5_000
        _feed(link, d.fw.tick(d.now_us), d.now_us * 1000)
    sid = d.open_session()
    link.adopt_session(sid, 0)  # what connect() does
    _run(d, link, 500_000)
    while link.has_session and d.now_us < 10_000_000:  # the host stalls
        d.now_us += 5_000
        _feed(link, d.fw.tick(d.now_us), d.now_us * 1000)
    assert not link.has_session and d.fw.session is None
    for _ in range(100):  # 0.5 s session-less, heard
        d.now_us += 5_000
        _feed(link, d.fw.tick(d.now_us), d.now_us * 1000)
    d.fw = Firmware(d.fw.profile, d.fw.store, reset_reason=ResetReason.WATCHDOG)
    d.session = None
    sent, reset_seen_after = 0, None
    while reset_seen_after is None and d.now_us < 30_000_000:
        d.now_us += 5_000
        out = d.fw.tick(d.now_us)
        sent += sum(tx.name == "DeviceStatus" for tx in out)
        for msg in _feed(link, out, d.now_us * 1000):
            if msg.name == "DeviceStatus":
                reset_seen_after = sent
    # The first status after the reset is stale against what the host heard;
    # the second, one after it, restarts the stream (hal/e2e.py).
    assert reset_seen_after == 2, (
        f"after the reset the host read the device's status only after {reset_seen_after} "
        f"statuses: {link.counters.snapshot()}"
    )


def test_fault_another_nodes_connect_refusal_aborts_our_connect(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The host's ack dispatch took any session-less CommandAck for Connect as
    the refusal of *our* Connect (``acked_seq`` is not compared with our
    Connect's counter byte, which the device echoes), and ``_hello`` raises a
    refusal even when our challenge came too. On a shared CAN bus the device
    answers every node's Connect; a protocol-1 peer (or any node whose Connect
    is refused) connecting at the same moment makes our connect() raise
    BAD_VALUE/protocol_version, i.e. "the device speaks another version",
    which StimulatorClient.connect does not retry (only NOT_OWNER): the host
    cannot take over a fallback it meant to take over. Here the refusal of a
    v1 Connect (counter 7) arrives with our challenge (our Connect is
    counter 0). Rare (it needs another node's refused Connect within our
    100 ms wait) and on the safe side, but the wrong diagnosis sends the
    operator after a firmware version. Fix (done): a Connect refusal is ours only if
    its acked_seq is our Connect's counter byte (and prefer a challenge for
    our nonce over a refusal)."""
    _fix_challenge(monkeypatch, 0x1F83D9AB)
    d = Driver()
    wire = _Wire(d)
    link = HostLink(wire, pairing_key=VIRTUAL_DEVICE_KEY)  # type: ignore[arg-type]
    wire.link = link
    v1_peer = d.frame("Connect", {"host_nonce": 99, "protocol_version": 1}, 7, None)
    wire.extra = [v1_peer]
    try:
        link.connect()
    except CommandRejected as exc:
        pytest.fail(f"our connect refused by the answer to another node's Connect: {exc}")
    assert link.has_session and d.fw.session is not None


def test_fault_neighbouring_session_ids_share_their_words_across_epochs() -> None:
    """docs/protocol.md said: "Within one session the word never repeats ...;
    every single-bit difference in it, which a counter increment or a
    neighbouring session id mostly is, is detected"; hal/e2e.py: "a frame
    sealed with other high bits or another session fails the CRC
    (probability 255/256 per frame; single-bit differences ... always)".
    With the fold ``session_id ^ (freshness >> 8)``, session S at epoch e and
    session S' at epoch e ^ S ^ S' have the *same* word: every frame of one
    verifies for the other, deterministically. For S' = S + 1 (S even: one
    bit apart) every frame S sent at freshness 0..255 is a valid frame of S'
    at 256..511. A device built from the page with a counter or a time-based
    challenge would apply a session's recorded commands in the next one as
    soon as its command stream reaches the matching epoch.
    Fixed in the page (a requirement, since the fold stays): session ids are
    drawn uniformly at random (a CSPRNG), and (S, e), (S', e') share a word
    when S ^ e = S' ^ e'; the two sentences are corrected. This test pins
    both halves: the collision for related ids exists (so the requirement is
    needed), and this device's ids are unrelated (2 000 challenges: no two
    within 2^24 of each other by XOR, which a 2^24-epoch session would need)."""
    rng = np.random.default_rng(31)
    s = SESSION & ~1
    verified = 0
    for _ in range(256):
        freshness = int(rng.integers(0, 256))
        body = bytes(rng.integers(0, 256, 8, dtype=np.uint8))
        data = seal(SET_CHANNEL, body, freshness, s)
        verified += intact(SET_CHANNEL, data, s + 1, 256 + freshness)
    assert verified == 256, "the fold's collision for related session ids is what the page says"
    page = (Path(__file__).resolve().parent.parent / "docs" / "protocol.md").read_text()
    assert "uniformly at random" in page and "S ^ e = S' ^ e'" in page
    ids = [new_challenge(0, 0).value for _ in range(2000)]
    high = sorted(i >> 24 for i in ids)
    assert len(set(ids)) == len(ids)
    # ids sharing their top byte could meet within 2^24 epochs: about
    # 2000^2 / 2 / 256 = 7 800 pairs share it by chance; what must not happen
    # is a run of neighbours (a counter or a clock).
    assert max(b - a for a, b in itertools.pairwise(sorted(ids))) > 1 << 20
    assert len(set(high)) > 200, "challenges cluster: not uniformly random"


def test_fault_another_hosts_session_less_command_runs_as_the_owners(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The device's side of the first fault here: a second host's
    session-less command (it has no session, e.g. it retries SetChannel
    after its Connect was refused) that happens to verify for the owner's
    session (for half of the (session, epoch) words, 1 in 128 of the frames:
    s·(x^32 + 1) reaches only half the CRC values) with its counter byte
    2..127 ahead of the owner's command stream was applied as the owner's
    command, and moved the owner's stream past its genuine commands (each
    then stale: re-acked from memory, never applied). Fixed (sim/firmware.py
    ``_command``): a command that verifies session-less too and would skip
    commands is refused and nothing moves; the owner's next command is
    applied as usual."""
    rng = np.random.default_rng(41)
    found = None
    while found is None:
        sid = int(rng.integers(1, 1 << 32))
        _fix_challenge(monkeypatch, sid)
        d = Driver()
        d.connect_and_arm()
        assert d.fw.session is not None and d.fw.session.session_id == sid
        last = d.fw.session.freshness.last_rx(COMMAND_STREAM)
        assert last is not None
        for current in range(1, 60):
            fid, packed = catalog.pack("SetChannel", {**OFF, "current_ma": float(current)})
            for delta in range(2, 128):
                data = seal(fid, packed, (last + delta) & 0xFF)  # the second host's
                if intact(fid, data, sid, last + delta):
                    found = d, (fid, data)
                    break
            if found is not None:
                break
    d, frame = found
    assert d.fw.session is not None
    applied = d.fw.counts.get("commands_applied", 0)
    d.send(frame)
    assert d.fw.counts.get("commands_applied", 0) == applied, "a session-less command ran"
    assert d.fw.session.freshness.last_rx(COMMAND_STREAM) == last, "the owner's stream moved"
    d.send(d.frame("SetChannel", OFF))
    assert d.fw.counts.get("commands_applied", 0) == applied + 1, "the owner's command refused"


# ============================================================ withstood attacks
def test_withstands_an_estop_ack_is_taken_only_for_a_stop_that_landed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """ "Can a host be made to believe an e-stop landed when it did not?" Not
    by faults: the session-less copy lands when the device has already ended
    our session and another host owns it, and the ack the host takes is that
    stop's (the device acks only an EmergencyStop it honoured); a late or
    replayed ack of an earlier stop (another counter byte) is not taken for
    a stop that did not get through; no 1-, 2- or 3-bit corruption of a
    session-less NOT_OWNER refusal carrying the e-stop's counter byte is
    taken as its ack (HD 4 of the session-less check: SetChannel 0x100 and
    EmergencyStop 0x010 differ in two acked_id bits). (A node that can
    inject can forge the ack, CRC-8 being public: docs/threat-model.md.)"""
    # 1. The stop does not get through; an earlier stop's ack is replayed.
    _fix_challenge(monkeypatch, 0x6A09E667)
    d = Driver()
    d.connect_and_arm()
    d.stand()
    assert d.session is not None
    sid = d.session.session_id
    wire = _Wire(d)
    host = HostLink(
        wire,  # type: ignore[arg-type]
        LinkTiming(ack_timeout_s=0.001, max_retries=1),
        pairing_key=VIRTUAL_DEVICE_KEY,
    )
    wire.link = host
    assert sid is not None
    host.adopt_session(sid)
    wire.reach = False
    with pytest.raises(CommandTimeout):
        host.emergency_stop(1)  # a stop sent before (its ack is what gets replayed)
    earlier = wire.sent[-1][1][1]  # its counter byte
    assert d.fw.state is DeviceState.ARMED
    fid, packed = catalog.pack(
        "CommandAck",
        {"acked_id": ESTOP, "acked_seq": earlier, "code": 0, "detail": 0, "detail_channel": 0},
    )
    wire.reach, wire.replay = False, [(fid, seal(fid, packed, 5)), (fid, seal(fid, packed, 5, sid))]
    with pytest.raises(CommandTimeout):
        host.emergency_stop(1)
    assert d.fw.state is DeviceState.ARMED and host.counters["unmatched_acks"] >= 1
    # 2. A stale session: the device ended it, another host owns the device.
    wire.reach, wire.replay = True, []
    d.advance(300_000, heartbeat_every_us=None)
    _fix_challenge(monkeypatch, 0xBB67AE85)
    d.open_session(nonce=9)
    ack = host.emergency_stop(1)
    state: DeviceState = d.fw.state
    assert state is DeviceState.ESTOP and not d.fw.estop_by_owner
    assert int(ack.signals["acked_id"]) == ESTOP

    # 3. Corrupted refusals never complete the e-stop's wait.
    counter = 42
    fid, packed = catalog.pack(
        "CommandAck",
        {
            "acked_id": SET_CHANNEL,
            "acked_seq": counter,
            "code": int(NackCode.NOT_OWNER),
            "detail": 0,
            "detail_channel": 0,
        },
    )
    refusal = fid, seal(fid, packed, 17)
    bits = list(range(11)) + [16 + b for b in range(64)]

    def flip(frame: Frame, positions: tuple[int, ...]) -> Frame:
        raw = bytearray(frame[0].to_bytes(2, "little") + frame[1])
        for bit in positions:
            raw[bit // 8] ^= 1 << (bit % 8)
        return min(int.from_bytes(raw[:2], "little"), 0x7FF), bytes(raw[2:])

    acked_id_bits = [32 + b for b in range(16) if (SET_CHANNEL ^ ESTOP) >> b & 1]
    patterns: list[tuple[int, ...]] = [(b,) for b in bits]
    patterns += [(a, b) for i, a in enumerate(bits) for b in bits[i + 1 :]]
    patterns += [(*acked_id_bits, b) for b in bits if b not in acked_id_bits]
    corrupted = [flip(refusal, positions) for positions in patterns]
    refusals = _OnEstop(counter, corrupted)
    link = HostLink(
        refusals,  # type: ignore[arg-type]
        LinkTiming(ack_timeout_s=0.001, max_retries=0),
        pairing_key=VIRTUAL_DEVICE_KEY,
    )
    refusals.link = link
    link.adopt_session(SESSION, 0)
    while not refusals.delivered:  # stops until one carries the counter byte
        with pytest.raises(CommandTimeout):
            link.emergency_stop(1)


class _OnEstop:
    """A transport that answers the first EmergencyStop with counter byte
    ``counter`` with ``frames`` (handed to the host's receiver before it
    waits) and nothing else."""

    description = "on-estop"

    def __init__(self, counter: int, frames: list[Frame]) -> None:
        self.counter = counter
        self.frames = frames
        self.counters = LinkCounters()
        self.link: HostLink | None = None
        self.delivered = False

    def send(self, frame_id: int, data: bytes) -> None:
        assert self.link is not None
        if frame_id != ESTOP or data[1] != self.counter:
            return
        if not self.delivered:
            self.delivered = True
            for frame in self.frames:
                self.link.receive(*frame)


class _LateChallenges:
    """A device that answers our Connects, with others' answers first: the
    first Connect is lost and another host's challenge (nonce 0x7777) comes
    instead; with the second comes the late answer to ``previous`` (our
    first attempt's nonce), then the device resets and answers ours."""

    description = "late-challenges"

    def __init__(self, driver: Driver, previous: int) -> None:
        self.driver = driver
        self.previous = previous
        self.counters = LinkCounters()
        self.link: HostLink | None = None
        self.connects = 0
        self.offered: int | None = None  # the challenge the device gave us

    def _deliver(self, out: list[Tx]) -> list[Tx]:
        assert self.link is not None
        for tx in out:
            deliver(self.link, tx)
        return out

    def send(self, frame_id: int, data: bytes) -> None:
        d = self.driver
        if frame_id == catalog.frame_id("Connect"):
            self.connects += 1
            if self.connects == 1:
                self._deliver(d.send(_connect(d, 0x7777)))
                return
            self._deliver(d.send(_connect(d, self.previous)))
            d.fw = Firmware(d.fw.profile, d.fw.store, reset_reason=ResetReason.WATCHDOG)
            out = self._deliver(d.send((frame_id, bytes(data))))
            offered = next(tx for tx in out if tx.name == "SessionChallenge")
            self.offered = int(offered.signals["challenge"])
            return
        self._deliver(d.send((frame_id, bytes(data))))


class _Nonces:
    """A host's random source (hal/entropy.py) that draws the given values,
    in order, each cut to the bits asked for."""

    def __init__(self, *values: int) -> None:
        self._values = iter(values)

    def randbits(self, n_bits: int) -> int:
        return next(self._values) & ((1 << n_bits) - 1)

    def token_bytes(self, n_bytes: int) -> bytes:
        raise AssertionError("a host link draws no bytes")


def test_withstands_challenges_for_other_nonces_and_late_challenges() -> None:
    """A SessionChallenge is matched by our fresh nonce only: another host's
    challenge and the late answer to our previous attempt are not taken; ours
    is, whatever its counter byte (the device may have reset)."""
    ours, previous = 0x1234, 0x4321
    # The first attempt's whole nonce (its low 16 bits are neither the other
    # host's nor ours), then our two attempts' low 16 bits.
    nonces = _Nonces(0x0123_4567_89AB_1111, previous, ours)
    wire = _LateChallenges(Driver(), previous)
    link = HostLink(
        wire,  # type: ignore[arg-type]
        LinkTiming(ack_timeout_s=0.02, max_retries=1),
        pairing_key=VIRTUAL_DEVICE_KEY,
        entropy=nonces,
    )
    wire.link = link
    link.connect()
    # The first attempt was answered by another host's challenge only: not
    # taken, so it was retried; the second took ours, not the late answer
    # to the first, from the device that had reset meanwhile.
    assert link.counters["retries"] == 1
    assert wire.offered is not None and link.session_id == wire.offered


def test_withstands_outages_when_the_pace_falls_rises_a_little_or_is_unknown() -> None:
    """The pace bound lets a genuine outage recover when the stream slowed
    during it (a channel switched off), sped up within the margin (80 to
    92 pulses/s), or had been heard for less than MIN_SPAN (pace unknown:
    the ceiling applies)."""
    cases = {"slower": (5.0, 80.0, 20.0), "15 % faster": (5.0, 80.0, 92.0), "new": (0.3, 80, 80)}
    for name, (heard_s, before_hz, during_hz) in cases.items():
        link = _host(SESSION)
        now, f = 0, 0
        for _ in range(int(heard_s * before_hz)):
            now += int(1e9 / before_hz)
            assert link.receive(*_pulse(f, now // 1000), now) is not None
            f += 1
        for _ in range(int(8.0 * during_hz)):  # an 8 s one-way outage
            now += int(1e9 / during_hz)
            f += 1
        back = []
        for _ in range(4):
            now += int(1e9 / during_hz)
            back.append(link.receive(*_pulse(f, now // 1000), now) is not None)
            f += 1
        assert back == [False, True, True, True], (name, back, link.counters.snapshot())


def test_withstands_a_flood_between_the_frames_of_a_heard_stream() -> None:
    """Once a stream's pace is known, frames injected between the device's
    (200 of an old session's statuses between each two, 4 000 frames/s)
    cannot raise ``min_new``: it is capped by what the stream can have sent
    since it was last read. Every genuine status is read. (While the pace is
    unknown they can: test_fault_frames_injected_after_an_outage_...)"""
    rng = np.random.default_rng(8)
    link = _host(SESSION)
    now = 0
    read = 0
    for freshness in range(20):  # 1 s: the pace is known
        now += 50 * MS
        assert link.receive(*_status(freshness), now) is not None
    for freshness in range(20, 40):
        now += 50 * MS
        read += link.receive(*_status(freshness), now) is not None
        for _ in range(200):
            replayed = _status(int(rng.integers(0, 3000)), session=0x0BAD5EED)
            link.receive(*replayed, now)
    assert read == 20, link.counters.snapshot()


def test_withstands_session_less_frames_in_a_session_that_do_not_end_it() -> None:
    """In a session: session-less statuses with host_link_ok 1 never count
    towards its end, a session-less SafetyStatus reaches nobody, repeats of
    the first end status are not the second; the device's second genuine
    end status ends it."""
    link = _host_in_session({STATUS: 500})
    seen: list[str] = []
    link.subscribe(lambda msg, _now: seen.append(msg.name))
    fid, packed = catalog.pack("DeviceStatus", LIVE_STATUS)
    for counter in range(30, 40):
        link.receive(fid, seal(fid, packed, counter))
    fid, packed = catalog.pack("SafetyStatus", {}, strict=False)
    link.receive(fid, seal(fid, packed, 3))
    assert link.has_session and not seen
    first = _status(40, session=None)
    for _ in range(5):
        link.receive(*first)
    assert link.has_session
    link.receive(*_status(41, session=None))
    assert not link.has_session and link.session_lost


def test_withstands_a_session_end_heard_for_a_session_that_was_replaced() -> None:
    """The helper's latent hazard: the receive thread counts the end of the
    session it held when the frame arrived; if connect() on another thread
    opened a new session meanwhile, that count must not end the new one.
    Now the receive step and connect()'s swap take the same lock, so a frame
    is judged whole against one session: the second end status, heard after
    the swap, is the new session's first and does not end it."""
    link = _host_in_session({STATUS: 500})
    assert link.has_session and link.receive(*_status(501)) is not None
    link.receive(*_status(40, session=None))  # the first end status, counted
    link.adopt_session(0x0DDBA11)  # what connect() does, elsewhere
    msg = catalog.unpack(*_status(41, session=None), 41, False)
    assert msg.signals["host_link_ok"] == 0
    link.receive(*_status(41, session=None))  # the second, heard after the swap
    assert link.session_id == 0x0DDBA11 and link.has_session and not link.session_lost
