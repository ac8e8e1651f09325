"""``python -m tests [PYTEST ARGS]``: the whole suite in two phases, the test
command of the README and of ``.ci/run``.

1. Everything not marked ``exclusive``, on two worker processes
   (pytest-xdist, ``--dist loadfile``: a module's tests stay on one worker,
   so a module-scoped device is started once), handed out longest module
   first (``tests/module_weights.py``), so no long module is left to run
   alone at the end.
2. The ``exclusive`` tests, alone: the ones that run the device, a fault
   proxy and the host as threads of the test process on the protocol's real
   timeouts (fault campaigns, LSL clock alignment). Beside a second busy
   worker they miss a 100 ms ack now and then, which is what a loaded machine
   does, not what they test.

Why two phases: the suite is mostly waiting (real processes on real time),
so two workers on two cores take about 40 % off the wall time, which keeps
``.ci/run`` inside its 15 minutes. ``python -m pytest`` still runs
everything in one process, as before.

Bytecode: an environment with ``PYTHONDONTWRITEBYTECODE`` (this machine's)
compiles every module from source in every process: pytest's collection of
the suite cost 13.9 CPU-s instead of 6.2, three times a run, and each of the
hundreds of device, loop and console processes the tests start paid its
imports' compile again. The phases (and every process they start) cache it
under ``PYTHONPYCACHEPREFIX`` in the temporary folder instead, so the tree
still gets no ``__pycache__``; a prefix already set is kept.

Signals: a shell that starts the command in the background (``cmd &`` in a
script, ``nohup``) hands it SIGINT ignored, and every process the tests
start would inherit that: the Ctrl-C tests (tests/test_shutdown*.py) would
then test a patient nobody can interrupt, and fail. The phases get SIGINT's
default back.

Exit status: pytest's, the worse of the two; 5 (nothing collected) only if
neither phase ran a test, so a filter that selects tests of one phase is
fine, a run that tests nothing is not."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

NO_TESTS = 5


def split_args(args: list[str]) -> tuple[str | None, str | None, list[str]]:
    """The caller's ``-m EXPR`` (combined with each phase's), ``-n N`` (the
    first phase's workers; the second runs alone whatever is asked) and the
    rest, for both phases."""
    rest: list[str] = []
    expr = workers = None
    it = iter(args)
    for a in it:
        if a in ("-m", "-n", "--numprocesses"):
            value = next(it, None)
            if a == "-m":
                expr = value
            else:
                workers = value
        elif a.startswith("-m") and len(a) > 2:
            expr = a[2:]
        elif a.startswith("-n") and len(a) > 2:
            workers = a[2:]
        elif a.startswith("--numprocesses="):
            workers = a.split("=", 1)[1]
        else:
            rest.append(a)
    return expr, workers, rest


# Each phase lists its slowest tests, so a CI log says where the suite's
# minutes go (issue 27: the suite against its 6 minutes), unless the caller
# asks for another number.
SLOWEST = ["--durations=25"]


def phase_env(environ: dict[str, str]) -> dict[str, str]:
    """The phases' environment: bytecode cached outside the tree (module doc)."""
    env = dict(environ)
    if env.pop("PYTHONDONTWRITEBYTECODE", None) is not None and not env.get("PYTHONPYCACHEPREFIX"):
        cache = Path(tempfile.gettempdir()) / f"fes-tests-pycache-{os.getuid()}"
        env["PYTHONPYCACHEPREFIX"] = str(cache)
    return env


def phase(marker: str, user_marker: str | None, args: list[str], extra: list[str]) -> int:
    expr = marker if user_marker is None else f"({user_marker}) and {marker}"
    slowest = [] if any(a.startswith("--durations") for a in extra) else SLOWEST
    return subprocess.call(
        [sys.executable, "-m", "pytest", "-m", expr, *args, *slowest, *extra],
        env=phase_env(dict(os.environ)),
    )


def restore_sigint() -> None:
    """SIGINT's default for the phases, if this process was started with it
    ignored (module doc): a handler, unlike SIG_IGN, is not inherited."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def main(argv: list[str]) -> int:
    restore_sigint()
    user_marker, asked_workers, extra = split_args(argv)
    workers = asked_workers or os.environ.get("FES_TEST_WORKERS", "2")
    try:
        parallel = phase(
            "not exclusive",
            user_marker,
            ["-n", workers, "--dist", "loadfile", "--no-loadscope-reorder"],
            extra,
        )
        alone = phase("exclusive", user_marker, [], extra)
    except KeyboardInterrupt:  # pytest got the Ctrl-C too and said what it stopped
        return 130
    codes = [parallel, alone]
    if all(c == NO_TESTS for c in codes):
        return NO_TESTS
    failed = [c for c in codes if c not in (0, NO_TESTS)]
    return max(failed) if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
