"""Checks for data descriptions (scenario tables, signal terms, profile parameters): every
unknown key, missing key, wrong unit and non-number is a ValueError naming where it is.

Keys carry their unit as a suffix (``duration_s``); a key whose stem matches an expected key
but whose unit differs (``duration_ms``) is reported as a wrong unit.

It lives in the published ``autopilot.mavlink`` package because the scenario-file loader and the
signals there use it, and a ground station loads nothing of ours outside that package.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

UNITS = {"s", "ms", "us", "hz", "khz", "m", "km", "ft", "mps", "mps2", "rad", "deg", "radps",
         "degps", "radps2", "kg", "g", "n", "nm", "kgm2", "ps", "ps2", "pm"}


def _unit_of(key: str) -> tuple[str, str] | None:
    stem, _, unit = key.rpartition("_")
    return (stem, unit) if stem and unit in UNITS else None


def check_keys(table: Any, where: str, required: Iterable[str], optional: Iterable[str] = ()
               ) -> None:
    """``table`` must be a dict holding every ``required`` key and only these and ``optional``."""
    required, allowed = set(required), set(required) | set(optional)
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table, got {table!r}")
    for key in table:
        if key in allowed:
            continue
        got = _unit_of(key)
        if got:
            for exp in sorted(allowed):
                want = _unit_of(exp)
                if want and want[0] == got[0]:
                    raise ValueError(f"{where}.{key}: wrong unit {got[1]!r}; expected key "
                                     f"{exp!r} (unit {want[1]!r})")
        raise ValueError(f"{where}.{key}: unknown key; expected one of {sorted(allowed)}")
    missing = sorted(required - set(table))
    if missing:
        raise ValueError(f"{where}: missing key(s) {missing}")


def number(value: Any, where: str, positive: bool = False) -> float:
    """A finite number (bool and strings refused), optionally > 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{where}: expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{where}: expected a positive number, got {value!r}")
    return float(value)
