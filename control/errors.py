"""The root of what ``control`` raises, with its tree (``except ControlError``
catches all of them; the ``ValueError`` base stays for callers that catch
that)::

    ControlError
    +-- CalibrationError (ValueError)  a calibration that cannot be fitted or
    |                                  trusted (control.calibration)
    +-- FitError (ValueError)          a PTP-force fit that failed (control.ptp_force)
    +-- IpcError (ValueError)          a malformed loop IPC message (control.ipc_commands)
    +-- CallDropped                    a queued command cleared before it was sent
                                       (control.pipeline)

A refusal of a limit is ``hal.errors.Refused``; what the link raises stays
``hal.errors.LinkError`` (the loop catches those by their own names).
"""

from __future__ import annotations


class ControlError(Exception):
    """The root of everything ``control`` raises."""
