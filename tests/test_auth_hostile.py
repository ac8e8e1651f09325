"""Protocol 3 against the attacks that beat protocol 2 (issue 28): a hostile
node on the link replays, hijacks, forges the owner and brute-forces the
tag. In each, nothing it sends is applied and the owner's session survives
(its next command is acked, its outputs are what it set).

The cases run in simulated time (the device, the owner and the hostile
node on one clock and one in-memory bus: tests/sim_peer.py), so a loaded
machine cannot change a result. Each class also runs once on every real
line the device has (issue 28's Show: serial, TCP and CAN), a short smoke
alone in the exclusive phase: a pty, TCP, a virtual CAN bus and SLCAN over
a pty. On a bus the hostile node is a second node; on a point-to-point line
(pty, TCP, SLCAN's pty) a tap on the owner's port.

Forged EMG targets the host, not the device: on a bus a second node reaches
the host (the in-memory bus and a tap on the owner's port carry host frames
to the device only), so its smoke runs on the virtual CAN bus; its cases
run in simulated time through the host's receive path (tests/test_emg_tags.py)."""

from __future__ import annotations

import random
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager

import numpy as np
import pytest

from hal.auth import STREAM_COMMANDS, TAG_BITS, VIRTUAL_DEVICE_KEY, SessionKey
from hal.catalog import load_catalog
from hal.e2e import seal
from hal.protocol import RESET_CONFIRM, DeviceState, NackCode
from tests.backends import device_process, inprocess_can_virtual
from tests.firmware_driver import Driver
from tests.raw_peer import ANSWER_S, Frame, RawPeer
from tests.sim_peer import SIM_PREFIX, open_peer, sim_device
from tests.test_hostile_peer import owned, reported, set_ch

catalog = load_catalog()
BRUTE_FORCE_S = 2.0
# In simulated time the device verifies every try (none is lost to a full
# line), so 0.3 s at the bus's rate is ~300 tries, past the 100 the test
# asks for, on the same branches: 2 s was 2 000 tries and 14 s of a loaded
# machine's time.
SIM_BRUTE_FORCE_S = 0.3
# Two 8-byte frames (~2 x 130 bits) at 500 kbit/s: 0.52 ms a try at the bus's full rate.
CAN_PAIR_S = 0.00052
# A pty and serial over TCP stand for a serial line: two frames of up to 18
# bytes at its fastest, 1 Mbaud (100 kB/s), are 0.36 ms a try. Neither has a
# rate of its own. A pty forger unpaced reached 6 800 tries a second once
# sealing got cheaper (stop 32): 245 kB/s, the device's whole drain, and the
# owner's session ended in 2 of 3 runs. Loopback TCP has no
# rate of its own either, and a socket's buffer takes megabytes before the writer
# blocks: a forger unpaced on the owner's own connection queued ~28 000
# frames a second, twice what the device drains (256 bytes a millisecond),
# so the owner's heartbeats waited behind them past the device's timeout and
# the fallback took the patient. That is jamming, not a forged tag, and it
# ends safely; it is not what this test measures (docs/threat-model.md).
SERIAL_PAIR_S = 0.00036


def can_device() -> AbstractContextManager[str]:
    return inprocess_can_virtual("auth")


SIM = "memory-simtime"
BACKENDS: dict[str, Callable[[], AbstractContextManager[str]]] = {
    "serial-pty": lambda: device_process("--serial", "pty"),
    "serial-tcp": lambda: device_process("--tcp", "127.0.0.1:0"),
    "can-virtual": can_device,
    "can-slcan": lambda: device_process("--can", "slcan"),
    SIM: sim_device,
}
# Device and peers are threads of this process on real timeouts: run alone
# (python -m tests, phase 2).
REAL = pytest.mark.exclusive
SIM_TIME = pytest.param(SIM, marks=pytest.mark.sim_time)
# Every kind of line the device has, each a smoke run alone (phase 2), and
# the in-memory bus in simulated time, where the cases are judged.
EVERY_LINE = [
    pytest.param("can-virtual", marks=REAL),
    pytest.param("can-slcan", marks=REAL),
    pytest.param("serial-pty", marks=REAL),
    pytest.param("serial-tcp", marks=REAL),
    SIM_TIME,
]


# A device process lives for all of its line's tests, as a real device lives
# between sessions (issue 27: a process start is about 0.7 s of CPU and a
# READY wait, and these run alone in the exclusive phase): twelve starts
# became three. ``line_device`` is module-scoped and parametrized, so pytest runs
# every test of one line before the next and ends each device before it
# starts the next one (an idle device process still takes CPU from the
# real-time tests beside it). Each test gets its device settled: the last
# owner's session over (its heartbeats stopped: the device's timeout),
# seated and disarmed (``settled``). The in-process lines start afresh each
# test.
PROCESS_LINES = ("serial-pty", "serial-tcp", "can-slcan")
SETTLE_S = 5.0  # the device's 250 ms heartbeat timeout, on a loaded machine


