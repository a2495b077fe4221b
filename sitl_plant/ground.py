"""Ground contact for every model (OURS: neither paper's model has a ground).

Applied by the plant process after each control period, on the state the model integrated;
never inside a model's equations, which stay the papers'. The rule, in NED:

* The ground is the plane ``pos_d_m = ground_d_m`` (default 0: home's altitude; a scenario
  that starts below that plane, ``pos_d_m > 0``, has its ground at its start height).
* **Contact.** When the body reaches the ground (``pos_d_m >= ground_d_m``), its down position
  is clamped to the ground and a downward velocity is zeroed. If it arrived from the air (it had
  been more than ``hop_m`` = 5 cm up, which reported a "liftoff") this is a touchdown; its speed
  (down and horizontal) is reported as an event, a STATUSTEXT-worthy line ("touchdown at 0.42
  m/s").
* **Rest.** In contact, while the rotor cannot lift the vehicle (the model's own vertical
  acceleration, evaluated level at rest with the applied inputs and no disturbance, is not
  upward: thrust below weight), the body is held at rest: velocities and body rates zero, roll
  and pitch zero (levelled), position and yaw those it came to rest with. The rotor's own state
  (flapping) is left to the model. Holding the whole pose each period keeps a resting vehicle
  exactly still, whatever the model's residual moments at zero thrust (the 6-DOF model's main-
  rotor drag torque would otherwise spin it slowly on the ground).
* **Lift-off.** As soon as the thrust exceeds the weight, the hold is released and the model
  flies from the state it integrated.
* **Start.** A scenario that starts on the ground starts at rest (levelled, held); one that
  starts in flight (``Scenario.starts_in_flight``) starts from its initial state as it is,
  airborne, whatever its height: the ground acts from its first step on.

Ground friction is infinite (no sliding while at rest) and there is no bounce: a touchdown is
a perfectly inelastic contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .models.model import Model

HOP_M = 0.05
"""A vehicle is airborne (liftoff reported, a later contact is a touchdown) once it rose this
far above the ground [m]; smaller hops while spooling up are contact, not events."""
_BODY = ("vel_n_mps", "vel_e_mps", "vel_d_mps", "phi_rad", "theta_rad", "p_radps", "q_radps",
         "r_radps")
_HELD = ("pos_n_m", "pos_e_m", "pos_d_m", "psi_rad")


@dataclass(frozen=True)
class GroundEvent:
    """Something the ground did at ``t_us``: ``kind`` "touchdown" (with the speeds at contact,
    m/s) or "liftoff"; ``text`` says it in words for STATUSTEXT and logs."""

    t_us: int
    kind: str
    down_speed_mps: float = 0.0
    horizontal_speed_mps: float = 0.0

    @property
    def text(self) -> str:
        if self.kind == "touchdown":
            return (f"touchdown at {self.down_speed_mps:.2f} m/s "
                    f"(horizontal {self.horizontal_speed_mps:.2f} m/s)")
        return "liftoff"


class GroundContact:
    """The ground of one (unbatched) plant; see the module docstring.

    Parameters
    ----------
    model : the plant's model (state names locate the channels)
    kernel_params : the plant's kernel tuple (to evaluate the model's vertical acceleration)
    ground_d_m : the ground's down coordinate [m]
    """

    def __init__(self, model: Model, kernel_params, ground_d_m: float = 0.0,
                 hop_m: float = HOP_M):
        if not math.isfinite(ground_d_m):
            raise ValueError(f"ground_d_m must be finite, got {ground_d_m!r}")
        self.model = model
        self.kernel_params = kernel_params
        self.ground_d_m = float(ground_d_m)
        self.hop_m = float(hop_m)
        names = model.state_names
        self._i = {n: names.index(n) for n in (*_BODY, *_HELD) if n in names}
        self._zero = [self._i[n] for n in _BODY if n in self._i]
        self._held = [self._i[n] for n in _HELD if n in self._i]
        self._d, self._vd = self._i["pos_d_m"], self._i["vel_d_mps"]
        self._no_dist = np.zeros(model.n_dist)
        self.in_contact = False
        self.at_rest = False
        self.airborne = False  # higher than hop_m above the ground since the last contact
        self._rest_pose: np.ndarray | None = None
        self._rates = None  # the compiled rates, on first use

    @classmethod
    def for_start(cls, model: Model, kernel_params, x0: np.ndarray, ground_d_m: float = 0.0):
        """The ground of a run starting at ``x0``: at ``ground_d_m``, or at the start height
        when the run starts below it."""
        d0 = float(x0[model.state_names.index("pos_d_m")])
        return cls(model, kernel_params, max(ground_d_m, d0))

    def can_lift(self, x: np.ndarray, u_applied: np.ndarray) -> bool:
        """Whether the applied inputs accelerate the levelled, resting body upward."""
        xr = np.array(x, dtype=float)
        xr[self._zero] = 0.0
        if self._rates is None:  # the model's one source of math, compiled as the plant's
            from .integrate import compile_stepper  # stepper runs it (every resting step)
            self._rates = compile_stepper(self.model.rates).rates
        acc_d = self._rates(0.0, xr, np.asarray(u_applied, dtype=float), self._no_dist,
                            self.kernel_params)[self._vd]
        return bool(acc_d < 0.0)

    def apply(self, t_us: int, x: np.ndarray, u_applied: np.ndarray
              ) -> tuple[np.ndarray, GroundEvent | None]:
        """The state after the ground acted on ``x`` (a copy when changed), and the event."""
        d = float(x[self._d])
        if d < self.ground_d_m and not self.at_rest:
            self.in_contact = False
            if not self.airborne and d < self.ground_d_m - self.hop_m:
                self.airborne = True
                return x, GroundEvent(t_us, "liftoff")
            return x, None
        lift = self.can_lift(x, u_applied)
        if self.at_rest and lift:
            self.at_rest = self.in_contact = False  # released: fly from the integrated state
            self._rest_pose = None
            return x, None
        x = np.array(x, dtype=float)
        event = None
        if self.airborne:
            vd = max(0.0, float(x[self._vd]))
            vh = (math.hypot(float(x[self._i["vel_n_mps"]]), float(x[self._i["vel_e_mps"]]))
                  if "vel_n_mps" in self._i else 0.0)
            event = GroundEvent(t_us, "touchdown", vd, vh)
            self.airborne = False
        self.in_contact = True
        x[self._d] = self.ground_d_m
        x[self._vd] = min(0.0, float(x[self._vd]))
        if lift:
            return x, event
        if not self.at_rest:
            x[self._zero] = 0.0
            self._rest_pose = x[self._held].copy()
            self.at_rest = True
        x[self._zero] = 0.0
        x[self._held] = self._rest_pose
        return x, event

    def start(self, x0: np.ndarray, u_applied: np.ndarray, in_flight: bool = False
              ) -> np.ndarray:
        """Settle the initial state: a run starting on the ground (at or below it, with the
        rotor unable to lift) starts at rest, without a touchdown event. A run that starts
        ``in_flight`` (the scenario says so, ``Scenario.starts_in_flight``) is airborne
        whatever its height, and its state is kept as it is (the 2018 paper's starts at the
        ground plane's height, flying, rolled 0.1 rad): contact applies from its first step."""
        if in_flight:
            self.airborne = True
            return x0
        if x0[self._d] < self.ground_d_m:
            self.airborne = x0[self._d] < self.ground_d_m - self.hop_m
            return x0
        self.in_contact = True
        x, _ = self.apply(0, x0, u_applied)
        return x
