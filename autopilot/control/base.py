"""The controller contract shared by every controller, and the records it exchanges.

Frames at this boundary are MAVLink's: NED inertial frame, FRD body frame, ZYX Euler angles, SI
units. A controller that works in its paper's own convention converts at its own edge, once.

Every record is batch-aware: each field may carry leading batch axes, ``(..., 3)`` and so on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np


@dataclass(frozen=True)
class VehicleState:
    """What a controller is allowed to know about the vehicle (all measured, NED/FRD, SI).

    Attributes
    ----------
    pos_ned_m : (..., 3) position north, east, down [m]
    vel_ned_mps : (..., 3) velocity in the NED frame [m/s]
    euler_rad : (..., 3) roll, pitch, yaw, ZYX order [rad]
    omega_frd_radps : (..., 3) body rates p, q, r about forward, right, down [rad/s]
    flap_rad : (..., 2) main-rotor flapping: a longitudinal (aft tilt positive), b lateral
        (right tilt positive) [rad]
    """

    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    euler_rad: np.ndarray
    omega_frd_radps: np.ndarray
    flap_rad: np.ndarray

    def is_finite(self) -> bool:
        fields = (self.pos_ned_m, self.vel_ned_mps, self.euler_rad, self.omega_frd_radps,
                  self.flap_rad)
        try:  # one helicopter (checked every control tick): plain floats, cheaper than ufuncs
            return all(map(math.isfinite, [v for a in fields for v in a.tolist()]))
        except (AttributeError, TypeError):  # a batch (nested lists), or not arrays
            pass
        try:  # one ufunc call over all channels
            return bool(np.isfinite(np.concatenate(fields, axis=-1)).all())
        except ValueError:  # channels of different batch shapes
            return all(bool(np.isfinite(v).all()) for v in fields)


@dataclass(frozen=True)
class Bounds:
    """Time-varying box constraints on named states at one instant.

    ``names`` use the state names of ``VehicleState`` channels (e.g. ``"pos_e_m"``, ``"phi_rad"``,
    ``"flap_a_rad"``); ``lo``/``hi`` and their time derivatives have shape ``(..., len(names))``.
    """

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    lo_rate: np.ndarray
    hi_rate: np.ndarray

    def index(self, name: str) -> int:
        return self.names.index(name)


@dataclass(frozen=True)
class Reference:
    """What the vehicle should do at one instant, with the derivatives the controllers need.

    Attributes
    ----------
    pos_ned_m, vel_ned_mps, acc_ned_mps2 : (..., 3) desired position and its derivatives
    euler_rad, euler_rate_radps, euler_acc_radps2 : (..., 3) desired roll, pitch, yaw and their
        derivatives; an attitude-tracking controller uses all three angles, a position
        controller only the yaw
    bounds : time-varying state constraints to respect, or None
    """

    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    acc_ned_mps2: np.ndarray
    euler_rad: np.ndarray
    euler_rate_radps: np.ndarray
    euler_acc_radps2: np.ndarray
    bounds: Bounds | None = None


@dataclass(frozen=True)
class ActuatorCmd:
    """Actuator command in the model's input layout (names carry units), shape ``(..., m)``."""

    u: np.ndarray
    names: tuple[str, ...]


@dataclass(frozen=True)
class Diag:
    """A controller's internals at one instant, for telemetry and plots.

    ``values`` maps a name with its unit (``"rho_z_m"``, ``"dhat1_ned_mps2"``) to an array.
    """

    values: dict[str, np.ndarray] = field(default_factory=dict)

    @staticmethod
    def lazy(make: Callable[[], dict[str, np.ndarray]]) -> "Diag":
        """A Diag whose ``values`` are made by ``make()`` when first read: a controller's
        update runs every control tick, its internals are read at telemetry rates."""
        return _LazyDiag(make)


class _LazyDiag(Diag):
    def __init__(self, make):
        object.__setattr__(self, "_make", make)

    @property
    def values(self) -> dict[str, np.ndarray]:
        if self._make is not None:
            object.__setattr__(self, "_values", self._make())
            object.__setattr__(self, "_make", None)
        return self._values


class Controller(Protocol):
    """The one contract of every controller: it owns its adaptive state and reads no clock.

    ``reset`` starts a run; the first ``update`` after it integrates nothing. ``update`` takes
    the time from its caller (the plant's clock in the SITL) and returns a command and its
    internals. A non-finite state or reference is refused with ``ValueError``.
    """

    input_names: tuple[str, ...]

    def reset(self, t_s: float, x: VehicleState) -> None: ...

    def update(self, t_s: float, x: VehicleState, ref: Reference) -> tuple[ActuatorCmd, Diag]: ...


def require_finite(what: str, *arrays: Any) -> None:
    """Refuse non-finite inputs with a message that names them."""
    for a in arrays:
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{what}: non-finite value {np.asarray(a)!r}")
