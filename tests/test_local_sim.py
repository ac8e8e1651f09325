"""Local mode end to end in simulated time: tests/test_local_e2e.py's walk
(the virtual stimulator with its muscles, its handle units playing the
short walker script, the demo patient's standard walk uploaded and selected
for local mode, the host gone once the patient stands) on one clock with
the host's link (tests/sim_world.py), with the device's own log as the
witness.

Here the walk's lengths are exact: how much of it the device walked after
it lost the host, which on the wall clock depends on when a loaded machine
got round to killing the monitor and noticing. The processes, the pty and
the SIGKILL stay there as real-time smoke."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from control.channel_plan import device_safety_config
from control.training import load_training_program
from hal.config_loader import load_model
from hal.configs import CONFIGS_DIR
from hal.profile import HardwareProfile
from hal.protocol import Mode
from hal.walker import WalkerScript
from sim.device.context import LogEntry
from sim.plant.giat import GiatMizrahiPlant
from sim.plant_bank import PlantBank
from stimulator.prescription.patient import channel_plans, load_patient
from stimulator.prescription.programs import compile_image
from stimulator.runtime.sim_time import MAX_IDLE_STEP_S, SimTime
from tests.sim_world import START_NS, SimWorld

pytestmark = pytest.mark.sim_time

SCRIPT = CONFIGS_DIR / "walker" / "short-walk.yaml"
PATIENT = CONFIGS_DIR / "patients" / "demo-patient.yaml"
WALK = CONFIGS_DIR / "programs" / "standard-walk.yaml"
HARDWARE = CONFIGS_DIR / "hardware" / "mizrahi-6ch.yaml"
# The e2e test's waits: bounds on the simulated clock, not claims.
STAND_S, WALK_S, SETTLE_S = 20.0, 60.0, 10.0


def transitions(rows: list[dict[str, Any]]) -> list[str]:
    return [str(r["detail"]).split(":")[0] for r in rows if r["event"] == "local_transition"]


def test_the_device_walks_the_patient_on_its_own_after_the_host_is_gone() -> None:
    hardware = load_model(HardwareProfile, HARDWARE)
    plans = channel_plans(load_patient(PATIENT))
    program = load_training_program(WALK)
    # As ``fes device --plant --walker-script short-walk.yaml``.
    plants = PlantBank({c: GiatMizrahiPlant() for c in range(1, hardware.channel_count + 1)})
    # Idle jumps (SimTime): a walk of simulated minutes, mostly between pulses.
    clock = SimTime(START_NS, idle_step_s=MAX_IDLE_STEP_S)
    world = SimWorld(hardware, plants=plants, clock=clock)
    world.device.play_walker_script(load_model(WalkerScript, SCRIPT))

    # The firmware's log as the device process writes it (JSON lines,
    # through the same sink), and what the waits look for, kept as it comes.
    log: list[dict[str, Any]] = []
    seen: set[str] = set()
    last_force_us = [0]

    def sink(e: LogEntry) -> None:
        log.append({"t_us": e.t_us, "event": e.event, **e.detail})
        if e.event == "local_transition":
            seen.add(str(e.detail["detail"]).split(":")[0])
        elif e.event == "plant_force_n":
            last_force_us[0] = e.t_us

    world.device.context.log_sink = sink

    def until(done: Callable[[], bool], timeout_s: float) -> None:
        assert world.clock.run_until(done, timeout_s), "timed out on the simulated clock"

    # As ``fes program upload`` and ``fes program select --local``.
    stim = world.open_client()
    # What ``fes program monitor`` prints its ProgramStatus lines from.
    programme: list[tuple[int, int]] = []
    stim.link.subscribe(
        lambda msg, _t_ns: (
            programme.append((int(msg.signals["mode"]), int(msg.signals["slot"])))
            if msg.name == "ProgramStatus"
            else None
        )
    )
    stim.write_safety_config(device_safety_config(plans, program, hardware))
    image = compile_image(program, plans, hardware)
    assert len(image.to_bytes()) == 124  # "slot 1: standard-walk (walk), 124 bytes"
    stim.upload_program(1, image)
    stim.select_program(1, local=True)
    until(lambda: "STAND_UP -> STANCE" in seen, STAND_S)
    # The host gone, as a monitor killed with SIGKILL: its end of the line
    # closed, no more heartbeats.
    stim.link.transport.close()
    until(lambda: "SIT_DOWN -> STANDBY" in seen, WALK_S)
    seated_at = next(
        r["t_us"] for r in log if r["event"] == "local_transition"
        and str(r["detail"]).startswith("SIT_DOWN -> STANDBY")
    )  # fmt: skip
    # The muscles' record runs on past the sit-down.
    until(lambda: last_force_us[0] > seated_at + 200_000, SETTLE_S)
    # The monitor saw the programme before it went ("mode LOCAL, slot 1").
    assert (Mode.LOCAL, 1) in programme, programme
    names = [r["event"] for r in log]
    steps = [t for t in transitions(log) if t.startswith("STANCE -> SWING_")]
    assert len(steps) == 10, transitions(log)
    assert transitions(log)[0] == "STANDBY -> STAND_UP" and transitions(log)[-1] == (
        "SIT_DOWN -> STANDBY"
    )
    killed_at = next(r["t_us"] for r in log if r["event"] == "host_link_lost")
    stance_at = next(
        r["t_us"] for r in log if r["event"] == "local_transition"
        and str(r["detail"]).startswith("STAND_UP -> STANCE")
    )  # fmt: skip
    assert killed_at > stance_at, "the host died with the patient standing"
    # All ten steps (two transitions each) and the sit-down after the host
    # was lost: the device walked him on its own.
    after = [t for r, t in zip(
        [r for r in log if r["event"] == "local_transition"], transitions(log), strict=True
    ) if r["t_us"] > killed_at]  # fmt: skip
    assert len(after) > 18, after
    assert "local_mode_unaffected" in names
    for bad in ("fallback_hold", "nack", "local_kernel_refused", "brown_out", "estop"):
        assert bad not in names, bad
    # The loop through the simulated patient: the device's pulses drive the
    # muscles, the standing model loads each knee with its share of the body.
    forces = [r for r in log if r["event"] == "plant_force_n"]
    assert forces and all(r["buckled_l"] == 0 and r["buckled_r"] == 0 for r in forces)
    upright = [r for r in forces if stance_at + 500_000 < r["t_us"] < killed_at + 1_000_000]
    assert upright and min(max(r["ch1"], r["ch2"]) for r in upright) > 200, "the knees are held"
