"""Dependencies point down: stimulator -> control -> hal; sim may use hal;
nothing below stimulator imports it, and only through a backend is sim used."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN = {
    "hal": {"control", "stimulator", "sim"},
    "control": {"stimulator", "sim"},
    "stimulator": {"sim"},
    "sim": {"control", "stimulator"},
}


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_upward_imports(package: str) -> None:
    bad = {
        str(p.relative_to(ROOT)): sorted(imports(p) & FORBIDDEN[package])
        for p in (ROOT / package).rglob("*.py")
        if imports(p) & FORBIDDEN[package]
    }
    assert not bad


# Inside the application layer the subpackages point down too: commands on
# top; the console and the benches run sessions (runtime); a session writes
# its record; calibration and the evaluation stand on the patient's
# prescription alone; the clients on the prescription; the prescription on
# nothing of the layer. The modules at stimulator/'s top (errors, exit_codes,
# safe_output, data_dir, defaults) import no subpackage.
APPLICATION = ("commands", "console", "benches", "runtime", "record", "evaluate", "clients",
               "prescription", "store")  # fmt: skip
SUBPACKAGE_FORBIDDEN = {
    "commands": set(),
    "console": {"commands", "benches"},
    "benches": {"commands", "console", "record", "evaluate"},
    "runtime": {"commands", "console", "benches", "evaluate"},
    "record": {"commands", "console", "benches", "runtime"},
    # fes evaluate stands each patient through the product's loop, its client
    # and the simulated-time driver (evaluation_loop): runtime and clients.
    "evaluate": {"commands", "console", "benches", "record", "store"},
    "clients": {"commands", "console", "benches", "runtime", "record", "evaluate", "store"},
    # The record's engines: they read and write what record defines (the
    # session data, the progress tests), and nothing that runs a session.
    "store": {"commands", "console", "benches", "runtime", "evaluate", "clients"},
    "prescription": set(APPLICATION) - {"prescription"},
}


def subpackages_imported(path: Path) -> set[str]:
    """The stimulator subpackages a module imports, at its top or in a function."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # ``from stimulator import record`` imports the subpackage itself.
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        for name in names:
            parts = name.split(".")
            if parts[0] == "stimulator" and len(parts) > 1 and parts[1] in APPLICATION:
                out.add(parts[1])
    return out


def test_the_application_subpackages_are_the_ones_the_rules_name() -> None:
    on_disk = {p.parent.name for p in (ROOT / "stimulator").glob("*/__init__.py")}
    assert on_disk == set(APPLICATION) == set(SUBPACKAGE_FORBIDDEN)


@pytest.mark.parametrize("subpackage", sorted(SUBPACKAGE_FORBIDDEN))
def test_no_upward_imports_inside_the_application_layer(subpackage: str) -> None:
    bad = {
        str(p.relative_to(ROOT)): sorted(subpackages_imported(p) & SUBPACKAGE_FORBIDDEN[subpackage])
        for p in (ROOT / "stimulator" / subpackage).rglob("*.py")
        if subpackages_imported(p) & SUBPACKAGE_FORBIDDEN[subpackage]
    }
    assert not bad


def test_the_application_layers_shared_modules_import_no_subpackage() -> None:
    """``python -m stimulator`` (``__main__``) starts the command: that one
    import is the point of it."""
    bad = {
        p.name: sorted(subpackages_imported(p))
        for p in (ROOT / "stimulator").glob("*.py")
        if p.name != "__main__.py" and subpackages_imported(p)
    }
    assert not bad
    assert subpackages_imported(ROOT / "stimulator" / "__main__.py") == {"commands"}


def test_the_rules_see_every_form_of_import(tmp_path: Path) -> None:
    """What a client importing the console or a command would look like: the
    rules read it, in a function too."""
    path = tmp_path / "probe.py"
    path.write_text(
        "from stimulator.console import state\n"
        "from stimulator import record\n"
        "def f() -> None:\n"
        "    import stimulator.commands.cli\n"
    )
    assert subpackages_imported(path) == {"console", "record", "commands"}


