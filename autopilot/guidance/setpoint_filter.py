"""The reference shaper: turns a target (a position, a velocity, a heading) into a smooth
``Reference`` with the derivatives the controllers need. Pure: the caller gives ``dt_s``.

Why: the papers' controllers differentiate their references (DSC filters, backstepping, the
prescribed-performance funnels); a step in the target must never become a step in the reference.

How (OURS): one third-order chain per channel, integrated with the jerk held over each step,

    v_des = v_ff + k_p (p_target - p)      limited: |v_des_horizontal| <= cruise speed,
                                           v_des_down in [-climb speed, +descent speed]
    a_des = k_v (v_des - v)                limited: |a_des_horizontal| <= acc_hor,
                                           |a_des_down| <= acc_ver
    jerk  = k_a (a_des - a)                limited: |jerk| <= jerk_max (per axis)

so that position, velocity and acceleration of the reference are continuous whatever the target
does (acceleration is the integral of a bounded jerk).

A leash (OURS, the idea of ArduPilot's position controller): given the vehicle's position, the
part of v_des that would carry the reference further ahead of the vehicle horizontally fades
out between ``leash_m`` and ``2 leash_m`` of lead, so a vehicle that cannot keep up (the 2023
cave's tilt bounds leave it ~0.8 m/s^2 while a far target asks for the 2 m/s^2 limit) is never
handed a position error of tens of metres; the papers' position loops have no velocity limit
of their own and would overshoot and oscillate on such an error. A vehicle that keeps up never
meets the leash. The gains are chosen well damped
(k_a = 4 k_v = 8 k_p by default) so the speed limits are met to within a few percent without
clipping the state. An axis whose target position is NaN is velocity-controlled (v_des = v_ff):
that is how OFFBOARD velocity setpoints and the land descent are shaped. Yaw runs the same chain
on the wrapped heading error, unwrapped internally; the reference yaw is wrapped to (-pi, pi].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.control.base import Bounds, Reference
from autopilot.param_views import TypedView, param


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    return math.pi - (math.pi - angle_rad) % (2.0 * math.pi)


@dataclass(frozen=True)
class ShaperLimits(TypedView):
    """Speed/acceleration limits and loop gains of the shaper (SI; gains in 1/s). The limits
    are parameters (defaults and ranges in the table, ``ShaperLimits.from_params(store)``);
    the yaw acceleration, the gains and the leash are the shaper's own (OURS, see above)."""

    cruise_mps: float = param("MPC_XY_CRUISE")        # horizontal speed limit
    climb_mps: float = param("MPC_Z_VEL_MAX_UP")      # upward speed limit
    descent_mps: float = param("MPC_Z_VEL_MAX_DN")    # downward speed limit
    acc_hor_mps2: float = param("MPC_ACC_HOR")
    acc_ver_mps2: float = param("MPC_ACC_VERT")
    jerk_mps3: float = param("MPC_JERK_MAX")
    yaw_rate_radps: float = param("MPC_YAWRAUTO_MAX", math.radians)  # table: deg/s
    yaw_acc_radps2: float = math.radians(90.0)
    k_p_ps: float = 1.0
    k_v_ps: float = 2.0
    k_a_ps: float = 8.0
    k_p_yaw_ps: float = 1.5
    k_v_yaw_ps: float = 3.0
    k_a_yaw_ps: float = 12.0
    leash_m: float = 4.0           # horizontal lead of the reference over the vehicle

    def __post_init__(self):
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"ShaperLimits.{name} must be a positive finite number, "
                                 f"got {value!r}")


@dataclass(frozen=True)
class Target:
    """What a mode asks the shaper for.

    pos_ned_m : (3,) target position [m]; a NaN component makes that axis velocity-controlled
    vel_ned_mps : (3,) feed-forward velocity [m/s] (zero = come to rest at the position)
    yaw_rad : target heading, or None to keep the current reference heading
    yaw_rate_radps : feed-forward yaw rate (used when yaw_rad is None)
    speed_mps : horizontal speed limit for this target (None = the cruise speed)
    climb_mps, descent_mps : vertical speed limits for this target (None = the shaper's)
    """

    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray | None = None
    yaw_rad: float | None = None
    yaw_rate_radps: float = 0.0
    speed_mps: float | None = None
    climb_mps: float | None = None
    descent_mps: float | None = None


