"""A link that misbehaves on purpose, between the host and the (virtual)
device: drops, flips bits in, duplicates, delays, reorders and truncates
frames at configured rates, and can cut the link for set times.

* ``SerialFaultProxy`` works on a byte stream (pty or TCP): it splits each
  direction on the 0x00 frame delimiter (no decoding needed: COBS keeps 0x00
  out of frame bodies) and applies the faults frame by frame;
* ``FaultyTransport`` wraps any frame transport (CAN, or either end of a
  serial link) and applies them to whole frames, e.g. the virtual device's
  side of a python-can bus.

Settings: a ``link_faults`` YAML (docs/reliability.md); every fault drawn from
one seeded generator, every injected fault counted, per direction.

    python -m sim.fault_proxy --device /dev/pts/N --faults F.yaml   (prints READY serial:/dev/pts/M)
"""

from __future__ import annotations

import argparse
import contextlib
import heapq
import json
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from hal.config_loader import ConfigError, FrozenModel, load_model
from hal.process_exit import exit_with
from hal.streams import ByteStream, FdStream, read_available
from hal.transport import Frame, FrameTransport
from sim.pty_link import open_pty, open_raw

Direction = Literal["host_to_device", "device_to_host"]
DIRECTIONS: tuple[Direction, ...] = ("host_to_device", "device_to_host")


class Cut(FrozenModel):
    at_s: float = Field(ge=0.0, le=3600.0)
    duration_s: float = Field(gt=0.0, le=600.0)


class LinkFaults(FrozenModel):
    schema_version: Literal[1]
    kind: Literal["link_faults"]
    seed: int = Field(0, ge=0)
    drop: float = Field(0.0, ge=0.0, le=1.0)
    bitflip: float = Field(0.0, ge=0.0, le=1.0)
    duplicate: float = Field(0.0, ge=0.0, le=1.0)
    delay: float = Field(0.0, ge=0.0, le=1.0)
    delay_max_ms: float = Field(30.0, ge=0.0, le=2000.0)
    reorder: float = Field(0.0, ge=0.0, le=1.0)
    truncate: float = Field(0.0, ge=0.0, le=1.0)
    cuts: list[Cut] = Field(default_factory=list, max_length=100)
    directions: list[Direction] = Field(default_factory=lambda: list(DIRECTIONS), min_length=1)


def no_faults() -> LinkFaults:
    return LinkFaults(schema_version=1, kind="link_faults")


class FaultInjector:
    """The fault decisions, for frames of one direction (bytes in, a list
    of (release time, bytes) out)."""

    def __init__(self, faults: LinkFaults, direction: Direction, t0: float, seed_offset: int):
        self.f = faults
        self.active = direction in faults.directions
        self.rng = np.random.default_rng(faults.seed * 2 + seed_offset)
        self.t0 = t0
        self.counts: Counter[str] = Counter()
        self._held: bytes | None = None  # a frame waiting to be overtaken (reorder)

    def cut_now(self, now: float) -> bool:
        rel = now - self.t0
        return any(c.at_s <= rel < c.at_s + c.duration_s for c in self.f.cuts)

    def apply(self, frame: bytes, now: float) -> list[tuple[float, bytes]]:
        self.counts["frames"] += 1
        if not self.active:
            return [(now, frame)]
        if self.cut_now(now):
            self.counts["cut"] += 1
            return []
        f, r = self.f, self.rng
        if r.random() < f.drop:
            self.counts["drop"] += 1
            return []
        if r.random() < f.bitflip and len(frame) > 2:
            body = bytearray(frame)
            i = int(r.integers(0, len(body)))
            body[i] ^= 1 << int(r.integers(0, 8))
            frame = bytes(body)
            self.counts["bitflip"] += 1
        if r.random() < f.truncate and len(frame) > 2:
            keep = int(r.integers(1, len(frame) - 1))
            # The rest of the frame is lost; its delimiter too, so the peer
            # sees the cut frame run into the next one.
            frame = frame[:keep]
            self.counts["truncate"] += 1
        release = now
        if r.random() < f.delay:
            release = now + float(r.uniform(0, f.delay_max_ms)) / 1000
            self.counts["delay"] += 1
        out = [(release, frame)]
        if r.random() < f.duplicate:
            out.append((release, frame))
            self.counts["duplicate"] += 1
        if self._held is not None:
            out.append((release, self._held))  # the held frame goes after this one
            self._held = None
        elif r.random() < f.reorder:
            self._held = frame
            self.counts["reorder"] += 1
            return out[1:]
        return out


class _Pump:
    """One direction of a byte-stream proxy."""

    def __init__(self, src: ByteStream, dst: ByteStream, injector: FaultInjector) -> None:
        self.src, self.dst, self.injector = src, dst, injector
        self._buf = b""
        self._queue: list[tuple[float, int, bytes]] = []
        self._n = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self.stop.is_set():
            data = read_available(self.src)
            now = time.monotonic()
            if data:
                self._buf += data
                while True:
                    end = self._buf.find(b"\x00", 1)
                    if end < 0:
                        break
                    frame, self._buf = self._buf[: end + 1], self._buf[end + 1 :]
                    if frame == b"\x00\x00" or frame == b"\x00":
                        continue
                    if not frame.startswith(b"\x00"):
                        frame = b"\x00" + frame
                    for release, out in self.injector.apply(frame, now):
                        self._n += 1
                        heapq.heappush(self._queue, (release, self._n, out))
                if len(self._buf) > 4096:
                    self._buf = b""  # garbage without delimiters: the peer would drop it too
            while self._queue and self._queue[0][0] <= time.monotonic():
                _, _, out = heapq.heappop(self._queue)
                self.dst.write(out)


