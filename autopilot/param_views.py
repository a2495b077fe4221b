"""Typed read views of the parameter table (``autopilot/params.py``), the only way code reads
parameters.

* ``ParamReader`` wraps the values (the node's ``ParamStore``, or a plain mapping in tests and
  in-process runs): ``reader["NAME"]`` is the value, the table's default for a name a plain
  mapping lacks; a name the table does not declare is a ``KeyError``, never a silent default.
* A view is a frozen dataclass deriving from ``TypedView`` whose parameter fields are
  ``param("NAME")``: the field's default *is* the table's default (converted), so a view holds
  no default of its own, and ``param`` refuses at import a name the table does not declare.
  ``View.from_params(values)`` builds it; ``reader.view(View)`` returns it built from the
  current values and rebuilt only after a change (the store's public ``version``; a plain
  mapping, which cannot say, is read afresh each time). Units convert once, here (PX4's
  ``parameters_updated``): ``param("MPC_YAWRAUTO_MAX", math.radians)``.
* Fields that are not ``param`` fields (a shaper's loop gains) are the view class's own,
  documented there; making one a parameter is a table row plus ``param(...)`` in its field.
  The controllers' main gains are parameters this way: their rows are ``params_gains.py``'s,
  their views ``control/gain_params.py``'s, whose defaults are the gains dataclasses' defaults.

Every ``TypedView`` subclass is listed in ``VIEWS`` (``tests/protocol/test_param_views.py``
walks them all against the table).
"""

from __future__ import annotations

from dataclasses import field, fields
from typing import Any, Callable, Mapping

from autopilot.params import TABLE, ParamRejected, ParamStore, check, validate

_BY_NAME = {p.name: p for p in TABLE}
_PARAM = "param"  # the dataclass field metadata key: (parameter name, conversion)

VIEWS: list[type] = []
"""Every view class (``TypedView`` subclasses, in import order)."""


def param(name: str, convert: Callable[[float], Any] | None = None):
    """A view field read from parameter ``name``: default the table's, passed through
    ``convert`` (default ``int`` for an ``"int"`` parameter, else ``float``)."""
    spec = _BY_NAME.get(name)
    if spec is None:
        raise KeyError(f"{name} is not declared in the parameter table (autopilot/params.py)")
    conv = convert or (int if spec.type == "int" else float)
    return field(default=conv(spec.default), metadata={_PARAM: (name, conv)})


class TypedView:
    """Base of the typed views (see the module docstring); subclasses are frozen dataclasses."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        VIEWS.append(cls)

    @classmethod
    def param_fields(cls) -> dict[str, tuple[str, Callable[[float], Any]]]:
        """field name -> (parameter name, conversion), for the ``param`` fields."""
        return {f.name: f.metadata[_PARAM] for f in fields(cls) if _PARAM in f.metadata}

    @classmethod
    def from_params(cls, values: Mapping[str, Any] | None):
        """The view of ``values`` (any mapping; the table's default for a missing name)."""
        reader = values if isinstance(values, ParamReader) else ParamReader(values)
        return cls(**{f: conv(reader[name]) for f, (name, conv) in cls.param_fields().items()})


class ParamReader:
    """Reads parameter values by declared name (see the module docstring)."""

    def __init__(self, values: Mapping[str, Any] | None):
        self._values = values if values is not None else {}
        self._store = values if isinstance(values, ParamStore) else None
        self._views: dict[type, tuple[int, Any]] = {}
        self._problems: dict[str | None, tuple[int, list[str]]] = {}

    def __getitem__(self, name: str) -> float:
        if name not in _BY_NAME:
            raise KeyError(f"{name} is not declared in the parameter table (autopilot/params.py)")
        try:
            return float(self._values[name])
        except KeyError:  # a plain mapping without that name: the table's default
            return float(_BY_NAME[name].default)

    def view(self, cls):
        """``cls.from_params`` of the current values, cached until the store's next change."""
        if self._store is None:
            return cls.from_params(self)
        cached = self._views.get(cls)
        if cached is not None and cached[0] == self._store.version:
            return cached[1]
        version = self._store.version
        built = cls.from_params(self)
        self._views[cls] = (version, built)
        return built

    def problems(self, model_name: str | None = None) -> list[str]:
        """What the table refuses in these values, in words: each value outside its range
        (only a plain mapping can hold one: the store validates on entry) and the cross-field
        rules (``params.check``): of a store, cached until its next change (a disarmed
        vehicle's telemetry asks for them with every snapshot)."""
        if self._store is not None:
            cached = self._problems.get(model_name)
            if cached is None or cached[0] != self._store.version:
                cached = self._problems[model_name] = (self._store.version,
                                                       check(self, model_name))
            return list(cached[1])
        out = []
        for name in self._values:
            if name in _BY_NAME:
                try:
                    validate(_BY_NAME[name], self._values[name])
                except ParamRejected as e:
                    out.append(f"parameter {e}")
            else:
                out.append(f"parameter {name} is not declared in the table")
        return out + check(self, model_name)

    def __contains__(self, name: str) -> bool:
        return name in _BY_NAME
