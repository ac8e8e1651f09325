"""Commands leave the real-time loop without the loop waiting for them.

The loop submits calls (a stimulator client's ``set_intensity``, ``set_phase``,
``arm``...) keyed by what they set; one sender thread makes them one at a
time, each waiting for its own ack and retries as the client does; the loop
reads the outcomes at the start of a later tick. A call not yet started is
dropped when a newer one with the same key comes (the latest intensity of a
channel is the only one worth sending), and the newer one goes to the end:
the queue is the latest commands in the order they were submitted, so
"phase first, then currents" holds. (Keeping the older one's place instead
sent a swing leg's quadriceps 0 mA before the swing's SetPhase, which the
device refuses.) One call at a time keeps the device's command stream in
order (its receiver drops a command that arrives after a later one).

Time: every stamp (``submitted_ns``, ``done_ns``) and wait is on
``clock_ns``, the loop's clock. Without the sender thread
(``sender_thread=False``) whoever owns the clock makes the calls, one at a
time, with ``run_next`` (a single-threaded simulated-time driver)."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any

from control.errors import ControlError
from hal.latency_trace import mark
from hal.link_clock import NsClock, wait_until_on


@dataclass
class Outcome:
    key: Hashable
    label: str
    error: BaseException | None
    submitted_ns: int
    done_ns: int

    @property
    def ok(self) -> bool:
        return self.error is None


class CallDropped(ControlError):
    """A call cleared from the queue before it was sent (by an e-stop, a
    hand-over or a take-over): it never reached the device."""

    def __init__(self, label: str) -> None:
        super().__init__(f"{label}: not sent (cleared by a stop or a hand-over)")


@dataclass
class _Call:
    key: Hashable
    label: str
    fn: Callable[..., Any]
    args: tuple[Any, ...]
    submitted_ns: int


class CommandPipeline:
    """The sender thread and its queue of the latest call per key (see the
    module docstring); ``outcomes`` returns what finished since last asked."""

    def __init__(
        self,
        name: str = "loop-commands",
        clock_ns: NsClock = time.monotonic_ns,
        sender_thread: bool = True,
    ) -> None:
        self._clock_ns = clock_ns
        self._pending: deque[_Call] = deque()
        self._lock = threading.Lock()
        self._work = threading.Condition(self._lock)
        self._outcomes: deque[Outcome] = deque(maxlen=10_000)
        self._busy = False
        self._stop = False
        self.sent = 0
        self.coalesced = 0
        self._thread: threading.Thread | None = None
        if sender_thread:
            self._thread = threading.Thread(target=self._run, name=name, daemon=True)
            self._thread.start()

    def submit(self, key: Hashable, label: str, fn: Callable[..., Any], *args: Any) -> None:
        with self._work:
            for call in self._pending:
                if call.key == key:
                    self._pending.remove(call)
                    self.coalesced += 1
                    break
            self._pending.append(_Call(key, label, fn, args, self._clock_ns()))
            self._work.notify()

    def clear(self, answer: frozenset[Hashable] = frozenset()) -> int:
        """Drop every call not yet started (after an e-stop: they would be
        refused, and none of them is wanted any more). A dropped call whose
        key is in ``answer`` still gets an outcome, failed with
        ``CallDropped``: its caller waits for one (a reset, a take-over),
        and without it would wait for good."""
        now_ns = self._clock_ns()
        with self._lock:
            dropped = list(self._pending)
            self._pending.clear()
            for call in dropped:
                if call.key in answer:
                    self._outcomes.append(
                        Outcome(call.key, call.label, CallDropped(call.label), call.submitted_ns,
                                now_ns)
                    )  # fmt: skip
            return len(dropped)

    def outcomes(self) -> list[Outcome]:
        with self._lock:
            out = list(self._outcomes)
            self._outcomes.clear()
            return out

    @property
    def idle(self) -> bool:
        with self._lock:
            return not self._pending and not self._busy

    @property
    def pending_keys(self) -> set[Hashable]:
        with self._lock:
            keys = {c.key for c in self._pending}
            return keys

    def wait_idle(self, timeout_s: float) -> bool:
        return wait_until_on(lambda: self.idle, timeout_s, self._clock_ns, 0.002)

    def close(self, timeout_s: float = 2.0) -> None:
        with self._work:
            self._stop = True
            self._work.notify()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def run_next(self) -> bool:
        """Without the sender thread: make the oldest call waiting, on the
        caller's thread (it blocks as long as the call waits for its ack).
        False when none was waiting, or one is being made."""
        with self._lock:
            if not self._pending or self._busy:
                return False
            call = self._pending.popleft()
            self._busy = True
        self._make(call)
        return True

    def _run(self) -> None:
        while True:
            with self._work:
                while not self._pending and not self._stop:
                    self._work.wait()
                if self._stop and not self._pending:
                    return
                call = self._pending.popleft()
                self._busy = True
            self._make(call)

    def _make(self, call: _Call) -> None:
        """One call, its outcome kept (``_busy`` set by the caller)."""
        error: BaseException | None = None
        mark("h_sender")
        try:
            call.fn(*call.args)
        except Exception as exc:
            error = exc
        with self._lock:
            self._busy = False
            self.sent += 1
            self._outcomes.append(
                Outcome(call.key, call.label, error, call.submitted_ns, self._clock_ns())
            )
