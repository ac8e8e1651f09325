"""One end of the link at message level: catalog encoding, the E2E check and
per-message alive counters on transmit. Used by the host and by the virtual
device, over any transport, so both ends count errors by the same names."""

from __future__ import annotations

from collections.abc import Mapping

from hal.catalog import Catalog, Decoded, load_catalog
from hal.errors import FrameError, WrongDirectionError
from hal.transport import FrameTransport


class MessageEndpoint:
    def __init__(
        self, transport: FrameTransport, accepts: frozenset[str], catalog: Catalog | None = None
    ) -> None:
        self.transport = transport
        self.catalog = catalog or load_catalog()
        self.counters = transport.counters
        self.accepts = accepts
        self._tx_counters: dict[str, int] = {}

    def next_counter(self, name: str) -> int:
        value = (self._tx_counters.get(name, -1) + 1) & 0xFF
        self._tx_counters[name] = value
        return value

    def send(
        self, name: str, signals: Mapping[str, float | int], counter: int | None = None
    ) -> tuple[int, bytes]:
        """Encode and send; returns the frame so a retry can resend it verbatim."""
        frame = self.catalog.encode(
            name, signals, self.next_counter(name) if counter is None else counter
        )
        self.transport.send(*frame)
        return frame

    def send_frame(self, frame: tuple[int, bytes]) -> None:
        self.transport.send(*frame)

    def receive(self, timeout_s: float) -> Decoded | None:
        """The next intact message meant for this end, or None on timeout.
        Anything else is counted under its error kind and skipped."""
        frame = self.transport.recv(timeout_s)
        while frame is not None:
            try:
                msg = self.catalog.decode(*frame)
                if msg.name not in self.accepts:
                    raise WrongDirectionError(f"{msg.name} is not addressed to this end")
            except FrameError as exc:
                self.counters.bump(exc.kind)
            else:
                self.counters.bump("frames_rx")
                return msg
            frame = self.transport.recv(0.0)
        return None
