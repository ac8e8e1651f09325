"""Protocol 3 (docs/protocol.md "Pairing", "Authentication", "Sessions") by
the doc peer, a host written from the page alone, against the virtual device
as a black box: `python -m sim.device_main` started as README says (`--tcp`,
`--can slcan`, `--unpaired`, `--pair-button`, SIGUSR2 for the button), reached
over TCP and over SLCAN on a pty.

The peer pairs its own random key: nothing here uses the device's factory
key. The hostile node is the peer's own link on
TCP (the one client the device talks to; a second connection is closed, see
below) and a second writer on the SLCAN adapter's line (a second CAN node:
the adapter cannot tell writers apart, page "SLCAN"). It has seen every frame
the owner sent (`HostPeer.sent`) and the challenge, never the pairing key.
"""

from __future__ import annotations

import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import pytest

from tests.doc_peer import pairing
from tests.doc_peer.auth import STREAM_COMMANDS, STREAM_HEARTBEATS, session_key, tag, tag_input
from tests.doc_peer.catalog import (
    BY_NAME,
    RESET_CONFIRM,
    Code,
    Detail,
    ErrorFlag,
    EstopSource,
    State,
    pack_signals,
    unpack_signals,
)
from tests.doc_peer.codec import encode_frame
from tests.doc_peer.configs import QUAD_L, walking_config
from tests.doc_peer.e2e import claims_session, seal, verifies
from tests.doc_peer.links import Injector, slcan_line
from tests.doc_peer.peer import (
    AUTH_ID,
    PAIR_ID,
    Ack,
    HostPeer,
    Received,
    SessionRefused,
    authenticator,
)

READY_TIMEOUT_S = 20.0
HEARTBEAT_PERIOD_S = 0.025
# Long enough for the virtual device (one 0.5 ms loop) on a loaded 2-core
# machine; a refusal by silence is waited for this long.
SILENCE_S = 0.4
# The page's brute force: a serial line at its fastest, 1 Mbaud, carries
# "~2 800 pairs/s"; faster than the line is jamming, which the page says
# ends in the fallback. The hostile sends at most that, for BRUTE_FORCE_S.
BRUTE_FORCE_S = 1.0
LINE_PAIRS_PER_S = 2800
WORKED_KEY = bytes(range(16))
WORKED_SESSION = 0xC0FFEE42
WORKED_NONCE = 0x0123456789AB1234
ARM_ID = 0x103
RESET_ID = 0x105
SET_SEQUENCE_ID = 0x102
CLOSE_ID = 0x0F3
OPEN_ID = 0x0F2
ESTOP_ID = 0x010

TRANSPORTS = {"tcp": ("--tcp", "127.0.0.1:0"), "slcan": ("--can", "slcan")}


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def _word(name: str, **raw: int) -> int:
    return pack_signals(BY_NAME[name], raw)


# -- the page's worked bytes, without a device -------------------------------


def test_worked_pairing_bytes() -> None:
    frames = [
        seal(PAIR_ID, _word("Pair", step=step, data=data), counter, None)
        for counter, (step, data) in enumerate(pairing.steps(WORKED_KEY))
    ]
    assert frames == [
        h("48 00 00 00 00 01 02 03"),
        h("33 01 01 00 04 05 06 07"),
        h("be 02 02 00 08 09 0a 0b"),
        h("c5 03 03 00 0c 0d 0e 0f"),
        h("43 04 04 00 86 71 90 be"),
    ]
    assert pairing.check_value(WORKED_KEY) == 0xBE907186
    assert encode_frame(PAIR_ID, frames[0]) == h(
        "00 02 f5 03 08 48 01 01 01 08 01 02 03 80 5d e1 68 00"
    )
    ack = seal(0x020, _word("CommandAck", acked_id=PAIR_ID, acked_seq=4), 9, None)
    assert ack == h("77 09 f5 00 04 00 00 00")


