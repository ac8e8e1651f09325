"""The console's session: it supervises the loop process (and the virtual
device's, when the console starts one), records every message, and ends the
session safely. What the page shows is kept by ``view_cache``, the profiles
by ``profile_store``, calibration jobs run in ``calibration_jobs``.

Every message from the loop is recorded before anything else happens to it;
then it updates the page's view and goes to the page's live stream.

The STOP (:meth:`ConsoleState.emergency_stop`) does not depend on the loop:
it goes to the device by the console's stop input where the console has one
(the virtual stimulator's, hal/stop_input.py) *and* through the loop (belt
and braces), and it counts as done only when the device has confirmed it:
its answer on the stop input's feedback line, or its status in the loop's
telemetry showing ESTOP."""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError
from sqlalchemy.exc import SQLAlchemyError

from control.ipc_commands import Command, Disarm, Estop, Status, command_fields
from control.program import WalkingProgram
from hal.atomic_file import write_atomic
from hal.config_loader import ConfigError, load_model
from hal.deadline import Deadline
from hal.events import EventKind
from hal.profile import HardwareProfile
from stimulator.console.calibration_jobs import CalibrationJobs
from stimulator.console.device_freshness import wall_of
from stimulator.console.device_process import DeviceProcess, DeviceStartError
from stimulator.console.fatigue_watch import FatigueWatch
from stimulator.console.loop_process import LoopProcess, Message
from stimulator.console.patient_documents import PatientDocuments
from stimulator.console.profile_store import ProfileStore, progress_csv, progress_data
from stimulator.console.view_cache import ViewCache
from stimulator.data_dir import device_logs_dir
from stimulator.errors import StimulatorError
from stimulator.evaluate.calibrate import write_calibration
from stimulator.prescription.patient import PatientCalibration, calibration_path, load_patient
from stimulator.record.recorder import Recorder
from stimulator.safe_output import safe_print
from stimulator.store import reading
from stimulator.store.documents import Version
from stimulator.store.engine import one_line, sqlite_engine
from stimulator.store.errors import StoreError
from stimulator.store.shipper import Shipper, shipper_for
from stimulator.store.url import StoreUrl, sqlite_url

log = logging.getLogger(__name__)

READY_TIMEOUT_S = 30.0  # the loop opens the link, connects and programs the device
STOP_INPUT_WAIT_S = 0.5  # the device's answer on its stop input (it takes ~1 ms)
STOP_CONFIRM_S = 1.0  # from STOP to the device's confirmation by any path, at most
TELEMETRY_POLL_S = 0.005


class LinkUnavailable(StimulatorError, RuntimeError):
    """The stimulator at the given address cannot be reached (or did not start),
    or the loop's set-up was refused: ``exit_code`` is the loop's (3 not
    reached, 2 a profile that does not fit, 4 the device refused)."""

    def __init__(self, detail: str, exit_code: int = 3) -> None:
        super().__init__(detail)
        self.exit_code = exit_code


LIVE_KINDS = (
    "telemetry",
    "event",
    "mwave",
    "command",
    "ready",
    "loop_exit",
    "calibration",
    "bench",
    "session_end",
    "done",
)


def _roles(ready: Message) -> dict[int, str]:
    channels = ready.get("channels") or {}
    return {int(ch): str(c.get("role", "")) for ch, c in channels.items()}


def _tolerate_quietly(what: str, fn: Callable[..., Any], *args: Any) -> None:
    """``fn(*args)``; a failure is logged: advice never stops the record."""
    try:
        fn(*args)
    except Exception:
        log.exception("%s failed", what)


