"""The text files of the ground tools: read one, write one atomically, and the float format.

One place for what the plan files (``missions.py``) and the parameter files
(``param_files.py``) share: a load reads UTF-8 (a byte-order mark, as Windows editors write,
dropped) and turns a file that is not text into the loader's own error; a save writes to a
temp file beside the target and replaces it (``os.replace``), keeping the old file's mode, so
a failed or interrupted save leaves the old file as it was; numbers are written as MAVProxy
writes them (``%f``) when that is exact, else as the shortest repr that reads back the same.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from pathlib import Path

__all__ = ["read_text", "write_atomic", "format_float"]


def write_atomic(path, text: str) -> None:
    """Write ``text`` (UTF-8, ``\n`` line ends) to ``path`` through a temp file in its folder and
    ``os.replace``: a reader sees the old file or the new one, never a part."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        # mkstemp makes the file private; keep the mode of the file we replace, else rw-r--r--
        os.chmod(tmp, path.stat().st_mode & 0o777 if path.exists() else 0o644)
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def format_float(v: float) -> str:
    """``%f`` as MAVProxy writes when that is exact, else the shortest exact repr."""
    if math.isnan(v):
        return "nan"
    s = "%f" % v
    return s if float(s) == v else repr(float(v))


def read_text(path, error) -> str:
    """The file's text (UTF-8, a byte-order mark dropped); ``error(reason)`` makes the
    loader's own exception for a file that is not text."""
    try:
        return Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise error(f"not a text file ({e.reason} at byte {e.start})") from None
