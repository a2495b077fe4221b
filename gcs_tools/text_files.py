"""The text files of the ground tools: read one, write one atomically, and the float format.

One place for what the plan files (``missions.py``) and the parameter files
(``param_files.py``) share: a load reads UTF-8 (a byte-order mark, as Windows editors write,
dropped) and turns a file that is not text into the loader's own error; a save writes with
the project's one atomic writer (``autopilot.mavlink.files``), so a failed or interrupted save
leaves the old file as it was; numbers are written as MAVProxy
writes them (``%f``) when that is exact, else as the shortest repr that reads back the same.
"""

from __future__ import annotations

import math
from pathlib import Path

from autopilot.mavlink.files import write_atomic

__all__ = ["read_text", "write_atomic", "format_float"]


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