def _limit_norm(v: list[float], limit: float) -> list[float]:
    """``v`` scaled (all three axes) so that its horizontal norm is at most ``limit``."""
    n = math.hypot(v[0], v[1])
    return [c * (limit / n) for c in v] if n > limit else v


class SetpointShaper:
    """Third-order reference shaper (see the module docstring).

    ``reset(pos, yaw)`` starts at rest; ``sync(ref)`` takes over a reference from elsewhere
    (continuity when a mode produced a Reference directly); ``step(dt_s, target)`` advances and
    returns the reference. State: position, velocity, acceleration (NED) and yaw, yaw rate, yaw
    acceleration.
    """

    def __init__(self, limits: ShaperLimits | None = None):
        self.limits = limits or ShaperLimits()
        self.reset(np.zeros(3), 0.0)

    def reset(self, pos_ned_m, yaw_rad: float, vel_ned_mps=None) -> None:
        self.pos_ned_m = np.array(pos_ned_m, dtype=float).reshape(3)
        self.vel_ned_mps = (np.zeros(3) if vel_ned_mps is None
                            else np.array(vel_ned_mps, dtype=float).reshape(3))
        self.acc_ned_mps2 = np.zeros(3)
        self.yaw_rad = float(yaw_rad)
        self.yaw_rate_radps = 0.0
        self.yaw_acc_radps2 = 0.0

    def sync(self, ref: Reference) -> None:
        """Continue from ``ref`` (position, velocity, acceleration, heading and its rates)."""
        self.pos_ned_m = np.array(ref.pos_ned_m, dtype=float).reshape(3)
        self.vel_ned_mps = np.array(ref.vel_ned_mps, dtype=float).reshape(3)
        self.acc_ned_mps2 = np.array(ref.acc_ned_mps2, dtype=float).reshape(3)
        self.yaw_rad = float(ref.euler_rad[2])
        self.yaw_rate_radps = float(ref.euler_rate_radps[2])
        self.yaw_acc_radps2 = float(ref.euler_acc_radps2[2])

    def stopping_point_ned_m(self) -> np.ndarray:
        """Where the reference would come to rest braking at the acceleration limits: HOLD's
        target when entered at speed (so the reference does not turn back abruptly)."""
        lim = self.limits
        v = self.vel_ned_mps
        acc = np.array([lim.acc_hor_mps2, lim.acc_hor_mps2, lim.acc_ver_mps2])
        return self.pos_ned_m + v * np.abs(v) / (2.0 * acc)

    def step(self, dt_s: float, target: Target, bounds: Bounds | None = None,
             vehicle_pos_ned_m=None) -> Reference:
        """Advance ``dt_s`` towards ``target``; the returned reference carries ``bounds``.
        With ``vehicle_pos_ned_m`` the leash holds the reference near the vehicle."""
        lim = self.limits
        dt = float(dt_s)
        if dt > 0.0:
            # plain floats per axis: this runs once per control period, where numpy's per-call
            # cost on 3-vectors was most of the shaper's time
            p, v, a = self.pos_ned_m.tolist(), self.vel_ned_mps.tolist(), self.acc_ned_mps2.tolist()
            tgt = np.asarray(target.pos_ned_m, dtype=float).reshape(3).tolist()
            v_ff = ([0.0, 0.0, 0.0] if target.vel_ned_mps is None
                    else np.asarray(target.vel_ned_mps, dtype=float).reshape(3).tolist())
            v_des = [v_ff[i] + lim.k_p_ps * (0.0 if math.isnan(tgt[i]) else tgt[i] - p[i])
                     for i in range(3)]
            speed = lim.cruise_mps if target.speed_mps is None else target.speed_mps
            climb = lim.climb_mps if target.climb_mps is None else target.climb_mps
            descent = lim.descent_mps if target.descent_mps is None else target.descent_mps
            v_des = _limit_norm(v_des, max(speed, 0.0))
            v_des[2] = min(max(v_des[2], -climb), descent)
            if vehicle_pos_ned_m is not None:
                self._leash(v_des, p, np.asarray(vehicle_pos_ned_m, dtype=float).tolist())
            a_des = _limit_norm([lim.k_v_ps * (v_des[i] - v[i]) for i in range(3)],
                                lim.acc_hor_mps2)
            a_des[2] = min(max(a_des[2], -lim.acc_ver_mps2), lim.acc_ver_mps2)
            jmax = lim.jerk_mps3
            jerk = [min(max(lim.k_a_ps * (a_des[i] - a[i]), -jmax), jmax) for i in range(3)]
            # exact integration of the chain under a jerk held over the step
            h2, h3 = dt * dt / 2.0, dt ** 3 / 6.0
            self.pos_ned_m = np.array([p[i] + v[i] * dt + a[i] * h2 + jerk[i] * h3
                                       for i in range(3)])
            self.vel_ned_mps = np.array([v[i] + a[i] * dt + jerk[i] * h2 for i in range(3)])
            self.acc_ned_mps2 = np.array([a[i] + jerk[i] * dt for i in range(3)])

            if target.yaw_rad is None:
                r_des = target.yaw_rate_radps
            else:
                r_des = lim.k_p_yaw_ps * wrap_pi(target.yaw_rad - self.yaw_rad)
            r_des = min(max(r_des, -lim.yaw_rate_radps), lim.yaw_rate_radps)
            ra_des = min(max(lim.k_v_yaw_ps * (r_des - self.yaw_rate_radps),
                             -lim.yaw_acc_radps2), lim.yaw_acc_radps2)
            yjerk = lim.k_a_yaw_ps * (ra_des - self.yaw_acc_radps2)
            self.yaw_rad += (self.yaw_rate_radps * dt + self.yaw_acc_radps2 * dt * dt / 2.0
                             + yjerk * dt ** 3 / 6.0)
            self.yaw_rate_radps += self.yaw_acc_radps2 * dt + yjerk * dt * dt / 2.0
            self.yaw_acc_radps2 += yjerk * dt
            # keep the internal heading near (-pi, pi] without a jump in its derivatives
            self.yaw_rad = wrap_pi(self.yaw_rad)
        return self.reference(bounds)

    def _leash(self, v_des: list[float], pos: list[float], vehicle: list[float]) -> None:
        """Fade out the horizontal part of ``v_des`` (in place) along the lead of the
        reference ``pos`` over the ``vehicle`` beyond the leash."""
        lead_n, lead_e = pos[0] - vehicle[0], pos[1] - vehicle[1]
        dist = math.hypot(lead_n, lead_e)
        leash = self.limits.leash_m
        if not dist > leash or not (math.isfinite(lead_n) and math.isfinite(lead_e)):
            return
        u_n, u_e = lead_n / dist, lead_e / dist
        ahead = v_des[0] * u_n + v_des[1] * u_e
        if ahead <= 0.0:
            return  # already coming back towards the vehicle
        keep = min(max((2.0 * leash - dist) / leash, 0.0), 1.0)
        v_des[0] -= (1.0 - keep) * ahead * u_n
        v_des[1] -= (1.0 - keep) * ahead * u_e

    def reference(self, bounds: Bounds | None = None) -> Reference:
        """The current reference (roll and pitch zero: a position controller makes its own)."""
        return Reference(pos_ned_m=self.pos_ned_m.copy(), vel_ned_mps=self.vel_ned_mps.copy(),
                         acc_ned_mps2=self.acc_ned_mps2.copy(),
                         euler_rad=np.array([0.0, 0.0, self.yaw_rad]),
                         euler_rate_radps=np.array([0.0, 0.0, self.yaw_rate_radps]),
                         euler_acc_radps2=np.array([0.0, 0.0, self.yaw_acc_radps2]),
                         bounds=bounds)
