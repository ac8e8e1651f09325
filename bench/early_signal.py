"""A Ctrl-C (or SIGTERM) in the first second of a command, many times, beside
busy loops: how often it does not end with the command's one line and exit
code (docs/realtime.md, "Stop 37").

    python bench/early_signal.py [--runs 100] [--signal INT|TERM] [--burners 2]

Each run starts ``python -m stimulator simulate`` in a session of its own
and sends the signal once its entry point's handlers are in (SIGTERM caught)
and it has spent 0.15 s of CPU, well inside its imports: the moment of
``tests/test_shutdown.py::test_a_signal_while_the_command_is_still_loading_is_one_line``.
Prints each run that ended otherwise (its exit status and what it wrote) and
a final count; exits 1 if any did. Before stop 37's fixes: 4 of 40 SIGINT
runs ended -2 beside two busy loops, 1 of 100 in a traceback, 1 of 60 with
exit 0; after: 0 of 200, and 0 of 100 for SIGTERM."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the tests' helpers
from tests.proc_status import catches, cpu_s

ROOT = Path(__file__).resolve().parent.parent
EXPECTED = {
    signal.SIGINT: (130, "fes simulate: interrupted (Ctrl-C)"),
    signal.SIGTERM: (143, "fes simulate: terminated (SIGTERM)"),
}
BURN = "while True:\n    pass\n"


def one_run(sig: signal.Signals, folder: Path) -> tuple[int, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "stimulator", "simulate", "configs/scenarios/recovery.yaml",
         "--out", str(folder / "r.json")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        cwd=ROOT,
    )  # fmt: skip

    def loading() -> bool:
        return cpu_s(proc.pid) >= 0.15 and catches(proc.pid, signal.SIGTERM)

    while proc.poll() is None and not loading():
        time.sleep(0.005)
    if proc.poll() is None:
        os.killpg(proc.pid, sig)
    _out, err = proc.communicate(timeout=60)
    return proc.returncode, err.strip()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--signal", choices=("INT", "TERM"), default="INT")
    parser.add_argument("--burners", type=int, default=2, help="busy loops beside the runs")
    args = parser.parse_args()
    sig = signal.Signals[f"SIG{args.signal}"]
    burners = [subprocess.Popen([sys.executable, "-c", BURN]) for _ in range(args.burners)]
    wrong = 0
    try:
        for i in range(args.runs):
            with tempfile.TemporaryDirectory() as folder:
                status, err = one_run(sig, Path(folder))
                if (status, err) != EXPECTED[sig] or (Path(folder) / "r.json").exists():
                    wrong += 1
                    print(f"run {i}: exit {status}\n{err}\n")
    finally:
        for burner in burners:
            burner.kill()
            burner.wait()
    print(
        f"{wrong} of {args.runs} SIG{args.signal} runs did not end with the one line and exit code"
    )
    return 1 if wrong else 0


if __name__ == "__main__":
    sys.exit(main())