@pytest.fixture(scope="module", params=EVERY_LINE)
def line_device(request: pytest.FixtureRequest) -> Iterator[tuple[str, str | None]]:
    """The line's name, and its device process's address (None: in-process,
    started by ``address`` for each test)."""
    name = str(request.param)
    if name in PROCESS_LINES:
        with BACKENDS[name]() as addr:
            yield name, addr
    else:
        yield name, None


def settled(address: str) -> str:
    """``address`` once its device reports no host and DISARMED (what the
    last test's owner left ends on the device's own timeout)."""
    p = open_peer(address)
    try:
        p.wait(
            lambda m: (
                m.name == "DeviceStatus"
                and m.signals["state"] == DeviceState.DISARMED
                and not m.signals["host_link_ok"]
            ),
            SETTLE_S,
        )
    finally:
        p.close()
    return address


@pytest.fixture
def address(line_device: tuple[str, str | None]) -> Iterator[str]:
    name, shared = line_device
    if shared is not None:
        yield settled(shared)
        return
    with BACKENDS[name]() as addr:
        yield addr


def on_a_bus(address: str) -> bool:
    """A CAN bus and the in-memory bus carry more than one node; a
    point-to-point line (pty, TCP, an SLCAN adapter's pty) only the owner's
    port."""
    return address.startswith(("can:virtual:", "can:socketcan:", SIM_PREFIX))


@contextmanager
def owner_and_node(address: str) -> Iterator[tuple[RawPeer, RawPeer]]:
    """The owner and a hostile node on the same link: on a bus a second
    node of the bus; on a point-to-point line the owner's own port (a tap
    that injects)."""
    owner = open_peer(address)
    node = open_peer(address) if on_a_bus(address) else owner
    try:
        owner.status(2.0)
        yield owner, node
    finally:
        if node is not owner:
            node.close()
        owner.close()


def forged(p: RawPeer, node: RawPeer, name: str, tag: int, **signals: float) -> list[Frame]:
    """``name`` sealed (CRC) for the owner's session at the owner's next
    command freshness, everything a watcher of the link knows, and an
    Authenticator with a guessed tag."""
    assert p.session is not None and p.session.session_id is not None
    freshness = p.session.peek_tx("commands")
    fid, packed = catalog.pack(name, signals, strict=False)
    frame = fid, seal(fid, packed, freshness, p.session.session_id)
    aid, apacked = catalog.pack("Authenticator", {"tagged_id": fid, "tag": tag})
    auth = aid, seal(aid, apacked, frame[1][1])
    for f in (frame, auth):
        node.transport.send(*f)
    return [frame, auth]


def line_frame_s(address: str) -> float:
    """The time one frame takes at the line's own rate (half a try): none on
    a pty, which blocks a writer that outruns it. The in-memory bus has no
    rate, and its device drops what outruns its link budget, so it is given
    a CAN bus's (unpaced, the 256 frames below were dropped there, and the
    replay was never an epoch later)."""
    if address.startswith(("can:", SIM_PREFIX)):
        return CAN_PAIR_S / 2
    if address.startswith("serial:socket://"):
        return SERIAL_PAIR_S / 2
    return 0.0


def inject(address: str, p: RawPeer, node: RawPeer, frames: list[Frame]) -> None:
    """``frames`` sent by the hostile node at the line's rate: a recording
    replayed, not a flood (that is a jam: docs/threat-model.md)."""
    frame_s = line_frame_s(address)
    for frame in frames:
        node.transport.send(*frame)
        if frame_s:
            p.pause(frame_s)


def alive(p: RawPeer) -> bool:
    """The owner's session lives: its next command is acked."""
    return p.cmd("SetSequence", channel=6, offset_us=0) is NackCode.ACK


# ------------------------------------------------------------ replays
def test_replays_within_and_across_sessions_never_apply(address: str) -> None:
    with owner_and_node(address) as (p, node):
        owned(p)
        start = len(p.sent)
        assert set_ch(p, 3, 120) is NackCode.ACK
        assert set_ch(p, 3, 0) is NackCode.ACK
        recorded = list(p.sent[start:])  # frames with their Authenticators
        hot = recorded[:2]
        # Past the 8-bit window and a whole epoch: the low byte is "next" again.
        # At the line's rate, so on a real line none is lost to the device's
        # link budget (a lost one would leave its counter an epoch short).
        for _ in range(256):
            last = p.send(p.frame("SetSequence", {"channel": 6, "offset_us": 0}))
            if frame_s := line_frame_s(address):
                p.pause(2 * frame_s)
        assert p.ack_for(last) is not None
        inject(address, p, node, hot)
        p.pause(0.2)
        assert reported(p, 3) == 0, "a frame of the last epoch applied"
        assert alive(p)
        # Across sessions: close, open a new one, replay the whole recording.
        assert p.cmd("Arm", armed=0) is NackCode.ACK
        everything = list(p.sent)
        assert p.cmd("CloseSession", reason=0) is NackCode.ACK
        p.stop_heartbeats()
        p.session = None
        owned(p)
        inject(address, p, node, everything)
        p.pause(0.3)
        assert reported(p, 3) == 0, "a frame of the last session applied"
        assert alive(p)


