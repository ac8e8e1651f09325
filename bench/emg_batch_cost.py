"""What tagging EMG per batch costs (hal/emg_tags.py): the delivery latency it
adds, and the host's CPU per batch.

    python bench/emg_batch_cost.py [--pty-s 3]

* **Latency, simulated time**: the virtual firmware and its EMG front end
  (tests/emg_rig.py) streaming for 2 s; for every EmgSamples, the device
  time from the frame to its batch's tag (what the host waits before it may
  read the frame), p50/p99/max, per stream.
* **Host CPU per batch**: the host link's receive path over that recorded
  wire's EmgSamples and batch tags, with device tags checked (the batch gate)
  against ``check_device_tags=False`` (EMG read by its CRC, the protocol-2
  baseline), per batch of EMG, best of 5 runs.
* **Latency on a pty** (``--pty-s`` > 0): a device process at 1 Mbaud, one
  channel at 2.5 kHz, the host's delay from each EmgSamples' arrival to its
  delivery to the listeners (the link's clock), p50/p99. It needs a quiet
  machine to mean anything; the simulated-time figure is the rule's own."""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests' rig

from hal.auth import VIRTUAL_DEVICE_KEY, SessionKey
from hal.catalog import load_catalog
from hal.emg_tags import EmgBatchGate
from hal.host_link import HostLink
from tests.emg_rig import EmgRig, Sent, is_emg_tag

EMG_ID = load_catalog().frame_id("EmgSamples")
STREAMS = ((0b1, 1000), (0b1, 2500), (0b11, 2500), (0b1, 5000))


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def recorded(mask: int, rate_hz: int) -> tuple[SessionKey, list[Sent]]:
    rig = EmgRig(kind="serial")
    key = rig.open()
    rig.stream(mask, rate_hz)
    return key, rig.run(2_000_000)


def waits_ms(wire: list[Sent]) -> list[float]:
    """Per EmgSamples, the device time until its batch's tag went out."""
    out: list[float] = []
    pending: list[int] = []
    for sent in wire:
        if sent.frame[0] == EMG_ID:
            pending.append(sent.t_us)
        elif is_emg_tag(sent.frame):
            out.extend((sent.t_us - t) / 1000 for t in pending)
            pending = []
    return out


class _NoWire:
    description = "none"

    def __init__(self) -> None:
        from hal.counters import LinkCounters

        self.counters = LinkCounters()


def receive_s(key: SessionKey, wire: list[Sent], check: bool) -> float:
    link = HostLink(_NoWire(), pairing_key=VIRTUAL_DEVICE_KEY, check_device_tags=check)  # type: ignore[arg-type]
    link.adopt_session(key.session_id, 0, key=key)
    # EMG and its tags only: the rest of the traffic costs the same either way.
    frames = [(s.frame, s.t_us * 1000) for s in wire if s.frame[0] == EMG_ID or is_emg_tag(s.frame)]
    t0 = time.perf_counter()
    for (fid, data), t_ns in frames:
        link.receive(fid, data, t_ns)
    return time.perf_counter() - t0


def gate_s(key: SessionKey, wire: list[Sent]) -> float:
    """The batch gate alone (CRCs, the CMAC, the hold) over the wire's EMG."""
    gate = EmgBatchGate(load_catalog())
    frames = [(s.frame, s.t_us * 1000) for s in wire if s.frame[0] == EMG_ID or is_emg_tag(s.frame)]
    last: int | None = None
    t0 = time.perf_counter()
    for (fid, data), t_ns in frames:
        for release in gate.offer(fid, data, t_ns, key, last).releases:
            last = release.batch_freshness if release.batch_freshness is not None else last
    return time.perf_counter() - t0


def pty_delays_ms(seconds: float) -> list[float]:
    import yaml

    from stimulator.clients.client import StimulatorClient
    from tests.backends import device_process
    from tests.emg_rig import fast_link
    from tests.safety_configs import standard_config

    os.environ.setdefault("FES_PAIRING_KEY", VIRTUAL_DEVICE_KEY.hex())
    os.environ.setdefault("FES_DATA_DIR", tempfile.mkdtemp(prefix="emg-batch-bench-"))
    data = yaml.safe_load(Path("configs/hardware/mizrahi-6ch.yaml").read_text())
    data["link"]["serial_baudrate"] = 1_000_000
    with tempfile.TemporaryDirectory() as tmp:
        profile_path = Path(tmp) / "fast.yaml"
        profile_path.write_text(yaml.safe_dump(data))
        args = ("--serial", "pty", "--profile", str(profile_path))
        delays: list[float] = []
        with (
            device_process(*args) as address,
            StimulatorClient.open(address, fast_link("serial")) as stim,
        ):
            clock = stim.link.clock

            def heard(msg: object, arrived_ns: int) -> None:
                if getattr(msg, "name", "") == "EmgSamples":
                    delays.append((clock() - arrived_ns) / 1e6)

            stim.link.subscribe(heard)
            stim.write_safety_config(standard_config())
            stim.set_emg_stream([1], 2500)
            time.sleep(seconds)
        return delays


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pty-s", type=float, default=3.0, help="seconds on a pty (0: skip)")
    args = parser.parse_args()
    print(
        "| stream | EmgSamples/s | tags/s | wait p50 ms | wait p99 ms | wait max ms "
        "| host receive per batch, tags checked us | without us | the gate alone us |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for mask, rate in STREAMS:
        key, wire = recorded(mask, rate)
        waits = waits_ms(wire)
        tags = sum(is_emg_tag(s.frame) for s in wire)
        frames = sum(s.frame[0] == EMG_ID for s in wire)
        with_tags = min(receive_s(key, wire, True) for _ in range(5))
        without = min(receive_s(key, wire, False) for _ in range(5))
        gate = min(gate_s(key, wire) for _ in range(5))
        n = bin(mask).count("1")
        print(
            f"| {n} x {rate / 1000:g} kHz | {frames / 2:.0f} | {tags / 2:.0f} | "
            f"{percentile(waits, 0.5):.1f} | {percentile(waits, 0.99):.1f} | {max(waits):.1f} | "
            f"{with_tags / tags * 1e6:.0f} | {without / tags * 1e6:.0f} | "
            f"{gate / tags * 1e6:.0f} |",
            flush=True,
        )
    if args.pty_s > 0:
        delays = pty_delays_ms(args.pty_s)
        print(
            f"\npty, 1 x 2.5 kHz, {len(delays)} EmgSamples: arrival to delivery p50 "
            f"{statistics.median(delays):.2f} ms, p99 {percentile(delays, 0.99):.2f} ms "
            f"(load average {os.getloadavg()[0]:.1f})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
