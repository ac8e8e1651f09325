"""The device side of an SLCAN (Lawicel) serial-line CAN adapter, so that a
host's python-can ``slcan`` interface reaches the virtual stimulator over a pty
from another process, exactly as it would reach a USB-CAN adapter.

Commands answered: ``C`` close, ``S<n>`` bitrate, ``O``/``L`` open, ``V``/``v``
version, ``N`` serial, ``F`` status, ``Z`` timestamps; ``t``/``T`` frames are
delivered to the device and answered with ``z``/``Z``. Unknown commands get
BEL (0x07), as the protocol says.

Two rules for a line any writer can reach (docs/protocol.md, SLCAN): an
empty line is idle fill, not answered, so a host may send a ``\r`` *before*
each line (noise on the line then ends in its own rejected line instead of
spoiling the next frame); and ``C`` is answered but ignored while a session
is open (``session_open``): every writer's bytes look alike on a serial
line, so a second writer's close would otherwise cut the owner off."""

from __future__ import annotations

from collections.abc import Callable

from hal.counters import Count, LinkCounters
from hal.framing import FrameReceiver
from hal.streams import ByteStream
from hal.transport import Frame

BITRATES = {
    0: 10_000,
    1: 20_000,
    2: 50_000,
    3: 100_000,
    4: 125_000,
    5: 250_000,
    6: 500_000,
    7: 800_000,
    8: 1_000_000,
}
MAX_LINE = 32


class SlcanAdapterTransport:
    # The device behind the adapter is on a CAN bus: its EMG budget is the
    # bus's (hal.emg_link.emg_budget_samples_per_s), not a serial line's.
    kind = "can"

    def __init__(
        self,
        stream: ByteStream,
        description: str = "slcan-adapter",
        session_open: Callable[[], bool] = lambda: False,
    ) -> None:
        self.stream = stream
        self.session_open = session_open
        self.description = description
        self.counters = LinkCounters()
        self.is_open = False
        self.bitrate: int | None = None
        self._line = bytearray()
        # Bounded: returns by its deadline under a flood of lines, and takes
        # the device loop's per-tick byte allowance (sim.device_runner).
        self.receiver = FrameReceiver(stream, self._feed)

    def send(self, frame_id: int, data: bytes) -> None:
        if not self.is_open:
            self.counters.bump(Count.TX_DROPPED)
            return
        line = f"t{frame_id:03X}{len(data):X}{data.hex().upper()}\r".encode("ascii")
        written = self.stream.write(line)
        self.counters.bump(
            Count.FRAMES_TX if written is None or written == len(line) else Count.TX_DROPPED
        )

    def recv(self, timeout_s: float) -> Frame | None:
        return self.receiver.recv(timeout_s)

    def _feed(self, chunk: bytes) -> list[Frame]:
        """A chunk of adapter lines: each CR-ended line a command; the
        frames the host sent."""
        frames: list[Frame] = []
        for byte in chunk:
            if byte == 0x0D:
                frame = self._command(bytes(self._line))
                if frame is not None:
                    frames.append(frame)
                self._line.clear()
            elif len(self._line) < MAX_LINE:
                self._line.append(byte)
            else:
                self.counters.bump(Count.SLCAN_BAD_LINES)
                self._line.clear()
        return frames

    def _reply(self, text: bytes) -> None:
        self.stream.write(text)

    def _command(self, line: bytes) -> Frame | None:
        """Answer one adapter command; a frame the host sent, if it was one."""
        if not line:
            return None  # idle fill: a host's leading delimiter
        cmd, arg = chr(line[0]), line[1:]
        if cmd in "tT":
            frame = self._parse_frame(cmd, arg)
            if frame is None:
                self.counters.bump(Count.SLCAN_BAD_LINES)
                self._reply(b"\x07")
                return None
            self._reply(b"z\r" if cmd == "t" else b"Z\r")
            if self.is_open and cmd == "t":
                return frame
            self.counters.bump(Count.CAN_REJECTED_FRAMES)
        elif cmd == "S" and arg[:1].isdigit() and int(arg[:1]) in BITRATES:
            self.bitrate = BITRATES[int(arg[:1])]
            self._reply(b"\r")
        elif cmd in "OL":
            self.is_open = True
            self._reply(b"\r")
        elif cmd == "C":
            if self.session_open():
                self.counters.bump(Count.SLCAN_CLOSE_HELD)
            else:
                self.is_open = False
            self._reply(b"\r")
        elif cmd == "V":
            self._reply(b"V1013\r")
        elif cmd == "v":
            self._reply(b"vSTM32\r")
        elif cmd == "N":
            self._reply(b"NFES1\r")
        elif cmd == "F":
            self._reply(b"F00\r")
        elif cmd in "ZsWXM m":
            self._reply(b"\r")
        else:
            self.counters.bump(Count.SLCAN_BAD_LINES)
            self._reply(b"\x07")
        return None

    @staticmethod
    def _parse_frame(cmd: str, arg: bytes) -> Frame | None:
        id_len = 3 if cmd == "t" else 8
        try:
            text = arg.decode("ascii")
            frame_id = int(text[:id_len], 16)
            dlc = int(text[id_len], 16)
            data = bytes.fromhex(text[id_len + 1 : id_len + 1 + 2 * dlc])
        except (ValueError, IndexError, UnicodeDecodeError):
            return None
        if dlc > 8 or len(data) != dlc or len(text) != id_len + 1 + 2 * dlc:
            return None
        return frame_id, data

    def wire_bits(self, payload_len: int) -> int:
        return 10 * (1 + 3 + 1 + 2 * payload_len + 1)

    def close(self) -> None:
        self.stream.close()