class SerialFaultProxy:
    """Between a device byte stream and a host byte stream."""

    def __init__(self, device: ByteStream, host: ByteStream, faults: LinkFaults) -> None:
        t0 = time.monotonic()
        self.injectors = {
            "host_to_device": FaultInjector(faults, "host_to_device", t0, 0),
            "device_to_host": FaultInjector(faults, "device_to_host", t0, 1),
        }
        self._pumps = [
            _Pump(host, device, self.injectors["host_to_device"]),
            _Pump(device, host, self.injectors["device_to_host"]),
        ]

    def start(self) -> SerialFaultProxy:
        for p in self._pumps:
            p.thread.start()
        return self

    def stop(self) -> None:
        for p in self._pumps:
            p.stop.set()
        for p in self._pumps:
            p.thread.join(timeout=1)

    def counts(self) -> dict[str, dict[str, int]]:
        return {d: dict(i.counts) for d, i in self.injectors.items()}


class FaultyTransport:
    """Faults on whole frames of any transport (e.g. the device's CAN side):
    sent frames pass the device->host injector, received ones host->device."""

    def __init__(self, inner: FrameTransport, faults: LinkFaults, device_side: bool = True):
        t0 = time.monotonic()
        out_dir: Direction = "device_to_host" if device_side else "host_to_device"
        in_dir: Direction = "host_to_device" if device_side else "device_to_host"
        self.inner = inner
        self.counters = inner.counters
        self.description = f"faulty({inner.description})"
        self.injectors = {
            out_dir: FaultInjector(faults, out_dir, t0, 1),
            in_dir: FaultInjector(faults, in_dir, t0, 0),
        }
        self._out, self._in = self.injectors[out_dir], self.injectors[in_dir]
        self._late_out: list[tuple[float, int, Frame]] = []
        self._late_in: list[tuple[float, int, Frame]] = []
        self._n = 0
        self._lock = threading.Lock()

    @staticmethod
    def _to_bytes(frame: Frame) -> bytes:
        fid, data = frame
        return fid.to_bytes(2, "little") + bytes(data)

    @staticmethod
    def _from_bytes(raw: bytes) -> Frame | None:
        if len(raw) < 2:
            return None
        fid = int.from_bytes(raw[:2], "little")
        # A flip above the 11-bit id still corrupts the id: it arrives as the
        # highest id, which no message uses.
        return min(fid, 0x7FF), raw[2:]

    def _inject(
        self, inj: FaultInjector, frame: Frame, late: list[tuple[float, int, Frame]]
    ) -> None:
        now = time.monotonic()
        for release, raw in inj.apply(self._to_bytes(frame), now):
            f = self._from_bytes(raw)
            if f is not None:
                self._n += 1
                heapq.heappush(late, (release, self._n, f))

    @staticmethod
    def _pop_due(late: list[tuple[float, int, Frame]]) -> Frame | None:
        if late and late[0][0] <= time.monotonic():
            return heapq.heappop(late)[2]
        return None

    def _flush_out(self) -> None:
        while (frame := self._pop_due(self._late_out)) is not None:
            self.inner.send(*frame)

    def send(self, frame_id: int, data: bytes) -> None:
        with self._lock:
            self._inject(self._out, (frame_id, data), self._late_out)
            self._flush_out()

    def recv(self, timeout_s: float) -> Frame | None:
        with self._lock:
            self._flush_out()  # delayed frames go out even when nothing is sent
            due = self._pop_due(self._late_in)
        if due is not None:
            return due
        frame = self.inner.recv(timeout_s)
        with self._lock:
            if frame is not None:
                self._inject(self._in, frame, self._late_in)
            return self._pop_due(self._late_in)

    def wire_bits(self, payload_len: int) -> int:
        return self.inner.wire_bits(payload_len)

    def close(self) -> None:
        self.inner.close()

    def counts(self) -> dict[str, dict[str, int]]:
        return {d: dict(i.counts) for d, i in self.injectors.items()}


def load_faults(path: str | Path) -> LinkFaults:
    return load_model(LinkFaults, path)


def check_faults_data(data: dict[str, object], source: str) -> list[str]:
    """``fes config check`` hook for kind link_faults."""
    from hal.config_loader import validate_model

    validate_model(LinkFaults, data, source)
    return []


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fes fault-proxy", description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", required=True, help="the device's serial path (a pty)")
    parser.add_argument("--faults", required=True, help="link_faults YAML")
    parser.add_argument("--stats", help="write the injected-fault counts here (JSON) at exit")
    args = parser.parse_args(argv)
    try:
        faults = load_faults(args.faults)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    device_fd = open_raw(args.device)
    host = open_pty()
    proxy = SerialFaultProxy(FdStream(device_fd), FdStream(host.master_fd), faults).start()
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    print(f"READY serial:{host.slave_path}", flush=True)
    with contextlib.suppress(KeyboardInterrupt):
        done.wait()
    proxy.stop()
    if args.stats:
        Path(args.stats).write_text(json.dumps(proxy.counts()))
    return 0


if __name__ == "__main__":
    exit_with(main())
