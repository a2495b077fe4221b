"""The plant: true state and time of one helicopter (or a batch), stepped under held inputs.

No I/O. Time is integer microseconds; the plant step must divide every requested step exactly
(gym-pybullet-drones' rule), so a control period is always a whole number of RK4 substeps.
Actuator limits are applied here, never by a controller.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from autopilot.control.base import VehicleState

from .disturbances import Constant, Profile
from .integrate import compile_stepper, substep_times_s
from .models.model import ActuatorLimits, Model


class Plant:
    """State ``x`` of shape ``(n,)`` or ``(B, n)`` and time ``t_us`` of a model.

    Parameters
    ----------
    model : the model
    kernel_params : the model's kernel tuple (true parameters and uncertainty)
    x0 : initial state ``(n,)`` or ``(B, n)``
    u0 : initial actuator positions ``(m,)`` or ``(B, m)`` (e.g. the hover trim)
    limits : actuator limits (magnitude and slew)
    plant_dt_us : RK4 substep [us]
    disturbance : profile over the model's disturbance channels (zero if None)
    t0_us : initial time [us]

    ``stepper`` is the model's compiled RK4 stepper (``one`` helicopter, ``batch``), for a
    compiled loop that steps the plant itself (``closed_loop``).
    """

    def __init__(self, model: Model, kernel_params: Any, x0: np.ndarray, u0: np.ndarray,
                 limits: ActuatorLimits, plant_dt_us: int, disturbance: Profile | None = None,
                 t0_us: int = 0):
        if int(plant_dt_us) != plant_dt_us or plant_dt_us <= 0:
            raise ValueError(f"plant_dt_us must be a positive integer, got {plant_dt_us!r}")
        self.model = model
        self.kernel_params = kernel_params
        self.limits = limits
        self.plant_dt_us = int(plant_dt_us)
        self.disturbance = disturbance or Constant(np.zeros(model.n_dist))
        if self.disturbance.dim != model.n_dist:
            raise ValueError(f"{model.name}: disturbance has {self.disturbance.dim} channels, "
                             f"the model {model.n_dist}")
        if len(limits.lo) != model.n_input:
            raise ValueError(f"{model.name}: actuator limits for {len(limits.lo)} inputs, the "
                             f"model has {model.n_input}")
        self.stepper = compile_stepper(model.rates)
        self.reset(x0, u0, t0_us)

    def reset(self, x0: np.ndarray, u0: np.ndarray, t0_us: int = 0) -> None:
        x0 = np.array(x0, dtype=float)
        if x0.ndim not in (1, 2) or x0.shape[-1] != self.model.n_state:
            raise ValueError(f"{self.model.name}: x0 must be (n,) or (B, n) with n = "
                             f"{self.model.n_state}, got {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ValueError(f"{self.model.name}: non-finite initial state {x0}")
        u0 = np.broadcast_to(np.asarray(u0, dtype=float), x0.shape[:-1] + (self.model.n_input,))
        self.x = x0
        self.u_applied = np.clip(u0, self.limits.lo, self.limits.hi).copy()
        self.t_us = int(t0_us)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.x.shape[:-1]

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6

    def vehicle_state(self) -> VehicleState:
        """The true state in NED/FRD, as a controller would measure it."""
        return VehicleState(**self.model.to_vehicle_ned(self.x))

    last_disturbance: np.ndarray | None = None
    """The true disturbance at the start of the last step, ``(nd,)``."""

    def disturbance_now(self) -> np.ndarray:
        """The disturbance at the current time, ``(nd,)``."""
        return self.disturbance.sample(np.array([self.t_s]))[0]

    def step(self, u_cmd: np.ndarray, duration_us: int) -> None:
        """Advance ``duration_us`` with ``u_cmd`` held, through the actuator limits.

        Raises ValueError for a non-finite command or a duration that is not a whole number of
        plant steps; the state is then unchanged.
        """
        if duration_us <= 0 or duration_us % self.plant_dt_us:
            raise ValueError(f"step of {duration_us} us is not a positive multiple of the plant "
                             f"step {self.plant_dt_us} us")
        u_cmd = np.asarray(u_cmd, dtype=float)
        if u_cmd.shape != self.u_applied.shape:
            raise ValueError(f"{self.model.name}: command shape {u_cmd.shape}, expected "
                             f"{self.u_applied.shape}")
        finite = (all(map(math.isfinite, u_cmd)) if u_cmd.ndim == 1  # cheapest for one
                  else bool(np.isfinite(u_cmd).all()))
        if not finite:
            raise ValueError(f"{self.model.name}: non-finite actuator command {u_cmd}")
        n_sub = duration_us // self.plant_dt_us
        h_s = self.plant_dt_us * 1e-6
        d = self.disturbance.sample(substep_times_s(self.t_s, h_s, n_sub))
        self.last_disturbance = d[0]
        lim = self.limits
        if self.x.ndim == 1:
            self.x, self.u_applied = self.stepper.one(
                self.t_s, self.x, u_cmd, self.u_applied, lim.lo, lim.hi, lim.rate_per_s, d,
                self.kernel_params, h_s, n_sub)
        else:
            d_b = np.ascontiguousarray(np.broadcast_to(d[:, None, :], (d.shape[0],) + self.x.shape[:1] + d.shape[1:]))
            self.x, self.u_applied = self.stepper.batch(
                self.t_s, self.x, np.ascontiguousarray(u_cmd), self.u_applied, lim.lo, lim.hi,
                lim.rate_per_s, d_b, self.kernel_params, h_s, n_sub)
        self.t_us += duration_us
