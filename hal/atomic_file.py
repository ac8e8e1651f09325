"""Replace a file so that a crash or a power cut leaves either its old
content or the new, never a torn mix: write a temporary file beside it,
fsync, rename over it. Used by every file the host or the virtual device
rewrites in place (the device's NV store, patient calibration and progress,
a patient profile saved from the console)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def write_atomic(path: Path | str, data: bytes | str) -> None:
    """``data`` (text as UTF-8) becomes ``path``'s content atomically; on any
    failure before the rename the old file is untouched and the temporary
    one is removed. The parent folder must exist."""
    target = Path(path)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    # Beside the target: a rename is only atomic within one file system.
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
    try:
        with os.fdopen(fd, "wb") as out:
            out.write(payload)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
