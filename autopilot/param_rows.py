"""The two record types of the parameter table (``autopilot/params.py``): a parameter row ``P``
and a cross-field ``Rule``. They live apart from the table so that the table's parts (the
controllers' gains, ``autopilot/params_gains.py``) can declare rows without importing the store.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class P:
    """One parameter: see ``params``' module docstring. ``lo``/``hi`` are inclusive, in
    ``unit``."""

    name: str
    default: float
    lo: float
    hi: float
    unit: str
    group: str
    description: str
    type: str = "float"
    index: int = -1
    reboot_required: bool = False


Get = Callable[[str], float]


@dataclass(frozen=True)
class Rule:
    """A cross-field rule: ``problem(get, model)`` is what is wrong, in words (None or "":
    consistent), reading only ``names`` through ``get`` (``model``: the vehicle's model, or
    None when unknown). ``on_set``: refused when set (see ``params``' module docstring)."""

    names: tuple[str, ...]
    problem: Callable[[Get, str | None], str | None]
    on_set: bool = False
