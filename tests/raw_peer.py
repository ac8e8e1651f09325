"""A peer that speaks protocol 2 frame by frame with no host-side checks at all:
what a buggy host, a second host or a recorder/replayer on the line can send.
It opens a real transport by address (so it goes through the same pty, TCP or
CAN bus as a host would) and keeps every message the device sends."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from hal.auth import (
    CONNECT_NONCE_BITS,
    HOST_NONCE_BITS,
    STREAM_COMMANDS,
    STREAM_HEARTBEATS,
    VIRTUAL_DEVICE_KEY,
    SessionKey,
    join_nonce,
)
from hal.catalog import Decoded, load_catalog
from hal.e2e import Freshness, intact, seal
from hal.entropy import SYSTEM_ENTROPY, Entropy
from hal.link import open_transport
from hal.protocol import PROTOCOL_VERSION, NackCode, NackField
from hal.sequence import Verdict
from hal.transport import FrameTransport

Frame = tuple[int, bytes]
catalog = load_catalog()


@dataclass(frozen=True)
class Seen:
    msg: Decoded
    t_s: float


# How long to wait for an answer the device must give: not a timing claim
# (a loaded 2-core machine delayed a CAN-virtual answer past 0.5 s in a full
# run); where silence is the expected outcome the tests pass a short timeout.
ANSWER_S = 3.0


class RawPeer:
    """``pairing_key``: the key it opens sessions with (the virtual device's
    by default). A frame it seals for its own session goes out followed by
    its Authenticator, as a host's does, and so does a replay of it through
    ``send`` (a recorder keeps both); a frame built by hand goes alone."""

    def __init__(
        self,
        address: str,
        listen: bool = True,
        pairing_key: bytes = VIRTUAL_DEVICE_KEY,
        transport: FrameTransport | None = None,
        entropy: Entropy = SYSTEM_ENTROPY,
    ) -> None:
        # ``transport``: an end already open (a simulated-time peer's, on a
        # MemoryBus: tests/sim_peer.py), instead of opening ``address``.
        # ``entropy``: where its nonces come from (a simulated-time peer's
        # is its world's seeded source).
        self.entropy = entropy
        self.transport = transport if transport is not None else open_transport(address)
        self.pairing_key = pairing_key
        self.key: SessionKey | None = None
        self.tags: dict[Frame, Frame] = {}
        self.session: Freshness | None = None
        self.sessionless = Freshness()
        self.rx_sessionless = Freshness()
        self.seen: list[Seen] = []
        self.sent: list[Frame] = []
        self.nonce = 0
        self._stop = threading.Event()
        self._hb: threading.Thread | None = None
        self._hb_stop = threading.Event()
        self._threads: list[threading.Thread] = []
        if listen:
            thread = threading.Thread(target=self._rx, daemon=True)
            thread.start()
            self._threads.append(thread)

    # ------------------------------------------------------------- receive
    def _rx(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.transport.recv(0.02)
            except Exception:
                continue
            if frame is not None:
                self.take(frame)

    def take(self, frame: Frame) -> None:
        """One frame from the device: kept in ``seen`` if it verifies."""
        fid, data = frame
        if not catalog.is_known(fid):
            return
        msg = None
        session = self.session
        if session is not None:
            # docs/protocol.md "Which reading wins": a frame that verifies
            # session-less too is bound only if it continues its stream
            # (a session-less status after the session ended verifies
            # bound 1 in 256, and was once taken as bound here).
            check = session.check(
                fid, data, resync_epochs=4, max_lost=0 if intact(fid, data) else None
            )
            if check.verdict is Verdict.NEW:
                msg = catalog.unpack(fid, data, check.freshness, True)
            elif check.verdict is not None:
                return
        if msg is None:
            check = self.rx_sessionless.check(fid, data)
            # Only a repeat is dropped, not an older counter: a bound frame of
            # another host's session verifies session-less 1 in 256, and one
            # that did set this stream's counter at random, so the device's
            # genuine next answer looked stale half the time and a Connect
            # "got no answer" (test_hostile_peer, 1 run in 4).
            if check.verdict not in (Verdict.NEW, Verdict.STALE):
                return
            msg = catalog.unpack(fid, data, check.freshness, False)
        self.seen.append(Seen(msg, self.now_s()))

    # ---------------------------------------------------------------- time
    # The peer's clock: real time here; a simulated-time peer
    # (tests/sim_peer.py) answers these on its world's clock.
    def now_s(self) -> float:
        return time.monotonic()

    def pause(self, t_s: float) -> None:
        """Let ``t_s`` pass (a test's pause between what it sends)."""
        time.sleep(t_s)

    def wait_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if done():
                return True
            time.sleep(0.005)
        return False

    def wait(
        self, pred: Callable[[Decoded], bool], timeout_s: float = 2.0, since: int = 0
    ) -> Decoded:
        found: list[Decoded] = []

        def seen_one() -> bool:
            found.extend(s.msg for s in self.seen[since:] if pred(s.msg))
            return bool(found)

        if not self.wait_until(seen_one, timeout_s):
            raise AssertionError(f"no such message within {timeout_s} s")
        return found[0]

    def status(self, timeout_s: float = ANSWER_S) -> Decoded:
        start = len(self.seen)
        return self.wait(lambda m: m.name == "DeviceStatus", timeout_s, since=start)

    def latest(self, name: str) -> Decoded | None:
        for seen in reversed(self.seen):
            if seen.msg.name == name:
                return seen.msg
        return None

    # ---------------------------------------------------------------- send
    def frame(
        self,
        name: str,
        signals: Mapping[str, float | int],
        freshness: int | None = None,
        session: Freshness | str | None = "own",
    ) -> Frame:
        fresh = self.session if session == "own" else session
        fid, packed = catalog.pack(name, signals, strict=False)
        if not isinstance(fresh, Freshness):
            counter = self.sessionless.next_tx(fid) if freshness is None else freshness
            return fid, seal(fid, packed, counter)
        if name == "EmergencyStop":
            return fid, seal(fid, packed, freshness or 0, fresh.session_id)
        stream = "heartbeats" if name == "HostHeartbeat" else "commands"
        counter = fresh.next_tx(stream) if freshness is None else freshness
        frame = fid, seal(fid, packed, counter, fresh.session_id)
        key = self.key
        if key is not None and key.session_id == fresh.session_id:
            tag_stream = STREAM_HEARTBEATS if stream == "heartbeats" else STREAM_COMMANDS
            tag = key.tag(fid, frame[1], tag_stream, counter)
            aid, apacked = catalog.pack("Authenticator", {"tagged_id": fid, "tag": tag})
            self.tags[frame] = aid, seal(aid, apacked, frame[1][1])
        return frame

    def send(self, frame: Frame) -> Frame:
        self.transport.send(*frame)
        self.sent.append(frame)
        auth = self.tags.get(frame)
        if auth is not None:
            self.transport.send(*auth)
            self.sent.append(auth)
        return frame

    def ack_for(self, frame: Frame, timeout_s: float = ANSWER_S, since: int = 0) -> Decoded | None:
        try:
            return self.wait(
                lambda m: (
                    m.name == "CommandAck"
                    and int(m.signals["acked_id"]) == frame[0]
                    and int(m.signals["acked_seq"]) == frame[1][1]
                ),
                timeout_s,
                since,
            )
        except AssertionError:
            return None

    def exchange(
        self, frame: Frame, timeout_s: float = ANSWER_S
    ) -> tuple[NackCode | None, NackField]:
        start = len(self.seen)
        self.send(frame)
        ack = self.ack_for(frame, timeout_s, start)
        if ack is None:
            return None, NackField.NONE
        return NackCode(int(ack.signals["code"])), NackField(int(ack.signals["detail"]))

    def cmd(self, name: str, **signals: float) -> NackCode | None:
        return self.exchange(self.frame(name, signals))[0]

    def sessionless_cmd(self, name: str, tries: int = 4, **signals: float) -> NackCode | None:
        """A session-less command as a host that follows docs/protocol.md
        sends it: one that also checks out as a frame of the open session
        (ambiguous: a few in 256 for each alive counter) is answered only
        once the owner's tag verifies, so no answer means "send it again",
        which goes under the next alive counter."""
        for _ in range(tries):
            code, _ = self.exchange(self.frame(name, signals, session=None))
            if code is not None:
                return code
        return None

    # ------------------------------------------------------------- session
    def hello(self, nonce: int | None = None) -> tuple[int | None, NackCode | None]:
        nonce = self.entropy.randbits(CONNECT_NONCE_BITS) if nonce is None else nonce
        self.nonce = nonce
        start = len(self.seen)
        frame = self.send(
            self.frame(
                "Connect", {"host_nonce": nonce, "protocol_version": PROTOCOL_VERSION}, None, None
            )
        )
        try:
            msg = self.wait(
                lambda m: (
                    (m.name == "SessionChallenge" and int(m.signals["host_nonce"]) == nonce)
                    or (m.name == "CommandAck" and int(m.signals["acked_id"]) == frame[0])
                ),
                ANSWER_S,
                start,
            )
        except AssertionError:
            return None, None
        if msg.name == "CommandAck":
            return None, NackCode(int(msg.signals["code"]))
        return int(msg.signals["challenge"]), None

    def open_session(self) -> NackCode | None:
        challenge, refusal = self.hello()
        if challenge is None:
            return refusal
        session = Freshness(challenge)
        self.session = session  # answers come sealed for it
        nonce_hi = self.entropy.randbits(HOST_NONCE_BITS - CONNECT_NONCE_BITS)
        self.key = SessionKey.derive(self.pairing_key, challenge, join_nonce(self.nonce, nonce_hi))
        frame = self.frame("SessionOpen", {"host_nonce_hi": nonce_hi}, session=session)
        code, _ = self.exchange(frame)
        if code is not NackCode.ACK:
            self.session = None
        return code

    def start_heartbeats(self, period_s: float = 0.05) -> None:
        self._hb_stop.clear()

        def run() -> None:
            while not self._hb_stop.wait(period_s):
                if self.session is not None:
                    self.send(self.frame("HostHeartbeat", {"host_time_ms": 0}))

        self._hb = threading.Thread(target=run, daemon=True)
        self._hb.start()

    def stop_heartbeats(self) -> None:
        self._hb_stop.set()
        if self._hb is not None:
            self._hb.join(timeout=1.0)

    def close(self) -> None:
        self.stop_heartbeats()
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=1.0)
        self.transport.close()