@pytest.mark.sim_time
def test_any_number_of_epochs_later_a_recorded_tag_fails() -> None:
    """On the device, one and two epochs on (every frame is re-read at the
    freshness of now); for the tag itself, any of 1 000 epochs on."""
    d = Driver()
    d.connect_and_arm()
    frame = d.frame(
        "SetChannel", {"channel": 3, "current_ma": 60, "pulse_width_us": 300, "frequency_hz": 20}
    )
    assert d.code(d.send(frame)) is NackCode.ACK
    assert d.set(3, 0) is NackCode.ACK
    for _epoch in (1, 2):
        while d.session is not None and d.session.peek_tx("commands") & 0xFF != frame[1][1]:
            assert d.cmd("SetSequence", channel=6, offset_us=0) is NackCode.ACK
        assert d.send(frame) == [], "a replayed frame was answered"
        assert d.fw.channels[3].target_ma == 0
        assert d.cmd("SetSequence", channel=6, offset_us=0) is NackCode.ACK
    # Dropped and counted: by the CRC mostly, by the tag when the CRC collides.
    counts = d.fw.counts
    assert counts.get("auth_failures", 0) + counts.get("foreign_frames", 0) >= 2
    assert d.fw.session is not None
    key = SessionKey.derive(VIRTUAL_DEVICE_KEY, 0xC0FFEE42, 1)
    tag = key.tag(*frame, STREAM_COMMANDS, 261)
    assert not any(key.verify(*frame, STREAM_COMMANDS, 261 + 256 * k, tag) for k in range(1, 1001))


# ------------------------------------------------ hijack and forged owner
def test_a_watcher_of_the_link_cannot_hijack_or_forge_the_owner(address: str) -> None:
    """It saw the challenge and every frame since, so it seals CRCs for the
    session at the right freshness (what took over protocol 2): without the
    key its Reset, Arm and SetChannel are dropped unanswered, it cannot
    open a session, and the owner carries on. Its EmergencyStop works, as
    anyone's must."""
    with owner_and_node(address) as (p, node):
        owned(p)
        assert set_ch(p, 3, 0) is NackCode.ACK
        start = len(p.seen)
        forged(p, node, "EmergencyStop", 0, source=1)
        p.wait(lambda m: m.name == "DeviceStatus" and m.signals["state"] == DeviceState.ESTOP)
        for name, signals in (
            ("ResetEmergencyStop", {"confirm": RESET_CONFIRM}),
            ("Arm", {"armed": 1}),
            (
                "SetChannel",
                {"channel": 3, "current_ma": 110, "pulse_width_us": 300, "frequency_hz": 20},
            ),
        ):
            sent = forged(p, node, name, node.entropy.randbits(TAG_BITS), **signals)
            assert p.ack_for(sent[0], 0.3, start) is None, f"forged {name} was answered"
        status = p.status()
        assert status.signals["state"] == DeviceState.ESTOP and status.signals["host_link_ok"]
        assert reported(p, 3) == 0
        # A new session with the observed challenge: none while one is open.
        other = open_peer(address) if on_a_bus(address) else None
        if other is not None:
            try:
                assert other.open_session() is NackCode.NOT_OWNER
            finally:
                other.close()
        # The owner: its reset and commands still go through.
        assert p.cmd("ResetEmergencyStop", confirm=RESET_CONFIRM) is NackCode.ACK
        assert p.cmd("Arm", armed=1) is NackCode.ACK
        assert alive(p)


def test_a_host_without_the_key_cannot_open_a_session(address: str) -> None:
    p = open_peer(address, pairing_key=bytes(16))
    try:
        p.status(2.0)
        challenge, _ = p.hello()
        assert challenge is not None
        p.session = None
        code, fld = p.exchange(p.frame("SessionOpen", {"host_nonce_hi": 7}, session=None))
        # Sealed session-less: not for the challenge on offer.
        assert code is NackCode.BAD_SESSION, (code, fld)
        assert p.open_session() is NackCode.NOT_PAIRED
    finally:
        p.close()


