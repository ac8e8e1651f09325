"""What protocol 3's tags cost: the AES-CMAC per frame (compute, verify, both
directions), the bus load of the tags at the device's maximum rates on a
1 Mbit/s CAN bus, and the command round trip with tags against without, on
the same run (pty and SLCAN): two devices started side by side, one tagging
in both directions, one using bound frames on their CRC alone (``fes device
--accept-untagged``: no tags checked nor sent, the protocol-2 baseline),
commands alternating between them. The tagged round trip holds both tags:
the command's (the device waits for it) and the ack's (the host waits for
it).

    python bench/auth_cost.py [--n 300] [--load-only]

Bus load: the virtual firmware run for 1 s of simulated time in a session
with all six channels at 50 Hz (its frames and tags counted, the owner's
heartbeats too), plus the largest EMG stream the device accepts on the bus
(hal/emg_link.py's budget) from the firmware's EMG front end, with its batch
tags (hal/emg_tags.py), each frame at the worst-case 135 bits.

A pty moves bytes as fast as the kernel does, so the wire's share of the
extra frame (18 bytes: 1.56 ms at 115 200 baud; ~130 bits on CAN: 0.26 ms at
500 kbit/s) is given beside the measured difference."""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

# The same device process and percentile as the round trip without tags.
from link_latency import device_process, percentile

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests' firmware driver

from hal.auth import STREAM_COMMANDS, VIRTUAL_DEVICE_KEY, SessionKey
from hal.catalog import load_catalog
from hal.emg_link import CAN_FRAME_BITS, STREAM_RATE_RANGE_HZ, link_frame_capacity_per_s
from hal.errors import CommandRejected
from hal.host_link import HostLink, LinkTiming
from hal.link import open_transport
from hal.profile import default_hardware_profile

LINKS = (
    ("serial pty", ("--serial", "pty"), 18 * 10 / 115_200 * 1e3),
    ("CAN slcan pty", ("--can", "slcan"), 130 / 500_000 * 1e3),
)


CAN_BITRATE = 1_000_000
EMG_ID = load_catalog().frame_id("EmgSamples")
EMG_RATES_HZ = (1000, 2000, 2500, 5000)


def tag_cost_us(n: int) -> tuple[float, float, float, float]:
    """p50 us: host tag made, checked (by the device); device tag made, checked (by the host)."""
    key = SessionKey.derive(VIRTUAL_DEVICE_KEY, 0xC0FFEE42, 1)
    data = bytes(range(8))
    made, checked, dev_made, dev_checked = [], [], [], []
    for i in range(n):
        t0 = time.perf_counter_ns()
        tag = key.tag(0x100, data, STREAM_COMMANDS, i)
        t1 = time.perf_counter_ns()
        key.verify(0x100, data, STREAM_COMMANDS, i, tag)
        t2 = time.perf_counter_ns()
        dev_tag = key.device_tag(0x081, data, i)
        t3 = time.perf_counter_ns()
        key.verify_device(0x081, data, i, dev_tag)
        t4 = time.perf_counter_ns()
        made.append((t1 - t0) / 1e3)
        checked.append((t2 - t1) / 1e3)
        dev_made.append((t3 - t2) / 1e3)
        dev_checked.append((t4 - t3) / 1e3)
    return tuple(statistics.median(x) for x in (made, checked, dev_made, dev_checked))  # type: ignore[return-value]


def max_emg_stream() -> tuple[int, int]:
    """(channel mask, rate Hz) of the largest EMG stream the device accepts on the bus."""
    profile = default_hardware_profile()
    link = profile.link.__class__(**{**vars(profile.link), "can_bitrate": CAN_BITRATE})
    budget = link_frame_capacity_per_s(profile.__class__(**{**vars(profile), "link": link}), "can")
    lo, hi = STREAM_RATE_RANGE_HZ
    _, rate, n = max(
        (n * rate, rate, n)
        for n in range(1, profile.channel_count + 1)
        for rate in EMG_RATES_HZ
        if lo <= rate <= hi and n * rate <= budget  # half the frames, two samples each
    )
    return (1 << n) - 1, rate


def measured_frames_per_s() -> tuple[Counter[str], int, int]:
    """1 s of the virtual firmware in a session, six channels at 50 Hz: the
    device's frames by name, its tags, and the owner's heartbeat frames (each
    with its Authenticator)."""
    from tests.firmware_driver import Driver  # the deterministic firmware driver

    d = Driver()
    d.connect_and_arm()
    for channel in range(1, 7):
        d.set(channel, 20, hz=50)
    d.advance(200_000)
    d.sent.clear()
    d.advance(1_000_000)
    names = Counter(tx.name for tx in d.sent)
    tags = sum(tx.tag_frame is not None for tx in d.sent)
    return names, tags, 2 * 20  # Driver heartbeats every 50 ms, each with its tag


