"""The host loop's IPC: JSON lines over the loop process's stdin/stdout.

Commands (stdin, one JSON object per line):

    {"cmd": "estop"}                                  all outputs 0, latched
    {"cmd": "reset"}                                  reset the e-stop, re-arm (standby)
    {"cmd": "press", "handle": "left", "control": "swing", "hold_s": 0.1}
                      handle left|right; control run|swing|lateral|medial|forward|backward
    {"cmd": "status"}                                 answer with one status line
    {"cmd": "stop"}                                   leave the loop (outputs off, disarmed)

Output (stdout, one JSON object per line): {"type": "ready", ...} once the
device is programmed and armed; {"type": "event", ...} for every loop event
(transitions, refusals, supervisor corrections, faults); {"type": "status",
...} on request; {"type": "error", "detail": ...} for a command that could
not be parsed (nothing else happens); {"type": "done", "stats": ...} at exit.

A malformed line is reported and ignored: the loop never stops for it."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from typing import IO, Any

from hal.protocol import Control, Handle

CONTROLS = {"run", "swing", "lateral", "medial", "forward", "backward"}


class IpcError(ValueError):
    pass


def parse_command(line: str) -> dict[str, Any]:
    try:
        msg = json.loads(line)
    except json.JSONDecodeError as exc:
        raise IpcError(f"not JSON: {exc.msg} at column {exc.colno}") from exc
    if not isinstance(msg, dict) or not isinstance(msg.get("cmd"), str):
        raise IpcError("expected an object with a string 'cmd'")
    cmd = msg["cmd"]
    if cmd in ("estop", "reset", "status", "stop"):
        return {"cmd": cmd}
    if cmd == "press":
        handle, control = msg.get("handle"), msg.get("control")
        if handle not in ("left", "right"):
            raise IpcError(f"press: handle {handle!r} (allowed: left, right)")
        if control not in CONTROLS:
            raise IpcError(f"press: control {control!r} (allowed: {', '.join(sorted(CONTROLS))})")
        hold = msg.get("hold_s", 0.1)
        if not isinstance(hold, int | float) or not 0 < hold <= 60:
            raise IpcError(f"press: hold_s {hold!r} (allowed: >0-60 s)")
        return {
            "cmd": "press",
            "handle": Handle[handle.upper()],
            "control": Control[control.upper()],
            "hold_s": float(hold),
        }
    raise IpcError(f"unknown cmd {cmd!r}")


class StdioIpc:
    def __init__(self, inp: IO[str], out: IO[str]) -> None:
        self.inp = inp
        self.out = out
        self._lock = threading.Lock()

    def send(self, msg_type: str, /, **payload: Any) -> None:
        with self._lock:
            self.out.write(json.dumps({"type": msg_type, **payload}, default=str) + "\n")
            self.out.flush()

    def serve(self, handle: Callable[[dict[str, Any]], None]) -> threading.Thread:
        def reader() -> None:
            for line in self.inp:
                if not line.strip():
                    continue
                try:
                    handle(parse_command(line))
                except IpcError as exc:
                    self.send("error", detail=str(exc))
            handle({"cmd": "stop"})  # stdin closed: the owner went away

        thread = threading.Thread(target=reader, name="loop-ipc", daemon=True)
        thread.start()
        return thread