# ------------------------------------------------------------ brute force
def test_cmac_brute_force_at_the_lines_rate_applies_nothing(address: str) -> None:
    with owner_and_node(address) as (p, node):
        owned(p)
        assert set_ch(p, 3, 0) is NackCode.ACK
        tries = 0
        # A CAN bus has a rate of its own; the in-memory bus has none, so it
        # is given a CAN bus's (and its clock moves only when paused).
        paced = address.startswith(("can:", SIM_PREFIX))
        force_s = SIM_BRUTE_FORCE_S if address.startswith(SIM_PREFIX) else BRUTE_FORCE_S
        end = p.now_s() + force_s
        # The forger's guesses: its own random source (a simulated-time
        # world's is seeded, so the run replays).
        tag = node.entropy.randbits(TAG_BITS)
        while p.now_s() < end:
            try:
                forged(
                    p,
                    node,
                    "SetChannel",
                    (tag + tries) & 0xFFFFFFFF,
                    channel=3,
                    current_ma=90,
                    pulse_width_us=300,
                    frequency_hz=20,
                )
            except OSError:
                continue  # the line is full: that is its rate
            tries += 1
            if paced:
                # A real bus arbitrates: the owner's heartbeat (id 0x080)
                # wins over the forger's 0x0F4 and 0x100. The virtual bus
                # does not, so the forger leaves the half a bus carries.
                p.pause(CAN_PAIR_S)
            elif address.startswith("serial:"):
                p.pause(SERIAL_PAIR_S)
        print(
            f"\nCMAC brute force on {address}: {tries} forged tags in {force_s:g} s "
            f"({tries / force_s:.0f}/s); expected tries for one success 2^31"
        )
        p.pause(0.3)
        assert tries > 100
        assert reported(p, 3) == 0
        assert p.status().signals["host_link_ok"]
        assert alive(p)
        assert set_ch(p, 3, 20) is NackCode.ACK


# ------------------------------------------------------------- EMG batches
def _forged_emg(session_id: int, freshness: int) -> Frame:
    """An EmgSamples a watcher of the bus seals right (the session id is the
    challenge on the bus, the freshness the stream's next) with its own
    samples: 60 mV, far above any M-wave."""
    fid, packed = catalog.pack(
        "EmgSamples", {"channel": 1, "sample_index": 0, "sample0": 30000, "sample1": 30000}
    )
    return fid, seal(fid, packed, freshness, session_id)


# On ``line_device`` too (no process on a virtual CAN bus), so that it runs
# among that line's tests, never beside another line's idle device process.
@pytest.mark.parametrize(
    "line_device", [pytest.param("can-virtual", marks=REAL)], indirect=True, scope="module"
)
def test_forged_emg_on_the_bus_never_reaches_the_host_s_assembler(
    line_device: tuple[str, str | None],
) -> None:
    """The host is the target: a second node on the bus sends EmgSamples
    sealed for the owner's session at the stream's next freshness values,
    each run closed by a DeviceAuthenticator for 0x600 with a guessed tag
    (hal/emg_tags.py). No forged sample reaches the EMG assembler, the
    failures are counted, and the owner's EMG goes on."""
    from hal.emg_link import from_count
    from hal.profile import default_hardware_profile
    from stimulator.clients.client import StimulatorClient

    line, _ = line_device
    emg_id = catalog.frame_id("EmgSamples")
    rng = random.Random(28)
    with BACKENDS[line]() as addr, StimulatorClient.open(addr, default_hardware_profile()) as stim:
        node = open_peer(addr)
        try:
            stim.set_emg_stream([1], 2500)
            assert stim.link.wait_alive(ANSWER_S)
            node.pause(0.3)
            before = len(stim.emg.drain())
            assert before > 0
            session_id = stim.link.session_id
            assert session_id is not None
            sent = 0
            end = node.now_s() + 0.5
            while node.now_s() < end:
                position = stim.link.receive_view().position(emg_id) or 0
                for k in range(1, 9):
                    node.transport.send(*_forged_emg(session_id, position + k))
                aid, apacked = catalog.pack(
                    "DeviceAuthenticator", {"tagged_id": emg_id, "tag": rng.getrandbits(32)}
                )
                node.transport.send(aid, seal(aid, apacked, (position + 8) & 0xFF))
                sent += 9
                node.pause(9 * CAN_PAIR_S / 2)
            node.pause(0.3)
            blocks = stim.emg.drain()
            counters = stim.link.counters
            print(f"forged EMG frames and tags sent: {sent}; counters {dict(counters.snapshot())}")
            forged_mv = from_count(30000)
            assert blocks, "the owner's EMG stopped"
            assert all(np.nanmax(np.abs(b.samples_mv)) < forged_mv / 2 for b in blocks)
            assert counters["device_tag_failures"] > 0
            assert stim.link.has_session
        finally:
            node.close()
