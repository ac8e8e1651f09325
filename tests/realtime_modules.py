"""The test modules that still depend on the wall clock, each with what real
time it depends on: they get one rerun (``tests/conftest.py``), nothing else
does. A module leaves this list when its tests run in simulated time (issue
27, item 4); a deterministic test that fails is never rerun.

Kept in one place on purpose: this list is the suite's debt to the wall
clock, and it should be read (and shrink) as one."""

from __future__ import annotations

DEVICE_PROCESS = "a virtual device process on a pty, and the host's real ack and heartbeat timeouts"
THREADS = (
    "the device, the link and the host as threads of one process, on the protocol's real timeouts"
)
CONSOLE = "the console, its host loop and device processes, started and stopped on real time"
SIGNALS = "signals sent to real processes at real times, and their sit-down on real time"

REALTIME_MODULES: dict[str, str] = {
    "test_auth_hostile.py": THREADS
    + " (smoke: each class once on a pty, TCP, a virtual CAN bus and SLCAN over a pty, the"
    + " brute force at each line's rate); its cases are sim_time",
    "test_connect_binding.py": THREADS
    + " (smoke: a second host spamming Connect on a virtual CAN bus); its bus case is sim_time",
    "test_console_device_lost.py": CONSOLE + ", the device stopped with SIGSTOP, then Ctrl-C",
    "test_console_loop_log.py": CONSOLE + ", the device stopped with SIGSTOP for 0.6 s",
    "test_pairing_e2e.py": CONSOLE + "; a device process on a pty",
    "test_conformance.py": THREADS
    + ", on every real backend (pty, TCP, CAN, SLCAN); its memory-simtime cases are sim_time",
    "test_console_api.py": CONSOLE,
    "test_store_console.py": CONSOLE
    + "; a PostgreSQL server stopped and started mid-walk, two consoles walking at once against"
    + " one server, a console killed with -9 mid-shipping and started again",
    "test_doc_commands.py": CONSOLE + "; the docs' commands on device emulators, then Ctrl-C",
    "test_console_browser.py": CONSOLE + ", and Chromium",
    "test_console_stop.py": CONSOLE,
    "test_crashes.py": SIGNALS + " (kill -9 of each process)",
    "test_device_plant.py": "the virtual device's own pulse timing against the plant, on real time",
    "test_doc_peer.py": THREADS + " (the peer written from docs/protocol.md)",
    "test_doc_peer_v3.py": DEVICE_PROCESS
    + " (on TCP and SLCAN; the doc peer pairs, then plays a hostile node for about a second)",
    "test_emg_link.py": DEVICE_PROCESS + ", and the EMG stream's pace",
    "test_fault_campaigns.py": THREADS
    + " (smoke: walks through the fault proxy between two ptys, frame faults on a virtual"
    + " CAN bus); its campaigns are sim_time",
    "test_hil_bench.py": DEVICE_PROCESS
    + ", a bench process, and a link cut for seconds (smoke: a capture, the on-time cut, pulsesync,"
    + " LSL); the half-demand output stage and the late fallback are in test_hil_bench_sim.py,"
    + " sim_time",
    "test_host_link.py": THREADS
    + " (smoke: a silent pty, a lossy virtual CAN bus, garbage on a device process's pty, the"
    + " device process killed, the embedded sim backends); its link cases are sim_time",
    "test_host_loop.py": "the host loop ticking at 50 Hz on real time against an in-process device"
    + " (a starved loop ticks less and its controller lags)",
    "test_host_truth.py": DEVICE_PROCESS,
    "test_hostile_peer.py": THREADS
    + " (smoke: a raw peer on a pty to a device process and on a virtual CAN bus, the store"
    + " across a power cut); its cases are sim_time",
    "test_local_e2e.py": DEVICE_PROCESS
    + " (smoke: a local-mode walk, the host killed); the walk's lengths are in"
    + " test_local_sim.py, sim_time",
    "test_lsl.py": "LSL on loopback: stream discovery and clock offsets on real time",
    "test_plant_forces.py": DEVICE_PROCESS + " (its last case: the console's device keeper)",
    "test_program_cli.py": DEVICE_PROCESS + " (a device that does not answer in time)",
    "test_recording.py": SIGNALS + " (the console killed with -9 mid-stance)",
    "test_rehastim2_client.py": "the RehaStim 2 emulator process and ScienceMode2's real timeouts",
    "test_rehastim2_emulator.py": "the RehaStim 2 emulator process driven by pysciencemode",
    "test_shutdown.py": SIGNALS + " (Ctrl-C and SIGTERM, seated and standing)",
    "test_shutdown_pipes.py": SIGNALS + " (a pipe reader killed with the same signal)",
    "test_stance_e2e.py": DEVICE_PROCESS + " (the standing controller on the device's EMG)",
    "test_walker_e2e.py": DEVICE_PROCESS
    + " (smoke: a walk through a pty, the host process killed); its other cases are in"
    + " test_walker_sim.py, sim_time",
}