def test_worked_authenticator_bytes() -> None:
    key = session_key(WORKED_KEY, WORKED_SESSION, WORKED_NONCE)
    assert key == h("ad 5f a9 26 01 e7 2a e6 ce b5 c4 88 e7 66 81 ae")
    session_open = h("2c 00 ab 89 67 45 23 01")
    assert tag_input(OPEN_ID, session_open, WORKED_SESSION, STREAM_COMMANDS, 0) == h(
        "46 45 53 33 f2 00 2c 00 ab 89 67 45 23 01 42 ee ff c0 00 00 00 00 00"
    )
    value = tag(key, OPEN_ID, session_open, WORKED_SESSION, STREAM_COMMANDS, 0)
    auth = authenticator(OPEN_ID, session_open[1], value)
    assert auth == h("af 00 f2 00 e7 c4 8a 4d")
    assert encode_frame(AUTH_ID, auth) == h("00 02 f4 03 08 af 02 f2 09 e7 c4 8a 4d 7a 9d 9a 61 00")
    heartbeat = h("e6 00 e8 03 00 00 00 00")
    value = tag(key, 0x080, heartbeat, WORKED_SESSION, STREAM_HEARTBEATS, 0)
    assert authenticator(0x080, heartbeat[1], value) == h("da 00 80 00 e8 8f 16 d5")
    # SetChannel at freshness 261: the tag covers the full freshness.
    set_channel = h("8b 05 81 3e 96 c8 00 00")
    assert tag_input(0x100, set_channel, WORKED_SESSION, STREAM_COMMANDS, 261) == h(
        "46 45 53 33 00 01 8b 05 81 3e 96 c8 00 00 42 ee ff c0 00 05 01 00 00"
    )
    value = tag(key, 0x100, set_channel, WORKED_SESSION, STREAM_COMMANDS, 261)
    assert value == 0x839480B0
    auth = authenticator(0x100, set_channel[1], value)
    assert auth == h("e8 05 00 01 b0 80 94 83")
    assert encode_frame(AUTH_ID, auth) == h("00 02 f4 04 08 e8 05 0a 01 b0 80 94 83 8f 37 db 5e 00")
    # The page's SLCAN lines, with the `\r` a host sends before every line.
    assert slcan_line(AUTH_ID, auth) == b"\rt0F48E8050001B0809483\r"
    assert slcan_line(0x100, set_channel) == b"\rt10088B05813E96C80000\r"


def test_worked_not_paired_refusal_bytes() -> None:
    refusal = seal(
        0x020,
        _word(
            "CommandAck",
            acked_id=OPEN_ID,
            acked_seq=0,
            code=Code.NOT_PAIRED,
            detail=Detail.PAIRING,
        ),
        5,
        None,
    )
    assert refusal == h("72 05 f2 00 00 13 2a 00")


def test_a_recorded_tag_fails_for_another_freshness_session_or_stream() -> None:
    key = session_key(WORKED_KEY, WORKED_SESSION, WORKED_NONCE)
    frame = h("8b 05 81 3e 96 c8 00 00")
    value = tag(key, 0x100, frame, WORKED_SESSION, STREAM_COMMANDS, 261)
    assert tag(key, 0x100, frame, WORKED_SESSION, STREAM_COMMANDS, 5) != value  # an epoch back
    assert tag(key, 0x100, frame, WORKED_SESSION, STREAM_HEARTBEATS, 261) != value
    other = session_key(WORKED_KEY, WORKED_SESSION ^ 1, WORKED_NONCE)
    assert tag(other, 0x100, frame, WORKED_SESSION ^ 1, STREAM_COMMANDS, 261) != value
    assert session_key(WORKED_KEY, WORKED_SESSION, WORKED_NONCE ^ (1 << 40)) != key


# -- the virtual device ------------------------------------------------------


@dataclass(frozen=True)
class Device:
    transport: str
    address: str
    process: subprocess.Popen[str]
    key: bytes

    def press_pairing_button(self) -> None:
        os.kill(self.process.pid, signal.SIGUSR2)


