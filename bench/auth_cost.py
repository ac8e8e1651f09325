"""What protocol 3's tags cost: the AES-CMAC per frame (compute, verify), and
the command round trip with tags against without, on the same run (pty and
SLCAN): two devices started side by side, one verifying tags, one using
bound frames on their CRC alone (``fes device --accept-untagged``, the
protocol-2 baseline), commands alternating between them.

    python bench/auth_cost.py [--n 300]

A pty moves bytes as fast as the kernel does, so the wire's share of the
extra frame (18 bytes: 1.56 ms at 115 200 baud; ~130 bits on CAN: 0.26 ms at
500 kbit/s) is given beside the measured difference."""

from __future__ import annotations

import argparse
import statistics
import sys
import time

# The same device process and percentile as the round trip without tags.
from link_latency import device_process, percentile

from hal.auth import STREAM_COMMANDS, VIRTUAL_DEVICE_KEY, SessionKey
from hal.errors import CommandRejected
from hal.host_link import HostLink, LinkTiming
from hal.link import open_transport

LINKS = (
    ("serial pty", ("--serial", "pty"), 18 * 10 / 115_200 * 1e3),
    ("CAN slcan pty", ("--can", "slcan"), 130 / 500_000 * 1e3),
)


def tag_cost_us(n: int) -> tuple[float, float]:
    key = SessionKey.derive(VIRTUAL_DEVICE_KEY, 0xC0FFEE42, 1)
    data = bytes(range(8))
    made, checked = [], []
    for i in range(n):
        t0 = time.perf_counter_ns()
        tag = key.tag(0x100, data, STREAM_COMMANDS, i)
        t1 = time.perf_counter_ns()
        key.verify(0x100, data, STREAM_COMMANDS, i, tag)
        made.append((t1 - t0) / 1e3)
        checked.append((time.perf_counter_ns() - t1) / 1e3)
    return statistics.median(made), statistics.median(checked)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=300, help="commands per link and mode")
    args = parser.parse_args()
    made, checked = tag_cost_us(max(200, args.n))
    print(f"Tag per frame: compute {made:.1f} us, verify {checked:.1f} us (p50, AES-128-CMAC)\n")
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
