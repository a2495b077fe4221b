"""What every helicopter model provides, and the numpy evaluation of its derivative.

A model is data plus one component-first ``rates(t_s, x, u, d, p)`` function: ``x[i]`` is a
scalar (one helicopter, inside the compiled kernel of ``sitl_plant.integrate``) or an array over
a batch (numpy). ``xdot`` here is the public numpy view on ``(..., n)`` arrays.
"""

from __future__ import annotations

import hashlib
from collections import namedtuple
from dataclasses import dataclass, fields
from enum import IntEnum
from functools import lru_cache
from typing import Any, Callable

import numpy as np


@dataclass(frozen=True)
class ActuatorLimits:
    """Magnitude and slew limits of each input, applied by the plant (never by a controller).

    ``lo``, ``hi`` in the input's unit, ``rate_per_s`` in that unit per second; shape ``(m,)``.
    """

    lo: np.ndarray
    hi: np.ndarray
    rate_per_s: np.ndarray

    def __post_init__(self):
        for name in ("lo", "hi", "rate_per_s"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.ndim != 1 or not np.all(np.isfinite(a)):
                raise ValueError(f"actuator limit {name!r} must be a finite vector, got {a!r}")
            object.__setattr__(self, name, a)
        if not (self.lo.shape == self.hi.shape == self.rate_per_s.shape):
            raise ValueError("actuator limits lo, hi, rate_per_s must have the same length")
        if np.any(self.lo >= self.hi):
            raise ValueError(f"actuator limits need lo < hi, got lo={self.lo}, hi={self.hi}")
        if np.any(self.rate_per_s <= 0.0):
            raise ValueError(f"actuator slew rates must be > 0, got {self.rate_per_s}")

    def replace(self, names: tuple[str, ...], **changes: dict[str, float]) -> "ActuatorLimits":
        """Copy with some inputs' limits changed: ``changes = {"lo": {name: value}, ...}``."""
        arrays = {k: getattr(self, k).copy() for k in ("lo", "hi", "rate_per_s")}
        for key, per_input in changes.items():
            for name, value in per_input.items():
                arrays[key][names.index(name)] = value
        return ActuatorLimits(**arrays)


@lru_cache(maxsize=None)
def _tuple_type(type_name: str, field_names: tuple[str, ...]):
    """The named tuple class, an attribute of this module (named by its fields' hash too), so
    that it pickles by reference: numba's disk cache (``autopilot.control.kernels.jit``) finds
    a kernel compiled for it again in another process only if the class unpickles as itself."""
    name = f"{type_name}_{hashlib.sha256(repr(field_names).encode()).hexdigest()[:12]}"
    cls = namedtuple(type_name, field_names)
    cls.__qualname__, cls.__module__ = name, __name__
    globals()[name] = cls
    return cls


def kernel_tuple(type_name: str, *dataclasses_: Any):
    """Flatten parameter dataclasses into one named tuple of floats, the form the compiled
    kernel reads by attribute (``p.mass_kg``) at no cost."""
    names, values = [], []
    for obj in dataclasses_:
        for f in fields(obj):
            names.append(f.name)
            values.append(float(getattr(obj, f.name)))
    if len(set(names)) != len(names):
        raise ValueError(f"{type_name}: duplicate parameter names in {names}")
    return _tuple_type(type_name, tuple(names))(*values)


@dataclass(frozen=True)
class Model:
    """A helicopter model: layouts, parameters, the derivative and its trim.

    Attributes
    ----------
    state, inputs, disturbances : IntEnum layouts; member names carry units
    params_type : the nominal-parameter dataclass
    uncertainties : name -> factory(scale) of the true plant's unmodelled terms (may be empty)
    rates : component-first derivative, the single source of the model's math
    kernel_params : (params, uncertainty or None) -> named tuple read by ``rates``
    hover_trim : params -> (x, u) at hover
    default_limits : params -> ActuatorLimits
    to_vehicle_ned : x (..., n) -> dict of the ``VehicleState`` fields (NED/FRD)
    """

    name: str
    state: type[IntEnum]
    inputs: type[IntEnum]
    disturbances: type[IntEnum]
    params_type: type
    uncertainties: dict[str, Callable[..., Any]]
    rates: Callable[..., tuple]
    kernel_params: Callable[..., Any]
    hover_trim: Callable[..., tuple[np.ndarray, np.ndarray]]
    default_limits: Callable[[Any], ActuatorLimits]
    to_vehicle_ned: Callable[[np.ndarray], dict[str, np.ndarray]]

    @property
    def n_state(self) -> int:
        return len(self.state)

    @property
    def n_input(self) -> int:
        return len(self.inputs)

    @property
    def n_dist(self) -> int:
        return len(self.disturbances)

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(m.name.lower() for m in self.state)

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(m.name.lower() for m in self.inputs)

    @property
    def dist_names(self) -> tuple[str, ...]:
        return tuple(m.name.lower() for m in self.disturbances)

    def xdot(self, t_s: float, x: np.ndarray, u: np.ndarray, d: np.ndarray | None,
             kp: Any) -> np.ndarray:
        """State derivative on ``(..., n)`` arrays (numpy; broadcasts x, u, d and array-valued
        kernel parameters). ``d=None`` means no disturbance."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        d = np.zeros(self.n_dist) if d is None else np.asarray(d, dtype=float)
        if x.shape[-1] != self.n_state or u.shape[-1] != self.n_input or d.shape[-1] != self.n_dist:
            raise ValueError(f"{self.name}: expected x (..., {self.n_state}), u (..., "
                             f"{self.n_input}), d (..., {self.n_dist}); got {x.shape}, "
                             f"{u.shape}, {d.shape}")
        batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1], d.shape[:-1])
        xc = np.moveaxis(np.broadcast_to(x, batch + x.shape[-1:]), -1, 0)
        uc = np.moveaxis(np.broadcast_to(u, batch + u.shape[-1:]), -1, 0)
        dc = np.moveaxis(np.broadcast_to(d, batch + d.shape[-1:]), -1, 0)
        out = self.rates(t_s, xc, uc, dc, kp)
        return np.stack(np.broadcast_arrays(*out), axis=-1)
