"""The machine's own floor under every real-time figure: how late a thread that
asks to wake in 1 ms actually runs, at normal priority and with the loop's
real-time policy (control.realtime.prepare_process: SCHED_FIFO if permitted,
else nice), alone and beside a CPU-busy process.

    python bench/wakeup_floor.py [--seconds 8]

No code of the walker path can beat the row of its own policy: an input that
reaches a process which is not running waits at least this long. The walker
latency (bench/walker_latency.py) is compared with this floor in the same
run of bench/run_all.py. On a virtual machine the hypervisor's steal shows
here too, for every policy: the guest cannot schedule a vCPU the host took."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

SLEEP_S = 0.001

PROBE = """
import sys, time
sys.path.insert(0, {root!r})
notes = []
if {realtime!r}:
    from control.realtime import prepare_process
    notes = prepare_process()
late = []
end = time.monotonic() + {seconds!r}
while time.monotonic() < end:
    t0 = time.perf_counter()
    time.sleep({sleep!r})
    late.append((time.perf_counter() - t0 - {sleep!r}) * 1e3)
late.sort()
print(len(late), late[len(late) // 2], late[int(0.99 * len(late))], late[-1], "; ".join(notes))
"""


def probe(realtime: bool, seconds: float) -> tuple[int, float, float, float, str]:
    root = str(Path(__file__).resolve().parent.parent)
    code = PROBE.format(root=root, realtime=realtime, seconds=seconds, sleep=SLEEP_S)
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split(maxsplit=4)
    notes = out[4].strip() if len(out) > 4 else "normal priority"
    return int(out[0]), float(out[1]), float(out[2]), float(out[3]), notes


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0)
    args = parser.parse_args()
    print(f"A {SLEEP_S * 1e3:g} ms sleep, {args.seconds:g} s per row: how late it wakes\n")
    print("| neighbour | policy | wake-ups | late p50 / p99 / max ms | what the policy got |")
    print("|---|---|---|---|---|")
    for busy in (False, True):
        neighbour = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
        try:
            time.sleep(0.2 if busy else 0.0)
            for realtime in (False, True):
                n, p50, p99, worst, notes = probe(realtime, args.seconds)
                print(
                    f"| {'CPU-busy process' if busy else 'none'} | "
                    f"{'loop real-time policy' if realtime else 'normal'} | {n} | "
                    f"{p50:.3f} / {p99:.3f} / {worst:.3f} | {notes} |",
                    flush=True,
                )
        finally:
            if neighbour is not None:
                neighbour.kill()
                neighbour.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
