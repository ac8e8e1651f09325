"""``fes device --rehastim2 [pty] | --rehastim2 --tcp HOST:PORT``: the RehaStim 2
emulator as a process of its own; prints ``READY rehastim2:<port>`` once
serving, then runs until SIGTERM/SIGINT; SIGUSR1 presses its emergency switch."""

from __future__ import annotations

import signal
import sys
import threading
from types import FrameType

from hal.streams import ByteStream, FdStream
from sim.pty_link import open_pty
from sim.rehastim2 import RehaStim2Emulator
from sim.rehastim2_runner import RehaStim2Runner
from sim.tcp_link import TcpServerStream


def serve(tcp: str | None, log_path: str | None) -> int:
    stream: ByteStream
    slave_fd: int | None = None
    if tcp:
        host, _, port = tcp.rpartition(":")
        if host not in ("127.0.0.1", "localhost", "::1"):
            print("fes device: --tcp serves on loopback only (127.0.0.1)", file=sys.stderr)
            return 2
        server = TcpServerStream(host, int(port))
        addr, bound = server.address
        stream, address = server, f"rehastim2:socket://{addr}:{bound}"
    else:
        pty = open_pty()
        stream, address = FdStream(pty.master_fd), f"rehastim2:{pty.slave_path}"
        slave_fd = pty.slave_fd
    log_file = open(log_path, "a") if log_path else None  # noqa: SIM115 (closed below)
    runner = RehaStim2Runner(
        stream, RehaStim2Emulator(log_file=log_file), pty_slave_fd=slave_fd
    ).start()
    done = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        if signum == signal.SIGUSR1:
            runner.press_emergency_switch()
        else:
            done.set()

    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1):
        signal.signal(sig, on_signal)
    print(f"READY {address}", flush=True)
    done.wait()
    runner.close()
    if log_file is not None:
        log_file.close()
    print(
        f"rehastim2 counters: {dict(runner.emulator.counters)}, "
        f"pulses: {dict(runner.emulator.delivered)}",
        file=sys.stderr,
        flush=True,
    )
    return 0