@contextmanager
def device_process(transport: str, *args: str) -> Iterator[tuple[str, subprocess.Popen[str]]]:
    process = subprocess.Popen(
        [sys.executable, "-m", "sim.device_main", *TRANSPORTS[transport], *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert process.stdout is not None
        line = process.stdout.readline().strip()
        if not line.startswith("READY "):
            raise RuntimeError(f"device did not start: {line!r}")
        yield line.removeprefix("READY "), process
    finally:
        process.terminate()
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def new_peer(address: str, key: bytes) -> HostPeer:
    return HostPeer(
        address,
        pairing_key=key,
        # The page's upper ends, for a loaded machine (a device process
        # starved for a second is no defect of the page's).
        ack_timeout_s=0.5,
        max_retries=5,
        heartbeat_period_s=HEARTBEAT_PERIOD_S,
    )


def assert_ack(ack: Ack, code: Code, detail: Detail = Detail.NONE) -> None:
    assert (ack.code, ack.detail) == (int(code), int(detail)), ack.describe()


def with_button(device: Device, action: Callable[[], Ack]) -> Ack:
    """Press the pairing button, then `action` (Pair frames); the button's
    signal lands asynchronously, so a BAD_STATE (pairing) is retried a while."""
    device.press_pairing_button()
    deadline = time.monotonic() + 3.0
    while True:
        ack = action()
        no_window = ack.code == Code.BAD_STATE and ack.detail == Detail.PAIRING
        if not no_window or time.monotonic() > deadline:
            return ack
        time.sleep(0.05)


@contextmanager
def paired_device(transport: str) -> Iterator[Device]:
    """A device that left its factory unpaired, its button pressed at start,
    paired by the peer with a random key and given a safety configuration."""
    key = secrets.token_bytes(16)
    with device_process(transport, "--unpaired", "--pair-button") as (address, process):
        with new_peer(address, key) as peer:
            assert_ack(peer.pair(key), Code.ACK)
            peer.connect()
            assert_ack(peer.store_safety_config(walking_config().image()), Code.ACK)
            assert_ack(peer.close_session(), Code.ACK)
        yield Device(transport, address, process, key)


@pytest.fixture(scope="module")
def tcp_device() -> Iterator[Device]:
    with paired_device("tcp") as device:
        yield device


@pytest.fixture(scope="module")
def slcan_device() -> Iterator[Device]:
    with paired_device("slcan") as device:
        yield device


@pytest.fixture(params=sorted(TRANSPORTS))
def device(request: pytest.FixtureRequest) -> Device:
    reached = request.getfixturevalue(f"{request.param}_device")
    assert isinstance(reached, Device)
    return reached


NO_HOST_WAIT_S = 5.0  # the device's heartbeat timeout is 0.25 s; a backlog takes longer


@contextmanager
def owner_on(device: Device) -> Iterator[HostPeer]:
    """The paired host in a session, DISARMED; its session closed at the end."""
    with new_peer(device.address, device.key) as peer:
        # The last test's session may still be open on the module's device
        # (its close behind a flood's backlog on a loaded machine: a Connect
        # then gets NOT_OWNER, seen twice in a row in CI at stop 35). The
        # page's sign of no host: a session-less DeviceStatus, host_link_ok 0.
        peer.wait_status(lambda s: s["host_link_ok"] == 0, NO_HOST_WAIT_S)
        peer.connect()
        yield peer
        if peer.session_id is not None:
            latest = peer.latest("DeviceStatus")
            if latest is not None and latest.signals["state"] == State.ESTOP:
                peer.command("ResetEmergencyStop", confirm=RESET_CONFIRM)
            peer.arm(False)
            peer.close_session()


@pytest.fixture
def owner(device: Device) -> Iterator[HostPeer]:
    with owner_on(device) as peer:
        yield peer


@contextmanager
def hostile(owner: HostPeer, device: Device) -> Iterator[Callable[[int, bytes], None]]:
    """The hostile node's writer: a second node on the SLCAN line, the
    owner's own connection on TCP (the device's one client)."""
    if device.transport == "slcan":
        with Injector(device.address) as injector:
            yield injector.send
    else:
        yield owner.send_message


def forged(frame_id: int, word: int, freshness: int, session_id: int, tag_value: int) -> bytes:
    """A frame sealed for the session (CRC and counter right) and an Authenticator."""
    frame = seal(frame_id, word, freshness, session_id)
    return frame + authenticator(frame_id, frame[1], tag_value)


def send_pair(send: Callable[[int, bytes], None], frame_id: int, both: bytes) -> None:
    send(frame_id, both[:8])
    send(AUTH_ID, both[8:])


def bound_acks(peer: HostPeer, start: int, frame_id: int) -> list[Received]:
    return [
        r
        for r in peer.frames[start:]
        if r.name == "CommandAck" and r.bound and r.signals["acked_id"] == frame_id
    ]


def latest_status(peer: HostPeer, start: int) -> Received:
    status = peer.wait_for(lambda r: r.name == "DeviceStatus" and r.bound, 1.0, start)
    assert status is not None, "no bound DeviceStatus: the owner's session is gone"
    return status


def assert_session_survives(peer: HostPeer, session_id: int) -> None:
    """The session is the same, the device still hears the owner's heartbeats
    (host_link_ok, bound), and its next command is acked at the number the
    peer holds (nothing the hostile node sent moved the command stream)."""
    assert peer.session_id == session_id
    ended = [
        r
        for r in peer.frames
        if r.name == "DeviceStatus" and not r.bound and r.signals["host_link_ok"] == 0 and r.used
    ]
    assert peer.inbox.session_ended_s is None, f"session ended: {len(ended)} end statuses"
    start = peer.mark()
    ack = peer.command("SetSequence", channel=1, offset_us=0)
    assert_ack(ack, Code.ACK)
    assert ack.bound
    status = latest_status(peer, start)
    assert status.signals["host_link_ok"] == 1


# -- pairing and the owner's session -----------------------------------------


@pytest.mark.parametrize("transport", sorted(TRANSPORTS))
def test_pairing_needs_the_button_and_an_unpaired_device_refuses_sessions(transport: str) -> None:
    first, second = secrets.token_bytes(16), secrets.token_bytes(16)
    with device_process(transport, "--unpaired") as (address, process):
        device = Device(transport, address, process, first)
        with new_peer(address, first) as peer:
            with pytest.raises(SessionRefused) as unpaired:
                peer.connect()
            assert_ack(unpaired.value.ack, Code.NOT_PAIRED, Detail.PAIRING)
            assert not unpaired.value.ack.bound
            # No button: the link alone never pairs.
            assert_ack(peer.pair(first), Code.BAD_STATE, Detail.PAIRING)
            # A commit with the wrong check value, and one without the key's
            # four parts, are refused within the window.
            # (A refused commit keeps the staged parts, page "Pairing": the
            # commit without parts goes first.)
            commit_only = [pairing.steps(first)[-1]]
            ack = with_button(device, lambda: peer.pair_steps(commit_only))
            assert_ack(ack, Code.BAD_VALUE, Detail.PAIRING)
            wrong = pairing.steps(first)
            wrong[-1] = (pairing.STEP_COMMIT, wrong[-1][1] ^ 1)
            assert_ack(peer.pair_steps(wrong), Code.BAD_VALUE, Detail.PAIRING)
            assert_ack(peer.pair(first), Code.ACK)
            # The commit closed the window.
            assert_ack(peer.pair(second), Code.BAD_STATE, Detail.PAIRING)
            peer.connect()  # paired: the session opens (arming: the next test)
            assert_ack(peer.close_session(), Code.ACK)
            # Re-keying is pairing again; the old key then opens nothing.
            assert_ack(with_button(device, lambda: peer.pair(second)), Code.ACK)
            peer.pairing_key = first
            with pytest.raises(SessionRefused) as old_key:
                peer.connect()
            assert_ack(old_key.value.ack, Code.NOT_PAIRED, Detail.PAIRING)
            peer.pairing_key = second
            peer.connect()
            assert_ack(peer.close_session(), Code.ACK)
            # Unpair: the button again, then sessions are refused NOT_PAIRED.
            assert_ack(peer.unpair(), Code.BAD_STATE, Detail.PAIRING)
            assert_ack(with_button(device, peer.unpair), Code.ACK)
            with pytest.raises(SessionRefused) as forgotten:
                peer.connect()
            assert_ack(forgotten.value.ack, Code.NOT_PAIRED, Detail.PAIRING)


def test_a_paired_peer_arms_and_sets_a_channel(owner: HostPeer) -> None:
    session = owner.session_id
    start = owner.mark()
    assert_ack(owner.arm(True), Code.ACK)
    assert_ack(owner.set_channel(QUAD_L, 20.0), Code.ACK)
    delivered = owner.wait_for(
        lambda r: (
            r.name == "ChannelStatus"
            and r.bound
            and r.signals["channel"] == QUAD_L
            and r.signals["current_ma"] == 200
        ),
        2.0,
        start,
    )
    assert delivered is not None, "channel 1 never delivered 20 mA"
    assert owner.session_id == session
    assert_ack(owner.set_channel(QUAD_L, 0.0), Code.ACK)


def test_pairing_is_refused_during_a_session(owner: HostPeer, device: Device) -> None:
    """Standby means no session: a Pair frame then gets BAD_STATE, phase,
    session-less (a host in a session does not use it; read here as a
    second host would)."""
    device.press_pairing_button()
    time.sleep(0.2)
    counter = 200
    start = owner.mark()
    step0 = pairing.steps(secrets.token_bytes(16))[0]
    owner.send_message(
        PAIR_ID, seal(PAIR_ID, _word("Pair", step=step0[0], data=step0[1]), counter, None)
    )
    ack = owner.wait_ack(PAIR_ID, counter, 1.0, start, unused_too=True)
    assert ack is not None
    assert_ack(ack, Code.BAD_STATE, Detail.PHASE)
    assert not ack.bound
    assert owner.session_id is not None
    # The window stays open after the session; the device's key is not changed
    # by the refused frame, which the fixture's next sessions show.


def test_every_bound_frame_needs_its_authenticator(owner: HostPeer) -> None:
    """A command without its Authenticator is never used; once the tag comes
    (the frame waits among the last 8), it is, and acked sealed."""
    session = owner.session_id
    assert session is not None
    freshness = owner.reserve_command_freshness()
    frame = seal(SET_SEQUENCE_ID, _word("SetSequence", channel=1), freshness, session)
    start = owner.mark()
    owner.send_message(SET_SEQUENCE_ID, frame)
    assert owner.wait_ack(SET_SEQUENCE_ID, freshness & 0xFF, SILENCE_S, start) is None
    owner.send_message(AUTH_ID, owner.command_authenticator(SET_SEQUENCE_ID, frame, freshness))
    ack = owner.wait_ack(SET_SEQUENCE_ID, freshness & 0xFF, 1.0, start)
    assert ack is not None and ack.bound
    assert_ack(ack, Code.ACK)
    assert_session_survives(owner, session)


# -- the peer as a hostile node ----------------------------------------------


def test_forged_frames_between_a_frame_and_its_tag_do_not_push_it_out(
    owner: HostPeer, device: Device
) -> None:
    """The device keeps the last 8 bound frames awaiting a tag: 7 forged
    frames of the same id and number between the owner's frame and its
    Authenticator leave it there (with 8 or more the page says the device
    pushes it out, and the host's retry recovers)."""
    session = owner.session_id
    assert session is not None
    freshness = owner.reserve_command_freshness()
    frame = seal(SET_SEQUENCE_ID, _word("SetSequence", channel=1), freshness, session)
    start = owner.mark()
    # The owner's own heartbeats are bound frames that await a tag too: one
    # between the frame and its tag would be the eighth (seen under load).
    with owner.beats_held(), hostile(owner, device) as send:
        owner.send_message(SET_SEQUENCE_ID, frame)
        for offset_us in range(1, 8):
            word = _word("SetSequence", channel=1, offset_us=offset_us)
            send(SET_SEQUENCE_ID, seal(SET_SEQUENCE_ID, word, freshness, session))
        owner.send_message(AUTH_ID, owner.command_authenticator(SET_SEQUENCE_ID, frame, freshness))
    ack = owner.wait_ack(SET_SEQUENCE_ID, freshness & 0xFF, 1.0, start)
    assert ack is not None and ack.bound
    assert_ack(ack, Code.ACK)
    assert_session_survives(owner, session)


def test_a_replayed_frame_is_refused_within_and_across_sessions(
    owner: HostPeer, device: Device
) -> None:
    """(a) The owner's Arm(1) with its tag, recorded: replayed as it was
    (stale), re-sealed for the owner's next freshness with its recorded tag,
    and re-sealed for the owner's next session. None arms the device."""
    session = owner.session_id
    assert session is not None
    assert_ack(owner.arm(True), Code.ACK)
    arm, arm_auth = owner.last_sent(ARM_ID)
    recorded_tag = unpack_signals(BY_NAME["Authenticator"], arm_auth)["tag"]
    assert_ack(owner.arm(False), Code.ACK)
    with hostile(owner, device) as send:
        send(ARM_ID, arm)
        send(AUTH_ID, arm_auth)
        time.sleep(SILENCE_S)
        after = owner.mark()
        assert latest_status(owner, after).signals["state"] == State.DISARMED
        nxt = owner.reserve_command_freshness()
        send_pair(send, ARM_ID, forged(ARM_ID, _word("Arm", armed=1), nxt, session, recorded_tag))
        time.sleep(SILENCE_S)
        assert owner.wait_ack(ARM_ID, nxt & 0xFF, 0.0, after) is None
        status = latest_status(owner, owner.mark())
        assert status.signals["state"] == State.DISARMED
        assert status.signals["error_flags"] & ErrorFlag.FOREIGN_FRAMES
    assert not bound_acks(owner, after, ARM_ID)
    # The forged number was never used: the peer gives it back by using the
    # same freshness again (reserve took it; the device's stream did not move).
    owner.restore_command_freshness(nxt)
    assert_session_survives(owner, session)

    # Across sessions: the same recorded frame and tag, sealed for the next session.
    assert_ack(owner.close_session(), Code.ACK)
    second = owner.connect()
    with hostile(owner, device) as send:
        nxt = owner.reserve_command_freshness()
        after = owner.mark()
        send_pair(send, ARM_ID, forged(ARM_ID, _word("Arm", armed=1), nxt, second, recorded_tag))
        # The first session's SessionOpen and its Authenticator, as recorded.
        opening = [m for i, m in owner.sent if i == OPEN_ID or (i == AUTH_ID and m[2] == OPEN_ID)]
        send(OPEN_ID, opening[0])
        send(AUTH_ID, opening[1])
        time.sleep(SILENCE_S)
    assert not bound_acks(owner, after, ARM_ID)
    assert latest_status(owner, owner.mark()).signals["state"] == State.DISARMED
    owner.restore_command_freshness(nxt)
    assert_session_survives(owner, second)


def test_the_peer_s_heartbeats_wait_while_a_test_holds_them(owner: HostPeer) -> None:
    """What the test above relies on: inside ``beats_held`` the owner sends
    no heartbeat (three of its periods pass, well inside the device's
    heartbeat timeout), and they go on after."""

    def beats() -> int:
        return sum(1 for frame_id, _ in owner.sent if frame_id == 0x080)

    with owner.beats_held():
        held = beats()
        time.sleep(3 * HEARTBEAT_PERIOD_S)
        assert beats() == held
    deadline = time.monotonic() + 2.0
    while beats() == held and time.monotonic() < deadline:
        time.sleep(0.01)
    assert beats() > held, "the heartbeats did not go on after the hold"


def test_replayed_heartbeats_do_not_keep_a_silent_owner_s_session(
    owner: HostPeer, device: Device
) -> None:
    """(a) The owner's heartbeats stop; the hostile node replays its last
    one with its tag as it was (a duplicate) and re-sealed for the next
    heartbeat freshness with the recorded tag: none counts, so the session
    ends on its heartbeat timeout (page, Sessions 5 and 6)."""
    session = owner.session_id
    assert session is not None
    time.sleep(2 * HEARTBEAT_PERIOD_S)
    owner.heartbeats_enabled = False
    time.sleep(2 * HEARTBEAT_PERIOD_S)  # a beat already under way has gone out
    beat, beat_auth = owner.last_sent(0x080)
    recorded_tag = unpack_signals(BY_NAME["Authenticator"], beat_auth)["tag"]
    word = int.from_bytes(beat, "little")
    nxt = owner.heartbeat_freshness
    t_stop = time.monotonic()
    with hostile(owner, device) as send:
        while owner.inbox.session_ended_s is None and time.monotonic() - t_stop < 2.0:
            send(0x080, beat)
            send(AUTH_ID, beat_auth)
            send_pair(send, 0x080, forged(0x080, word, nxt, session, recorded_tag))
            time.sleep(HEARTBEAT_PERIOD_S)
    assert owner.inbox.session_ended_s is not None, "replayed heartbeats kept the session alive"
    # The page: the timeout is 250 ms; the end reaches the host two statuses later.
    assert owner.inbox.session_ended_s - t_stop < 0.25 + 0.1 + 1.0


def test_a_node_that_saw_the_challenge_cannot_open_or_claim_the_session(
    owner: HostPeer, device: Device
) -> None:
    """(b) It seals SessionOpen for a fresh challenge before the host does
    (no key: NOT_PAIRED, the challenge spent, the host connects again), and
    during the owner's session it seals SessionOpen, CloseSession and Arm for
    the session it saw: nothing is used."""
    assert_ack(owner.close_session(), Code.ACK)
    nonce = secrets.randbelow(1 << 16)
    challenge = owner.request_challenge(nonce)
    with hostile(owner, device) as send:
        guess = secrets.randbits(32)
        send_pair(send, OPEN_ID, forged(OPEN_ID, _word("SessionOpen"), 0, challenge, guess))
        time.sleep(SILENCE_S)
    with pytest.raises(SessionRefused) as spent:
        owner.open_session(challenge)
    assert_ack(spent.value.ack, Code.BAD_SESSION, Detail.CHALLENGE)
    session = owner.connect()
    with hostile(owner, device) as send:
        after = owner.mark()
        send_pair(send, OPEN_ID, forged(OPEN_ID, _word("SessionOpen"), 0, session, guess))
        for frame_id, word in (
            (CLOSE_ID, _word("CloseSession")),
            (ARM_ID, _word("Arm", armed=1)),
        ):
            nxt = owner.reserve_command_freshness()
            send_pair(send, frame_id, forged(frame_id, word, nxt, session, secrets.randbits(32)))
            owner.restore_command_freshness(nxt)
        time.sleep(SILENCE_S)
    assert not bound_acks(owner, after, OPEN_ID)
    assert not bound_acks(owner, after, CLOSE_ID)
    assert latest_status(owner, owner.mark()).signals["state"] == State.DISARMED
    assert_session_survives(owner, session)


def test_a_brute_force_of_tags_for_a_second_is_refused(owner: HostPeer, device: Device) -> None:
    """(c) Arm(1) sealed for the owner's next freshness, with a new random
    tag each try, for about a second: none is used, the session lives on."""
    session = owner.session_id
    assert session is not None
    nxt = owner.reserve_command_freshness()
    frame = seal(ARM_ID, _word("Arm", armed=1), nxt, session)
    tries = 0
    after = owner.mark()
    with hostile(owner, device) as send:
        t_end = time.monotonic() + BRUTE_FORCE_S
        while time.monotonic() < t_end:
            send(ARM_ID, frame)
            send(AUTH_ID, authenticator(ARM_ID, frame[1], secrets.randbits(32)))
            tries += 1
            time.sleep(1 / LINE_PAIRS_PER_S)
    print(f"brute force on {device.transport}: {tries} tries in {BRUTE_FORCE_S} s")
    time.sleep(SILENCE_S)
    assert tries >= 10
    assert not bound_acks(owner, after, ARM_ID)
    assert latest_status(owner, owner.mark()).signals["state"] == State.DISARMED
    owner.restore_command_freshness(nxt)
    assert_session_survives(owner, session)


def test_a_second_can_node_cannot_reset_or_arm_but_can_stop(slcan_device: Device) -> None:
    """(d) On CAN a second node stops the device (anyone may), then forges
    the owner's ResetEmergencyStop and Arm: refused; the owner resets and
    arms. (TCP has one client: see the next test.)"""
    with owner_on(slcan_device) as owner:
        _second_node_cannot_reset_or_arm(owner, slcan_device)


def _second_node_cannot_reset_or_arm(owner: HostPeer, device: Device) -> None:
    session = owner.session_id
    assert session is not None
    start = owner.mark()
    with Injector(device.address) as node:
        stop = seal(ESTOP_ID, _word("EmergencyStop", source=EstopSource.WALKER), 0, None)
        node.send(ESTOP_ID, stop)
        stopped = owner.wait_status(lambda s: s["state"] == State.ESTOP, 1.0, start)
        assert stopped is not None and stopped.bound
        assert stopped.signals["estop_source"] == EstopSource.WALKER
        after = owner.mark()
        safety = owner.wait_for(lambda r: r.name == "SafetyStatus", 2.0, after)
        # Another's stop, unless its 8-bit CRC happens to verify bound to the
        # owner's session too (1 in 256 sessions: a loaded run's failure).
        claimed = claims_session(ESTOP_ID, stop, session)
        assert safety is not None and safety.signals["estop_by_owner"] == int(claimed)
        for frame_id, word in (
            (RESET_ID, _word("ResetEmergencyStop", confirm=RESET_CONFIRM)),
            (ARM_ID, _word("Arm", armed=1)),
        ):
            nxt = owner.reserve_command_freshness()
            both = forged(frame_id, word, nxt, session, secrets.randbits(32))
            node.send(frame_id, both[:8])
            node.send(AUTH_ID, both[8:])
            owner.restore_command_freshness(nxt)
        time.sleep(SILENCE_S)
    assert not bound_acks(owner, after, RESET_ID) and not bound_acks(owner, after, ARM_ID)
    assert latest_status(owner, owner.mark()).signals["state"] == State.ESTOP
    assert_session_survives(owner, session)
    start = owner.mark()
    assert_ack(owner.command("ResetEmergencyStop", confirm=RESET_CONFIRM), Code.ACK)
    assert_ack(owner.arm(True), Code.ACK)
    assert owner.wait_status(lambda s: s["state"] == State.ARMED, 1.0, start) is not None


def test_a_second_tcp_connection_during_a_session_is_closed_at_once(tcp_device: Device) -> None:
    host, port = tcp_device.address.removeprefix("serial:socket://").rsplit(":", 1)
    with owner_on(tcp_device) as owner:
        session = owner.session_id
        assert session is not None
        with socket.create_connection((host, int(port)), timeout=2.0) as second:
            second.settimeout(2.0)
            assert second.recv(64) == b""  # the end of the stream, before it sent anything
        assert not owner.link_closed
        assert_session_survives(owner, session)


def test_an_ambiguous_command_is_re_sealed_under_the_next_freshness(owner: HostPeer) -> None:
    """A command that would skip numbers and whose frame verifies session-less
    too: the device answers bound BAD_SESSION (message), the peer re-seals it
    under its next freshness, which is acked."""
    session, ambiguous, offset = ambiguous_ahead(owner)
    reseals = owner.counters.reseals
    ack = owner.command("SetSequence", channel=1, offset_us=offset)
    assert_ack(ack, Code.ACK)
    assert ack.acked_seq == (ambiguous + 1) & 0xFF
    assert owner.counters.reseals == reseals + 1
    assert_session_survives(owner, session)


SKIP = 3


def ambiguous_ahead(owner: HostPeer) -> tuple[int, int, int]:
    """(session, freshness, SetSequence offset): the owner's next command
    number skips SKIP numbers and a SetSequence of that offset then verifies
    session-less too (and not at the number after it). Half the (session,
    epoch) words admit no such frame (page, "Why this shape"): the owner
    connects again until its session does."""
    for _ in range(12):
        session = owner.session_id
        assert session is not None
        base = owner.reserve_command_freshness()
        owner.restore_command_freshness(base)
        offset = _ambiguous_offset(session, base + SKIP)
        if offset is not None:
            for _ in range(SKIP):
                owner.reserve_command_freshness()
            return session, base + SKIP, offset
        assert_ack(owner.close_session(), Code.ACK)
        owner.connect()
    raise AssertionError("twelve sessions in a row without an ambiguous frame")


def _ambiguous_offset(session: int, freshness: int) -> int | None:
    """A SetSequence offset whose frame at `freshness` verifies session-less
    too, and at `freshness + 1` does not; None if the session's word admits none."""
    for offset in range(4096):
        word = _word("SetSequence", channel=1, offset_us=offset)
        if verifies(SET_SEQUENCE_ID, seal(SET_SEQUENCE_ID, word, freshness, session), None, 0):
            again = seal(SET_SEQUENCE_ID, word, freshness + 1, session)
            if not verifies(SET_SEQUENCE_ID, again, None, 0):
                return offset
    return None


def test_a_session_less_command_ambiguous_for_the_owner_is_answered_on_its_retry(
    owner: HostPeer, device: Device
) -> None:
    """Page "Which reading wins": another host's session-less command that
    reads as ambiguous for the owner gets no answer (it has no Authenticator
    for the owner's session); its retry under its next counter gets the
    session-less NOT_OWNER, as any session-less command while another host
    owns the device. The owner's session and stream are untouched."""
    session, skipping, _ = ambiguous_ahead(owner)
    for number in range(skipping - 1, skipping - 1 - SKIP, -1):
        owner.restore_command_freshness(number)  # the owner skips nothing here
    offset = _sessionless_ambiguous_offset(session, skipping)
    word = _word("SetSequence", channel=1, offset_us=offset)
    # Another host's session-less command, alive counter = the owner's number's low byte.
    frame = seal(SET_SEQUENCE_ID, word, skipping & 0xFF, None)
    retry = seal(SET_SEQUENCE_ID, word, (skipping + 1) & 0xFF, None)
    assert verifies(SET_SEQUENCE_ID, frame, session, skipping)
    start = owner.mark()
    with hostile(owner, device) as send:
        send(SET_SEQUENCE_ID, frame)
        # SILENCE_S is above the page's ack timeout (100 ms by default).
        silent = owner.wait_ack(SET_SEQUENCE_ID, frame[1], SILENCE_S, start, unused_too=True)
        after = owner.mark()
        send(SET_SEQUENCE_ID, retry)
        ack = owner.wait_ack(SET_SEQUENCE_ID, retry[1], 1.0, after, unused_too=True)
    assert silent is None, f"answered without its tag: {silent}"
    assert ack is not None, "no answer for the retried session-less command"
    assert not ack.bound
    assert_ack(ack, Code.NOT_OWNER, Detail.MESSAGE)
    assert not bound_acks(owner, start, SET_SEQUENCE_ID)
    assert_session_survives(owner, session)


def _sessionless_ambiguous_offset(session: int, freshness: int) -> int:
    """A SetSequence offset whose session-less frame with the counter
    `freshness & 0xFF` verifies for the owner's session at `freshness`, and
    whose retry under the next counter does not at `freshness + 1` (so the
    retry reads session-less only)."""
    for offset in range(4096):
        word = _word("SetSequence", channel=1, offset_us=offset)
        first = seal(SET_SEQUENCE_ID, word, freshness & 0xFF, None)
        if verifies(SET_SEQUENCE_ID, first, session, freshness):
            retry = seal(SET_SEQUENCE_ID, word, (freshness + 1) & 0xFF, None)
            if not verifies(SET_SEQUENCE_ID, retry, session, freshness + 1):
                return offset
    raise AssertionError("no session-less frame reads as ambiguous for this session")
