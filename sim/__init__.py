"""Stand-ins for the physical world: the virtual stimulator (a firmware emulator
speaking the real protocol), and later the muscle plant, EMG and walker.

Host code reaches this package only through the ``sim:`` link backend."""
