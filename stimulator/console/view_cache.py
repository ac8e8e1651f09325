"""What the console page shows of the loop: the latest telemetry, events,
M-wave features and inputs (bounded), and the loop's own messages (ready,
status, error, done). Filled from the loop's messages after they are
recorded; read by the page's snapshot."""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from stimulator.console.device_freshness import Freshness
from stimulator.console.loop_process import Message


@dataclass
class ViewCache:
    telemetry: deque[Message] = field(default_factory=lambda: deque(maxlen=1200))
    events: deque[Message] = field(default_factory=lambda: deque(maxlen=500))
    mwaves: deque[Message] = field(default_factory=lambda: deque(maxlen=600))
    inputs: deque[Message] = field(default_factory=lambda: deque(maxlen=10))
    ready: Message | None = None
    loop_error: str | None = None
    loop_done: Message | None = None
    loop_status: Message | None = None
    status_seen: threading.Event = field(default_factory=threading.Event)
    device: Freshness = field(default_factory=Freshness)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def take(self, kind: str, msg: Message) -> None:
        """One message from the loop, by its type."""
        with self.lock:
            if kind == "telemetry":
                self.telemetry.append(msg)
                t_wall_s = msg.get("t_wall_s")
                if isinstance(t_wall_s, float):
                    self.device = self.device.after(
                        bool(msg.get("device_alive")), t_wall_s, msg.get("device_state")
                    )
            elif kind == "event":
                self.events.append(msg)
                if msg.get("kind") == "input":
                    self.inputs.append(msg)
            elif kind == "mwave":
                self.mwaves.append(msg)
            elif kind == "ready":
                self.ready = msg
            elif kind == "status":
                self.loop_status = msg
                self.status_seen.set()
            elif kind == "error":
                self.loop_error = str(msg.get("detail"))
            elif kind == "done":
                self.loop_done = msg

    def add_event(self, msg: Message) -> None:
        with self.lock:
            self.events.append(msg)

    def restart(self) -> None:
        """A new loop process: what the last one said no longer holds."""
        self.ready = None
        self.loop_error = None
        self.loop_done = None

    def device_lost(self) -> str | None:
        """ "device lost at HH:MM:SS (last heard …)" while the device is not
        answering, else None."""
        with self.lock:
            return self.device.lost_words()

    def latest_telemetry(self) -> Message | None:
        return self.telemetry[-1] if self.telemetry else None

    def walker_state(self) -> str | None:
        """The walker state of the latest telemetry (None: none yet)."""
        latest = self.latest_telemetry()
        state = latest.get("state") if latest else None
        return None if state is None else str(state)

    def standing_state(self) -> str | None:
        """The walker state while the patient is not seated, else None."""
        state = self.walker_state()
        return None if state in (None, "STANDBY") else state

    def page_view(self) -> dict[str, Any]:
        """The part of the page's snapshot this cache holds (call under ``lock``)."""
        return {
            "ready": self.ready,
            "telemetry": self.latest_telemetry(),
            "events": list(self.events)[-100:],
            "inputs": list(self.inputs),
            "mwaves": list(self.mwaves)[-50:],
            "device_heard": self.device.page(),
        }