def measured_emg_per_s() -> tuple[int, int, str]:
    """1 s of the largest EMG stream on a 1 Mbit/s CAN bus from the virtual
    firmware and its EMG front end: EmgSamples, their batch tags, and what
    the stream is."""
    from tests.emg_rig import EmgRig, is_emg_tag

    mask, rate = max_emg_stream()
    rig = EmgRig(kind="can")
    rig.open()
    rig.stream(mask, rate)
    rig.run(200_000)
    wire = rig.run(1_000_000)
    frames = sum(s.frame[0] == EMG_ID for s in wire)
    tags = sum(is_emg_tag(s.frame) for s in wire)
    n = bin(mask).count("1")
    return frames, tags, f"{n * rate} samples/s ({n} x {rate // 1000} kHz)"


def print_bus_load() -> None:
    names, tags, host = measured_frames_per_s()
    emg, emg_tags, stream = measured_emg_per_s()
    device = sum(names.values())
    capacity = CAN_BITRATE / CAN_FRAME_BITS
    print(
        f"Bus load at the device's maximum rates, CAN {CAN_BITRATE // 1000} kbit/s, "
        f"{CAN_FRAME_BITS} bits/frame ({capacity:.0f} frames/s):\n"
    )
    print("| traffic | frames/s | of the bus |")
    print("|---|---|---|")
    rows = [
        ("device frames (6 ch x 50 Hz PulseSync + statuses), measured", device),
        ("their DeviceAuthenticators (one per bound frame), measured", tags),
        ("owner's heartbeats and their Authenticators", host),
        (f"EMG at its maximum accepted stream, {stream}, measured", emg),
        ("its batch DeviceAuthenticators (one per batch of <= 8), measured", emg_tags),
    ]
    for what, n in rows:
        print(f"| {what} | {n:.0f} | {100 * n / capacity:.1f} % |")
    total = device + tags + host + emg + emg_tags
    print(f"| **total, as built** | {total:.0f} | {100 * total / capacity:.1f} % |")
    per_frame = total - emg_tags + emg
    print(
        f"| (EMG with a tag per frame instead) | {per_frame:.0f} | "
        f"{100 * per_frame / capacity:.1f} % |\n"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=300, help="commands per link and mode")
    parser.add_argument("--load-only", action="store_true", help="tag cost and bus load only")
    args = parser.parse_args()
    made, checked, dev_made, dev_checked = tag_cost_us(max(200, args.n))
    print(
        f"Tag per frame (p50, AES-128-CMAC): host frame: compute {made:.1f} us, verify "
        f"{checked:.1f} us; device frame: compute {dev_made:.1f} us, verify {dev_checked:.1f} us\n"
    )
    print_bus_load()
    if args.load_only:
        return 0
    print(
        "| link | tags | RTT p50 ms | RTT p99 ms | extra wire time at line rate ms "
        "| sessions re-opened |"
    )
    print("|---|---|---|---|---|---|")
    timing = LinkTiming(ack_timeout_s=0.25)
    for name, device_args, wire_ms in LINKS:
        with (
            device_process(*device_args) as tagged_addr,
            device_process(*device_args, "--accept-untagged") as plain_addr,
        ):
            links = {
                True: HostLink(open_transport(tagged_addr), timing, pairing_key=VIRTUAL_DEVICE_KEY),
                False: HostLink(
                    open_transport(plain_addr),
                    timing,
                    pairing_key=VIRTUAL_DEVICE_KEY,
                    send_tags=False,
                ),
            }
            samples: dict[bool, list[float]] = {True: [], False: []}
            lost = {True: 0, False: 0}
            try:
                for link in links.values():
                    link.start()
                for i in range(args.n):
                    for tags, link in links.items():
                        t0 = time.perf_counter_ns()
                        try:
                            link.command("SetSequence", {"channel": 1 + i % 6, "offset_us": i % 50})
                        except CommandRejected:
                            # The session timed out (two devices and two hosts
                            # on a loaded machine): counted, and opened again.
                            lost[tags] += 1
                            link.connect()
                            continue
                        samples[tags].append((time.perf_counter_ns() - t0) / 1e6)
            finally:
                for link in links.values():
                    link.close()
        for tags in (False, True):
            rtt = samples[tags]
            extra = f"{wire_ms:.2f}" if tags else "0"
            print(
                f"| {name} | {'yes' if tags else 'no (v2 baseline)'} | "
                f"{statistics.median(rtt):.2f} | {percentile(rtt, 0.99):.2f} | {extra} | "
                f"{lost[tags]} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