def _tolerate(what: str, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``, or None if it raised (logged): on the way to a
    sit-down nothing may raise past the point the loop was told."""
    try:
        return fn(*args)
    except Exception:
        log.exception("ending the session: %s failed", what)
        return None


@dataclass
class Subscriber:
    queue: asyncio.Queue[Message]
    loop: asyncio.AbstractEventLoop
    dropped: int = 0


@dataclass(frozen=True)
class StopOutcome:
    """What a STOP came to: ``confirmed`` only when the device said so
    (``by``: which path brought its word), ``ms`` from the press to that
    word (or to giving up), ``detail`` the sentence for the page."""

    confirmed: bool
    by: str
    ms: float
    detail: str
    record: dict[str, Any] = field(default_factory=dict)

    def page(self) -> dict[str, Any]:
        return {"confirmed": self.confirmed, "by": self.by, "ms": self.ms, "detail": self.detail}


@dataclass
class ConsoleConfig:
    link: str
    hardware: Path
    patient: Path
    program: Path
    db: Path
    patients_dir: Path
    emg: str | None = None
    bench: str = "giat"
    own_device: bool = False  # start the virtual stimulator in a process of its own
    loop_args: tuple[str, ...] = ()  # passed on to loop_main (--lsl, --allow-no-fallback)
    # The clinic's store (--store, FES_STORE): the record is shipped there
    # from ``db``, the journal the loop writes to (None: the journal is all).
    store: StoreUrl | None = None


@dataclass
class ConsoleState:
    """The session the console runs: the loop process, the record, and the
    parts the page uses (``view``, ``profiles``, ``calibrations``)."""

    config: ConsoleConfig
    hardware: HardwareProfile = field(init=False)
    recorder: Recorder = field(init=False)
    shipper: Shipper | None = field(init=False, default=None)
    view: ViewCache = field(default_factory=ViewCache)
    profiles: ProfileStore = field(init=False)
    documents: PatientDocuments = field(init=False)
    calibrations: CalibrationJobs = field(init=False)
    loop: LoopProcess | None = None
    loop_log: Path | None = None  # the present loop process's stderr (``_spawn``)
    _spawns: int = 0
    device: DeviceProcess | None = None
    patient_id: str = ""
    say: Callable[[str], None] = safe_print
    last_stop: StopOutcome | None = None
    _pending: list[Message] | None = field(default_factory=list)
    _ended: str | None = None
    _fatigue: FatigueWatch | None = None
    _bench_force_n: dict[int, float] = field(default_factory=dict)
    # When the session began and the present stance did (wall clock): the
    # page's session and standing timers.
    started_wall_s: float = field(default_factory=time.time)
    standing_since_wall_s: float | None = None
    subscribers: list[Subscriber] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self.hardware = load_model(HardwareProfile, self.config.hardware)
        self.recorder = Recorder(self.config.db)
        if self.config.store is not None:
            self.shipper = shipper_for(self.config.db, self.config.store, self.say)
        self.profiles = ProfileStore(
            self.config.patients_dir, self.hardware, self.console_event, self.config.program
        )
        url = self.config.store or sqlite_url(self.config.db)
        self.documents = PatientDocuments(
            url,
            self.config.db.resolve().parent,
            file_is_truth=url.path is not None and url.path.resolve() == self.config.db.resolve(),
        )
        self.calibrations = CalibrationJobs(
            self.config.bench, self.publish, self.console_event, self.documents
        )

    # What the page and the tests read of the view.
    @property
    def telemetry(self) -> deque[Message]:
        return self.view.telemetry

    @property
    def events(self) -> deque[Message]:
        return self.view.events

    @property
    def mwaves(self) -> deque[Message]:
        return self.view.mwaves

    # ------------------------------------------------------------ loop
    def start(self) -> None:
        """The device (virtual by default), then the host loop; the session
        is recorded only once the loop has reached the stimulator, so a
        wrong address costs one line and no empty session."""
        self.take_newest_prescription()
        patient = load_patient(self.config.patient)
        patient.check_against(self.hardware, str(self.config.patient))
        self.patient_id = patient.patient_id
        meta: dict[str, Any] = {
            "patient_file": str(self.config.patient),
            "program": str(self.config.program),
            "loop_args": list(self.config.loop_args),
        }
        if self.config.own_device:
            logs = device_logs_dir(self.config.db)
            log = logs / f"device-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.jsonl"
            try:
                self.device = DeviceProcess(self.config.hardware, log)
            except DeviceStartError as exc:
                raise LinkUnavailable(str(exc)) from exc
            self.config.link = self.device.address
            meta |= {"device": "virtual stimulator (fes device --serial pty --plant)"}
            meta |= {"device_log": str(log)}
        self._spawn()
        meta |= {"loop_log": str(self.loop_log)}
        try:
            self._await_ready()
        except LinkUnavailable:
            if self.device is not None:
                self.device.stop()
            self.recorder.close()
            raise
        self.recorder.start_session(self.patient_id, self._link_words(), meta)
        with self._lock:
            for msg in self._pending or []:
                self._record(msg)
            self._pending = None
        if self.device is not None:
            self.device.follow_forces(self._on_bench)  # the plant's, by IPC

    def _link_words(self) -> str:
        if self.device is not None:
            return f"{self.config.link} (virtual stimulator)"
        return self.config.link

    def _await_ready(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        loop = self.loop
        assert loop is not None
        deadline = Deadline(timeout_s)
        while not deadline.expired:
            if loop.ready.wait(0.05):
                return
            if self.view.loop_error is not None or loop.ended.is_set():
                break
        else:
            loop.kill()
            raise LinkUnavailable(
                f"no answer from the stimulator at {self.config.link} within {timeout_s:g} s"
            )
        loop.wait_ended(5.0)
        code = loop.proc.returncode
        detail = self.view.loop_error or f"the host loop exited ({code})"
        # The loop's own exit code says which: not reached, or refused.
        raise LinkUnavailable(detail, code if code in (2, 3, 4) else 3)

    def _on_bench(self, reading: dict[str, Any]) -> None:
        self.on_loop_message({"type": "bench", **reading})

    def _spawn(self) -> None:
        self.view.restart()
        # The loop's warnings (its guards' failures, with their tracebacks)
        # in a file beside the device logs, not lost to /dev/null: its link
        # and controller run there, and what their guards catch must be seen.
        self.loop_log = device_logs_dir(self.config.db) / (
            f"loop-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}-{self._spawns}.log"
        )
        self._spawns += 1
        with open(self.loop_log, "a", encoding="utf-8") as stderr:
            self.loop = LoopProcess(
                self.config.link,
                self.config.hardware,
                self.config.patient,
                self.config.program,
                self.config.emg,
                self.on_loop_message,
                stderr=stderr,
                extra_args=self.config.loop_args,
            )
        if self.device is not None:
            self.device.watch(self.loop.pid)

    def on_loop_message(self, msg: Message) -> None:
        kind = str(msg.get("type", "unknown"))
        with self._lock:
            if self._pending is not None:
                self._pending.append(msg)  # before the session exists: kept for it
            else:
                self._record(msg)
        # Recorded as the loop said it; the page gets the wall clock too
        # (event times as clock time, a device's last word with its age).
        msg = {**msg, "t_wall_s": wall_of(msg.get("t_host_ns"))}
        self.view.take(kind, msg)
        if kind == "ready":
            # The loop arms the device when it programs it; the clinician
            # arms it here, explicitly, when the patient is ready to stand.
            self.command(Disarm())
            self.console_event("stimulator disarmed: press Arm when the patient is ready to stand")
        if kind == "ready":
            self._fatigue = FatigueWatch(_roles(msg))
        elif kind in ("telemetry", "bench"):
            _tolerate_quietly("watching for fatigue", self._watch, kind, msg)
        if kind in LIVE_KINDS:
            self.publish(msg)

    def _watch(self, kind: str, msg: Message) -> None:
        """The standing timer and the fatigue rule (fatigue_watch), from the
        loop's telemetry and the bench's forces."""
        forces = msg.get("force_n") or {}
        if kind == "bench":
            self._bench_force_n = {int(ch): float(v) for ch, v in forces.items()}
            return
        state = msg.get("state")
        standing = state not in (None, "STANDBY") and not msg.get("latched")
        if not standing:
            self.standing_since_wall_s = None
        elif self.standing_since_wall_s is None:
            self.standing_since_wall_s = float(msg["t_wall_s"])
        judged = standing and state != "SIT_DOWN" and bool(msg.get("device_alive"))
        force_n = {int(ch): float(v) for ch, v in forces.items()} or self._bench_force_n
        commanded = {int(ch): float(v) for ch, v in (msg.get("commanded_ma") or {}).items()}
        if self._fatigue is None:
            return
        for warning in self._fatigue.observe(time.monotonic(), judged, force_n, commanded):
            self.console_event(warning.words(), event_kind=EventKind.CONTROLLER)

    def _record(self, msg: Message) -> None:
        # The record first: a console that dies after this line still kept it.
        self.recorder.record(
            str(msg.get("type", "unknown")),
            {k: v for k, v in msg.items() if k != "type"},
            t_host_ns=msg.get("t_host_ns"),
            t_device_us=msg.get("t_device_us"),
        )

    def _record_console(self, payload: dict[str, Any]) -> None:
        with self._lock:
            if self._pending is not None:
                self._pending.append({"type": "console", **payload})
                return
        self.recorder.record("console", payload)

    def command(self, cmd: Command) -> bool:
        self._record_console({"action": cmd.name, **command_fields(cmd)})
        return self.loop is not None and self.loop.send(cmd)

    # ------------------------------------------------------------ STOP
    def emergency_stop(self) -> StopOutcome:
        """The console's STOP, by every path it has, at once: the loop is
        told on a thread of its own (a stalled loop, or a full pipe to it,
        never holds the rest up), the device's stop input is pressed on this
        one. Confirmed only by the device: its answer on the stop input, or
        else its ESTOP in the loop's telemetry within STOP_CONFIRM_S."""
        t0 = time.monotonic_ns()
        loop, device = self.loop, self.device
        told: list[bool] = []
        standing = self.view.standing_state()  # before the stop: who was standing

        def tell_loop() -> None:
            told.append(loop is not None and loop.send(Estop()))

        threading.Thread(target=tell_loop, name="estop-to-loop", daemon=True).start()
        paths = (["stop input"] if device is not None else []) + ["host loop"]
        self._record_console({"action": "estop", "cmd": "estop", "paths": paths})
        answer = device.press_stop(STOP_INPUT_WAIT_S) if device is not None else None
        record: dict[str, Any] = {}
        if answer is not None:
            record["stop_input"] = {
                "round_trip_ms": round(answer.round_trip_ms, 3),
                "report": None if answer.report is None else asdict(answer.report),
                "why": answer.why,
            }
        if answer is not None and answer.confirmed:
            assert answer.report is not None
            outcome = StopOutcome(
                True,
                "stop input",
                answer.round_trip_ms,
                f"STOP confirmed by the device in {answer.round_trip_ms:.1f} ms (the console's "
                "stop input, not through the host loop): every output 0, latched until Reset",
            )
        else:
            seen = self._await_device_estop(t0, loop)
            ms = (time.monotonic_ns() - t0) / 1e6
            if seen:
                outcome = StopOutcome(
                    True,
                    "host loop",
                    ms,
                    f"STOP confirmed by the device in {ms:.0f} ms (its status, through the "
                    "host loop): every output 0, latched until Reset",
                )
            else:
                why = [answer.why if answer is not None and answer.report is None else ""]
                if answer is not None and answer.report is not None:
                    why = [f"its stop input reports {answer.report.state}"]
                if loop is None or loop.ended.is_set():
                    why.append("the host loop is not running")
                elif not told:
                    why.append("the host loop does not read its commands")
                else:
                    why.append("no ESTOP in the device's status through the host loop")
                outcome = StopOutcome(
                    False,
                    "",
                    ms,
                    f"STOP NOT CONFIRMED by the device within {STOP_CONFIRM_S:g} s "
                    f"({'; '.join(w for w in why if w)}): press the stimulator's own stop "
                    "button",
                )
        record |= {"loop_told": told[0] if told else None}
        outcome = StopOutcome(outcome.confirmed, outcome.by, outcome.ms, outcome.detail, record)
        self.last_stop = outcome
        kind = EventKind.CONSOLE if outcome.confirmed else EventKind.FAULT
        self.console_event(outcome.detail, event_kind=kind, stop={**outcome.page(), **record})
        if standing is not None:
            # A stop cuts the quadriceps: a standing patient falls unless held.
            self.console_event(
                f"the patient was standing ({standing}) at the STOP: check him now "
                "(held by the walker and the staff, or on the floor?)",
                event_kind=EventKind.FAULT,
            )
        return outcome

    def _await_device_estop(self, t0_ns: int, loop: LoopProcess | None) -> bool:
        """The loop's telemetry, newer than the STOP, shows the device
        (answering) in ESTOP, within STOP_CONFIRM_S of the press."""
        deadline = Deadline(max(0.0, STOP_CONFIRM_S - (time.monotonic_ns() - t0_ns) / 1e9))
        while True:
            latest = self.view.latest_telemetry()
            if (
                latest is not None
                and int(latest.get("t_host_ns") or 0) >= t0_ns
                and latest.get("device_alive")
                and latest.get("device_state") == "ESTOP"
            ):
                return True
            if deadline.expired or loop is None or loop.ended.is_set():
                return False
            time.sleep(TELEMETRY_POLL_S)

    def latch_refusal(self) -> str | None:
        """Why the run button cannot stand the patient now because of an
        emergency stop (None: no stop is latched): the stop is reset first,
        then the device armed."""
        latest = self.view.latest_telemetry()
        if latest is None or latest.get("state") != "STANDBY":
            return None  # a press that may sit him down always reaches the loop
        if latest.get("device_state") == "ESTOP" or latest.get("latched"):
            return "e-stop latched: reset first (Reset stop, then Arm)"
        return None

    def request_loop_status(self, timeout_s: float = 2.0) -> Message | None:
        """The loop's own status (state, steps, lateness statistics), fresh."""
        self.view.status_seen.clear()
        if not self.command(Status()):
            return None
        return self.view.loop_status if self.view.status_seen.wait(timeout_s) else None

    def console_event(
        self, detail: str, event_kind: EventKind = EventKind.CONSOLE, **extra: Any
    ) -> None:
        msg = {
            "type": "event",
            "t_s": None,
            "t_wall_s": time.time(),
            "kind": event_kind,
            "detail": detail,
            **extra,
        }
        self._record_console({"detail": detail, **extra})
        self.view.add_event(msg)
        self.publish(msg)

    def active_profile_refusal(self, old: dict[str, Any], new: dict[str, Any]) -> str | None:
        """Why the profile in use may not change now (None: it may): nothing
        changes under a standing patient, and a ceiling is raised only while
        the stimulator is disarmed (the device refuses it otherwise)."""
        latest = self.view.latest_telemetry()
        state = self.view.walker_state()
        if state is not None and state != "STANDBY":
            return f"the patient is not seated ({state}): sit down first"
        try:
            before = {int(c["channel"]): float(c["ceiling_ma"]) for c in old.get("channels", [])}
            after = {int(c["channel"]): float(c["ceiling_ma"]) for c in new.get("channels", [])}
        except (KeyError, TypeError, ValueError):
            return None  # the schema check names what is wrong
        raised = [ch for ch, value in after.items() if value > before.get(ch, value)]
        device_state = latest.get("device_state") if latest else None
        if raised and device_state not in (None, "DISARMED"):
            return (
                f"ceiling of channel {raised[0]} raised while the stimulator is {device_state}: "
                "disarm first"
            )
        return None

    def switch_patient(self, path: Path) -> str | None:
        """Restart the loop with another profile; only while seated and disarmed."""
        latest = self.view.latest_telemetry()
        if latest is not None and latest.get("state") != "STANDBY":
            return f"the patient is not seated ({latest.get('state')}): sit down first"
        try:
            patient = load_patient(path)
            patient.check_against(self.hardware, str(path))
        except ConfigError as exc:
            return str(exc)
        if self.loop is not None:
            self.loop.stop()
        self.config.patient = path
        self.console_event(f"patient profile {path.name} in use ({patient.patient_id})")
        self._spawn()
        return None

    def end_session(self, why: str, signum: int = signal.SIGTERM) -> str:
        """End the session safely and say how: the loop is asked to end (it
        sits a standing patient down, then disarms the seated device), then
        the device and the record are closed. Returns the line to print.

        The loop is told first and nothing after it can stop the sit-down
        (issue 29): the words, the record and the page are each tried, and
        a failure is logged, never raised."""
        if self._ended is not None:
            return self._ended
        loop = self.loop
        running = loop is not None and not loop.ended.is_set()
        standing = _tolerate("reading the walker state", self.view.standing_state)
        if running:
            assert loop is not None
            _tolerate("telling the host loop to end", loop.end, signum)
        lost = _tolerate("reading the device's last word", self.view.device_lost)
        if standing is not None and lost is not None:
            _tolerate(
                "saying so",
                self.say,
                f"{why}: {lost}; the host last had the patient standing ({standing}): the "
                "host's sit-down cannot reach the device; its own fallback holds, then sits "
                "him down: check the patient",
            )
        elif standing is not None:
            _tolerate(
                "saying so",
                self.say,
                f"{why}: the patient is standing ({standing}): sitting him down before the "
                "console exits",
            )
        _tolerate("recording the end", self.console_event, f"{why}: ending the session")
        how = "no host loop was running"
        if running:
            assert loop is not None
            if loop.wait_ended(self.sit_down_bound_s()):
                how = self._how_it_ended()
            else:
                _tolerate("killing the host loop", loop.kill)
                how = (
                    "the host loop did not end in time and was killed: the device's own "
                    "fallback takes the patient"
                )
        elif loop is not None:
            how = self._how_it_ended()
        _tolerate("stopping the device", self._close_device)
        summary = f"{why}: {how}"
        _tolerate("telling the page", self.publish, {"type": "session_end", "detail": summary})
        _tolerate("flushing the record", self.recorder.flush)
        _tolerate("closing the record", self.recorder.close, {"ended": how, "reason": why})
        self._ended = summary
        return summary

    def _how_it_ended(self) -> str:
        lost = self.view.device_lost()
        if lost is not None:
            # Whatever the host did, the device did not confirm it: no
            # "seated", no "disarmed" (issue 29, item 3).
            return f"{lost}: check the patient (the device confirmed no sit-down and no disarm)"
        done = self.view.loop_done
        if done is None:
            return "the host loop ended without saying how"
        first = "sat the patient down first; " if done.get("sat_down") else ""
        return first + str(done.get("ended"))

    @property
    def session_over(self) -> bool:
        return self._ended is not None

    def sit_down_bound_s(self) -> float:
        try:
            program = load_model(WalkingProgram, self.config.program)
        except ConfigError:
            return 30.0
        p = program
        return p.sit_down.ramp_s + p.limits.max_swing_s + p.limits.min_sit_down_s + 10.0

    def _close_device(self) -> None:
        if self.device is not None:
            self.device.stop()

    def close(self) -> None:
        """However the console ends, the session ends safely (end_session)."""
        self.end_session("console closing")
        if self.shipper is not None:
            _tolerate("stopping the shipper", self.shipper.close)
        _tolerate("closing the patient documents' store", self.documents.close)

    # ---------------------------------------------------------- stream
    def publish(self, msg: Message) -> None:
        for sub in list(self.subscribers):
            try:
                sub.loop.call_soon_threadsafe(_offer, sub, msg)
            except RuntimeError:
                self.subscribers.remove(sub)  # its event loop is gone

    def snapshot(self) -> dict[str, Any]:
        with self.view.lock:
            return {
                "link": self.config.link,
                "link_words": self._link_words(),
                "loop_running": self.loop is not None and not self.loop.ended.is_set(),
                "stop_input": self.device is not None,
                "last_stop": None if self.last_stop is None else self.last_stop.page(),
                "session_over": self._ended,
                "patient_file": self.config.patient.name,
                "device_kind": "rehastim2" if self.hardware.rehastim2 is not None else "fes",
                "started_wall_s": self.started_wall_s,
                "standing_since_wall_s": self.standing_since_wall_s,
                **self.view.page_view(),
                "calibration": dict(self.calibrations.status),
                "hardware": {
                    "max_ma": self.hardware.ranges.current.max_ma,
                    "frequency_hz": [
                        self.hardware.ranges.frequency.min_hz,
                        self.hardware.ranges.frequency.max_hz,
                    ],
                    "pulse_width_us": [
                        self.hardware.ranges.pulse_width.min_us,
                        self.hardware.ranges.pulse_width.max_us,
                    ],
                },
                "recorded": self.recorder.written,
                "session_id": self.recorder.session_id,
                **self.store_status(),
            }

    def store_status(self) -> dict[str, Any]:
        """Where the record goes and what has not reached it yet (the
        page's store pill); never waits for the network."""
        if self.shipper is None:
            return {"store": str(self.config.db), "unshipped": 0, "store_reachable": None}
        shipping = self.shipper.state()
        return {
            "store": self.shipper.target.shown,
            "unshipped": shipping.unshipped,
            "store_reachable": shipping.reachable,
            "store_error": shipping.last_error,
        }

    # ------------------------------------- the active patient's files
    def take_newest_prescription(self) -> None:
        """With a clinic's store, before a loop starts: this laptop's working
        copies (the profile and its calibration, which the host loop reads)
        become the store's newest versions, since another laptop may have
        changed the prescription after this one last saved. Checked against
        this stimulator first: a newest version it cannot use stops the start
        (ConfigError), as a bad file would; an older copy is never used in
        its place. An unreachable store: this laptop's copy, said in one line
        (the patient never waits for the network)."""
        path = self.config.patient
        for kind in ("profile", "calibration"):
            try:
                latest = self.documents.newer_than_file(path, kind)
            except StoreError as exc:
                self.console_event(f"standing on this laptop's copy of {path.name}: {exc}")
                return
            if latest is None:
                continue
            where = f"version {latest.version}, saved by {latest.author} on {latest.laptop_id}"
            if kind == "profile":
                checked, why = self.profiles.check_profile(path.name, latest.body)
                if checked is None:
                    raise ConfigError(
                        path.name, [f"the store's newest profile ({where}) is refused: {why}"]
                    )
                write_atomic(path, yaml.safe_dump(latest.body, sort_keys=False))
            else:
                try:
                    PatientCalibration.model_validate(latest.body)
                except ValidationError as exc:
                    problems = "; ".join(
                        f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()
                    )
                    raise ConfigError(
                        calibration_path(path).name,
                        [f"the store's newest calibration ({where}) is refused: {problems}"],
                    ) from None
                write_calibration(path, latest.body)
            self.console_event(f"{kind} of {latest.patient} taken from the store ({where})")

    def start_calibration(self, routine: str, channel: int) -> str | None:
        """A calibration job on the active profile's channel (None: started)."""
        return self.calibrations.start(routine, channel, self.config.patient, self.patient_id)

    def save_profile(self, path: Path, body: dict[str, Any], based_on: int) -> Version:
        """The profile (already checked) as the version after ``based_on`` in
        the store, then on file (documents.EditConflict: nothing saved)."""
        version = self.documents.save(path, "profile", body, based_on)
        saved, why = self.profiles.save_profile(path.name, body)
        if saved is None:  # checked before the store took it: not expected
            raise ConfigError(path.name, [why])
        return version

    def progress_data(self) -> dict[str, Any]:
        """The active patient's progress tests, weekly means and trends, and
        every recorded session of the patient: the clinic's store's (every
        laptop's), or this laptop's journal without one. StoreError (one
        line) when the store cannot be read."""
        try:
            return self._progress_data()
        except SQLAlchemyError as exc:
            raise StoreError(f"store {self.documents.url.shown}: {one_line(exc)}") from None

    def _progress_data(self) -> dict[str, Any]:
        stored = self.documents.progress()
        data = progress_data(self.config.patient, stored)
        if stored is not None:
            walks = reading.list_sessions(stored.engine, data["patient_id"])
            where = self.documents.url.shown
        elif self.config.db.exists():
            journal = sqlite_engine(self.config.db, readonly=True)
            try:
                walks = reading.list_sessions(journal, data["patient_id"])
            finally:
                journal.dispose()
            where = str(self.config.db)
        else:
            walks, where = [], str(self.config.db)
        return {**data, "sessions": walks, "sessions_from": where}

    def progress_csv(self) -> tuple[str, str]:
        try:
            return progress_csv(self.config.patient, self.documents.progress())
        except SQLAlchemyError as exc:
            raise StoreError(f"store {self.documents.url.shown}: {one_line(exc)}") from None


def _offer(sub: Subscriber, msg: Message) -> None:
    try:
        sub.queue.put_nowait(msg)
    except asyncio.QueueFull:
        sub.dropped += 1  # a slow tab loses samples, never stalls anyone
