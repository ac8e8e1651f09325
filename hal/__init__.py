"""Hardware abstraction layer: link transports, framing, integrity, the message
catalog shared by host and device, and the host-side command session.

Nothing here imports ``control``, ``stimulator`` or ``sim``."""
