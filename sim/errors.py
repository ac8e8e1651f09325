"""The root of what ``sim`` raises::

SimError
+-- Nack   the virtual firmware's safety kernel refusing a command; the
           firmware turns it into a CommandAck NACK (sim.kernel)
+-- PairingRefused     a Pair step the device refuses (not in standby, no
|                      button press, a bad check value); answered as a NACK
|                      (sim.device.pairing)
+-- FrameNotAuthentic  a bound frame whose tag did not verify; raised only to
                       be logged by the sessions' guard (sim.device.sessions)
"""

from __future__ import annotations


class SimError(Exception):
    """The root of everything ``sim`` raises."""
