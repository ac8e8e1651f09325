"""The device's EMG batches (protocol 3, device to host): its EmgSamples go
out as they are sampled, and after each batch of them one
DeviceAuthenticator whose tag covers the whole batch (hal/emg_tags.py has
the rule and why, hal/auth.py the tag).

A batch is of the stream, whatever the channel (one freshness stream: the
frame id), and closes at ``BATCH_FRAMES`` frames, once its first frame is
``BATCH_MAX_US`` old (``due``, every tick: a slow stream is not held back),
and at the end of the stream or of the session it was sealed for. Its tag
is always under the key of the session its frames were sealed for, so the
last batch of a session that just ended still verifies for its host."""

from __future__ import annotations

from dataclasses import dataclass, field

from hal.catalog import Catalog
from hal.e2e import seal
from hal.emg_tags import BATCH_FRAMES, BATCH_MAX_US
from sim.device.data import Tx
from sim.device.session import DeviceSession


@dataclass
class _Batch:
    session: DeviceSession
    frame_id: int
    started_us: int
    frames: list[bytes] = field(default_factory=list)
    last_freshness: int = 0


class EmgBatches:
    def __init__(self, catalog: Catalog) -> None:
        self.catalog = catalog
        self._open: _Batch | None = None
        self._closed: list[Tx] = []  # tags of batches closed by a new session's frame
        self.tags_sent = 0

    def add(self, session: DeviceSession, tx: Tx, freshness: int, now_us: int) -> Tx:
        """``tx`` (an EmgSamples sealed for ``session`` at ``freshness``) in
        the open batch; with the batch's tag after it if it fills the batch."""
        batch = self._open
        if batch is not None and batch.session is not session:
            self._closed.append(self._close(batch))
            batch = None
        if batch is None:
            batch = self._open = _Batch(session, tx.frame[0], now_us)
        batch.frames.append(bytes(tx.frame[1]))
        batch.last_freshness = freshness
        if len(batch.frames) < BATCH_FRAMES:
            return tx
        self._open = None
        return Tx(tx.name, tx.signals, tx.frame, self._close(batch).frame)

    def due(self, now_us: int, session: DeviceSession | None, streaming: bool) -> list[Tx]:
        """The tags of batches that close now: the open one once it is
        ``BATCH_MAX_US`` old, the stream stopped, or its session is over."""
        out, self._closed = self._closed, []
        batch = self._open
        if batch is not None and (
            now_us - batch.started_us >= BATCH_MAX_US
            or not streaming
            or session is not batch.session
        ):
            self._open = None
            out.append(self._close(batch))
        return out

    def _close(self, batch: _Batch) -> Tx:
        assert batch.session.key is not None
        tag = batch.session.key.batch_tag(batch.frame_id, tuple(batch.frames), batch.last_freshness)
        signals = {"tagged_id": batch.frame_id, "tag": tag}
        auth_id, packed = self.catalog.pack("DeviceAuthenticator", signals)
        self.tags_sent += 1
        return Tx(
            "DeviceAuthenticator", signals, (auth_id, seal(auth_id, packed, batch.frames[-1][1]))
        )
