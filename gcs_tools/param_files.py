"""Parameter files: load, save and compare ``NAME VALUE`` sets (``heli-gcs param save/load/diff``).

Pure file I/O: no sockets. The client reads and writes the vehicle's parameters; these
functions read and write files of them. Formats:

* MAVProxy/ArduPilot ``NAME VALUE`` (or ``NAME,VALUE``) lines with ``#`` comments (what
  MAVProxy's ``param save`` writes, and what we write);
* QGroundControl's tab-separated ``sysid compid name value type`` rows (read only).

A name is what MAVLink's ``param_id`` (char[16]) carries. Every load returns all of the file or
raises ``ParamFileError`` naming the file, line and field; a save checks every name and value
first and writes atomically (``text_files.write_atomic``), so a file written here loads again
to the same values. Values that are equal as float32 (what PARAM_VALUE carries) are the same
value for ``diff_params``.
"""

from __future__ import annotations

import math
import os
import re
import struct

from gcs_tools.text_files import format_float, read_text, write_atomic

__all__ = ["ParamFileError", "PARAM_NAME_MAX", "load_params", "save_params", "diff_params"]


class ParamFileError(ValueError):
    """A parameter file that cannot be loaded: ``path``, ``line`` (1-based), ``field`` (None for
    the whole line), ``reason``."""

    def __init__(self, path, line: int, field: str | None, reason: str):
        self.path, self.line, self.field, self.reason = os.fspath(path), line, field, reason
        super().__init__(f"{self.path}:{line}: " + (f"field '{field}': " if field else "") + reason)


PARAM_NAME_MAX = 16  # MAVLink param_id is char[16]
_PARAM_NAME = re.compile(r"[A-Za-z0-9_]+")


def load_params(path) -> dict[str, float]:
    """Load a parameter file: MAVProxy/ArduPilot ``NAME VALUE`` or ``NAME,VALUE`` lines (``#``
    starts a comment, ``0x`` hex values accepted), or QGroundControl's tab-separated ``sysid
    compid name value type`` rows. A name given twice is an error."""
    text = read_text(path, lambda r: ParamFileError(path, 1, None, r))
    params: dict[str, float] = {}
    first_line: dict[str, int] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        s = raw.split("#", 1)[0].strip()
        if not s:
            continue
        tokens = s.replace(",", " ").split()
        if len(tokens) == 2:
            name, value = tokens
        elif len(tokens) == 5:  # QGroundControl: sysid compid name value type
            for fld, tok in (("sysid", tokens[0]), ("compid", tokens[1]), ("type", tokens[4])):
                if not re.fullmatch(r"\d+", tok):
                    raise ParamFileError(path, lineno, fld, f"{tok!r} is not an integer")
            name, value = tokens[2], tokens[3]
        else:
            raise ParamFileError(path, lineno, None, f"{len(tokens)} fields; expected NAME VALUE "
                                 "(or QGroundControl's sysid compid name value type)")
        if not _PARAM_NAME.fullmatch(name) or len(name) > PARAM_NAME_MAX:
            raise ParamFileError(path, lineno, "name", f"{name!r} is not a parameter name "
                                 f"(letters, digits, '_', at most {PARAM_NAME_MAX} characters)")
        try:
            number = float(int(value[2:], 16)) if value.lower().startswith("0x") else float(value)
        except ValueError:
            raise ParamFileError(path, lineno, "value", f"{value!r} is not a number") from None
        if not math.isfinite(number):
            raise ParamFileError(path, lineno, "value", f"{value!r} is not a finite number")
        if name in params:
            raise ParamFileError(path, lineno, "name", f"{name} is set again (first on line "
                                 f"{first_line[name]})")
        params[name], first_line[name] = number, lineno
    return params


def save_params(path, params: dict[str, float]) -> None:
    """Write ``NAME VALUE`` lines sorted by name, as MAVProxy's ``param save`` does (name padded
    to 16, ``%f`` values), with the exact repr where ``%f`` would round."""
    lines = []
    for name in sorted(params):
        value = params[name]
        if not _PARAM_NAME.fullmatch(name) or len(name) > PARAM_NAME_MAX:
            raise ValueError(f"{name!r} is not a parameter name (letters, digits, '_', at most "
                             f"{PARAM_NAME_MAX} characters)")
        if not math.isfinite(value):
            raise ValueError(f"{name}: {value!r} is not a finite number")
        lines.append(f"{name:<16} {format_float(float(value))}")
    write_atomic(path, "".join(line + "\n" for line in lines))


def _as_float32(v: float) -> float:
    try:
        return struct.unpack("<f", struct.pack("<f", v))[0]
    except OverflowError:  # beyond float32: compare as it is
        return v


def diff_params(a: dict[str, float], b: dict[str, float]
                ) -> list[tuple[str, float | None, float | None]]:
    """(name, value in a, value in b) for every name whose values differ, sorted by name; a name
    missing on one side has None there. Values equal as float32 (what PARAM_VALUE carries) are
    not differences, so a file and the vehicle it was read from agree."""
    out = []
    for name in sorted(set(a) | set(b)):
        old, new = a.get(name), b.get(name)
        if old is None or new is None or _as_float32(old) != _as_float32(new):
            out.append((name, old, new))
    return out
