"""The one atomic file writer of the three packages: a crash or a failed write leaves the old
file or the new one, never a torn one.

The content goes to a temporary file beside the target (same folder, so the rename cannot cross
file systems), is flushed and fsynced, and is renamed over the target (``os.replace``); the new
file keeps the mode of the one it replaces (``mkstemp`` would make it private). ``durable``
also fsyncs the folder, so the rename itself survives a power failure (where the system allows
it). Used by the parameter store, the dialect cache, the simulator's run files, campaign chunks
and figures (``sitl_plant/files.py``), and the ground tools' plan and parameter files; it lives
in the published ``autopilot.mavlink`` because the ground tools load nothing else of ours.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable, Union

Content = Union[bytes, str, Callable[[BinaryIO], object]]


def write_atomic(path: str | Path, content: Content, *, durable: bool = False) -> Path:
    """Replace ``path`` with ``content``: bytes, text (UTF-8, line ends as given) or a function
    that writes to the binary file it is given (``np.savez``, ``fig.savefig``...)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, path.stat().st_mode & 0o777 if path.exists() else 0o644)
        with os.fdopen(fd, "wb") as f:
            if callable(content):
                content(f)
            else:
                f.write(content.encode("utf-8") if isinstance(content, str) else content)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    if durable:
        with contextlib.suppress(OSError):  # not every system can fsync a folder
            dfd = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
    return path
