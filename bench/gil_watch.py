"""What holds the GIL in a real-time run: ``fes demo`` with a watcher thread
at SCHED_FIFO 30 that wakes every 2 ms and, after each wake-up later than
``--gap-ms``, prints the time, how late, and where every other thread was
(the one that just gave the GIL back is still next to the call that held
it), with the main thread's whole stack for the longest ones. How the
demo's lost device at start was found (stop 35: the loop's full garbage
collection, control/realtime.py).

    python bench/gil_watch.py [--gap-ms 30] [--stack-ms 60] [--watch-s 40] [--out DIR]

Writes the gaps to DIR/gil-gaps.txt and the demo's files to DIR (default:
a temporary folder, named at the end). Without SCHED_FIFO permission the
watcher runs at normal priority and its own lateness is in the figures."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from control.realtime import where_other_threads_are  # noqa: E402

WATCHER_PRIORITY = 30  # above the loop (20) and its helpers (18)


def watch(out: Path, gap_s: float, stack_s: float, watch_s: float, t0: float) -> None:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(WATCHER_PRIORITY))
        note = f"watcher at SCHED_FIFO {WATCHER_PRIORITY}"
    except (AttributeError, OSError) as exc:
        note = f"watcher at normal priority ({exc.__class__.__name__})"
    lines = [note]
    main_id = threading.main_thread().ident
    last = time.monotonic()
    while last - t0 < watch_s:
        time.sleep(0.002)
        now = time.monotonic()
        late_s = now - last
        if late_s > gap_s:
            lines.append(f"{now - t0:8.3f} s  {late_s * 1000:6.1f} ms  {where_other_threads_are()}")
            frame = sys._current_frames().get(main_id) if main_id is not None else None
            if frame is not None and late_s > stack_s:
                lines.append("".join(traceback.format_stack(frame)))
        last = now
    (out / "gil-gaps.txt").write_text("\n".join(lines) + "\n")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gap-ms", type=float, default=30.0)
    parser.add_argument("--stack-ms", type=float, default=60.0)
    parser.add_argument("--watch-s", type=float, default=40.0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="gil-watch-"))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    watcher = threading.Thread(
        target=watch,
        args=(out, args.gap_ms / 1000, args.stack_ms / 1000, args.watch_s, t0),
        daemon=True,
    )
    watcher.start()
    from stimulator.commands.cli import main as fes

    code = fes(["demo", "--out", str(out)])
    watcher.join(max(0.0, args.watch_s - (time.monotonic() - t0)) + 1.0)
    print(f"gaps: {out / 'gil-gaps.txt'}")
    return code


if __name__ == "__main__":
    raise SystemExit(main())
