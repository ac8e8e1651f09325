"""``python -m stimulator ...`` is the ``fes`` command."""

from hal.process_exit import exit_with
from stimulator.commands.entry import main

if __name__ == "__main__":  # a tool that imports every module must not run it
    exit_with(main())
