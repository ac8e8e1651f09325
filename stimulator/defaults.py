"""The shipped configuration files a command uses when none is named. Kept
apart from the commands so ``fes --help`` can show them without loading a
session's modules (numpy, scipy, the link backends)."""

from __future__ import annotations

from hal.configs import CONFIGS_DIR

DEFAULT_HARDWARE = CONFIGS_DIR / "hardware" / "mizrahi-6ch.yaml"
DEFAULT_PATIENT = CONFIGS_DIR / "patients" / "demo-patient.yaml"
DEFAULT_PROGRAM = CONFIGS_DIR / "programs" / "standard-walk.yaml"
DEFAULT_SCRIPT = CONFIGS_DIR / "walker" / "walk-then-stand.yaml"