def module_imports(path: Path) -> set[str]:
    """Full dotted names of what a module imports."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


# The normative device code (sim/device/) is what a firmware team would
# follow: it runs on the device's own hardware models (pack, store, the local
# programme executor), never on the simulation around it (the runner, the
# plants, scenarios, benches).
DEVICE_HARDWARE = {"sim.battery", "sim.nv_store", "sim.program_executor", "sim.errors"}


def test_the_device_package_uses_only_hal_and_the_devices_own_hardware() -> None:
    bad = {}
    for path in (ROOT / "sim" / "device").glob("*.py"):
        outside = {
            name
            for name in module_imports(path)
            if name.startswith("sim")
            and not name.startswith("sim.device")
            and name not in DEVICE_HARDWARE
        }
        if outside:
            bad[path.name] = sorted(outside)
    assert not bad


def test_the_link_verifier_and_device_supervision_are_pure() -> None:
    """No threads, no I/O, no clock of their own: they are stepped."""
    for path in (ROOT / "hal" / "link_verifier.py", ROOT / "control" / "device_supervision.py"):
        names = module_imports(path)
        assert not names & {"threading", "time", "socket", "serial", "subprocess"}, path.name


# What the layers above need of an embedded device model is declared in hal
# (hal.attached_device) and implemented in sim; nothing probes sim's objects
# by attribute name.
PROBED_NAMES = {
    "device",
    "plants",
    "host",
    "transport",
    "heartbeat_summary",
    "channel_reports",
    "device_alive",
    "device_state",
}


def attribute_probes(path: Path) -> list[str]:
    """Calls getattr/hasattr(obj, "<name>") with a name of PROBED_NAMES."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id in ("getattr", "hasattr")
            and len(node.args) >= 2
            and isinstance(node.args[1], ast.Constant)
            and node.args[1].value in PROBED_NAMES
        ):
            found.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.args[1].value}")
    return found


def test_no_attribute_probes_of_device_models() -> None:
    probes = [
        probe
        for package in ("hal", "control", "stimulator")
        for p in sorted((ROOT / package).rglob("*.py"))
        for probe in attribute_probes(p)
    ]
    assert not probes


def test_attached_device_interfaces_live_in_hal_and_sim_implements_them() -> None:
    from hal import attached_device
    from hal.link import LinkSettings
    from sim.backend import SimTransport, open_sim_transport
    from sim.plant_bank import PlantBank

    assert attached_device.EmbeddedDeviceTransport.__module__ == "hal.attached_device"
    assert attached_device.MuscleForces.__module__ == "hal.attached_device"
    assert not imports(ROOT / "hal" / "attached_device.py") & {"sim", "control", "stimulator"}

    transport = open_sim_transport("can", LinkSettings())
    try:
        assert isinstance(transport, SimTransport)
        assert isinstance(transport, attached_device.EmbeddedDeviceTransport)
        assert attached_device.wire_transport(transport) is transport.wire
        assert attached_device.bench_muscles(transport) is None  # no ?plant=1
    finally:
        transport.close()
    bank = PlantBank({})
    assert isinstance(bank, attached_device.MuscleForces)
    assert list(bank.force_channels()) == []
    # A transport that is not an embedded device's wrapper is its own wire.
    assert attached_device.wire_transport(transport.wire) is transport.wire
    assert attached_device.bench_muscles(transport.wire) is None


def test_the_simulated_time_driver_reads_no_wall_clock_and_no_sim() -> None:
    """stimulator/runtime/sim_time.py drives the product's loop for tests and ``fes
    evaluate``: it knows the device only by its interface (the caller builds
    the model), starts no thread and never reads or sleeps on real time."""
    found = module_imports(ROOT / "stimulator" / "runtime" / "sim_time.py")
    assert not {name for name in found if name.split(".")[0] in ("sim", "time", "threading")}
    assert not module_imports(ROOT / "tests" / "sim_world.py") & {"time", "threading"}


# The host link is a facade (hal/host_link.py) over parts with one job each;
# they point down in this order, and none imports the facade, so each can be
# read, built and tested with only what is below it.
LINK_PARTS = (
    "hal.link_timing",
    "hal.link_sender",
    "hal.link_listeners",
    "hal.link_session",
    "hal.link_parts",
    "hal.device_liveness",
    "hal.link_commands",
    "hal.link_handshake",
    "hal.link_heartbeat",
    "hal.link_receiver",
)


def test_the_host_links_parts_point_down_and_never_at_the_facade() -> None:
    bad = {}
    for i, part in enumerate(LINK_PARTS):
        path = ROOT / (part.replace(".", "/") + ".py")
        above = (set(LINK_PARTS[i:]) | {"hal.host_link"}) & module_imports(path)
        if above:
            bad[part] = sorted(above)
    assert not bad
    # The facade wires every part.
    assert set(LINK_PARTS) <= module_imports(ROOT / "hal" / "host_link.py")
