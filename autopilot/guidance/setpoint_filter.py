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

import functools
import math
from dataclasses import dataclass, fields

import numpy as np
from numba.extending import register_jitable

from autopilot.control.base import Bounds, Reference
from autopilot.param_views import TypedView, param


@register_jitable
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


# the shaper's state vector: position, velocity, acceleration (NED), heading, yaw rate, yaw
# acceleration; its limits vector: ShaperLimits' fields in declaration order
N_STATE = 12
_YAW, _YAW_RATE, _YAW_ACC = 9, 10, 11
_LIMIT_FIELDS = tuple(f.name for f in fields(ShaperLimits))
(_CRUISE, _CLIMB, _DESCENT, _ACC_HOR, _ACC_VER, _JERK, _YAW_RATE_MAX, _YAW_ACC_MAX, _K_P, _K_V,
 _K_A, _K_P_YAW, _K_V_YAW, _K_A_YAW, _LEASH) = range(len(_LIMIT_FIELDS))
_ZERO3 = np.zeros(3)  # (no feed-forward velocity)
_NO_VEHICLE = np.full(3, math.nan)  # (no leash)


def _step_math(x, dt, tgt, v_ff, speed, climb, descent, yaw_tgt, yaw_rate_ff, vehicle, lim):
    """Advance the state ``x`` (N_STATE,) in place by ``dt`` > 0 towards the target: ``tgt``
    (3,) (NaN: that axis velocity-controlled), feed-forward ``v_ff`` (3,), the speed limits,
    the heading ``yaw_tgt`` (NaN: follow ``yaw_rate_ff``) and, unless its first component is
    NaN, the ``vehicle`` position (3,) for the leash. Scalar code: compiled (numba) as it is,
    and tested equal, bit for bit, to itself run as Python."""
    v_des = np.empty(3)
    for i in range(3):
        v_des[i] = v_ff[i] + lim[_K_P] * (0.0 if math.isnan(tgt[i]) else tgt[i] - x[i])
    _limit_norm(v_des, max(speed, 0.0))
    v_des[2] = min(max(v_des[2], -climb), descent)
    if not math.isnan(vehicle[0]):
        _leash(v_des, x, vehicle, lim[_LEASH])
    a_des = np.empty(3)
    for i in range(3):
        a_des[i] = lim[_K_V] * (v_des[i] - x[3 + i])
    _limit_norm(a_des, lim[_ACC_HOR])
    a_des[2] = min(max(a_des[2], -lim[_ACC_VER]), lim[_ACC_VER])
    jmax = lim[_JERK]
    # exact integration of the chain under a jerk held over the step
    h2, h3 = dt * dt / 2.0, dt * dt * dt / 6.0
    for i in range(3):
        p, v, a = x[i], x[3 + i], x[6 + i]
        jerk = min(max(lim[_K_A] * (a_des[i] - a), -jmax), jmax)
        x[i] = p + v * dt + a * h2 + jerk * h3
        x[3 + i] = v + a * dt + jerk * h2
        x[6 + i] = a + jerk * dt
    yaw, rate, acc = x[_YAW], x[_YAW_RATE], x[_YAW_ACC]
    r_des = yaw_rate_ff if math.isnan(yaw_tgt) else lim[_K_P_YAW] * wrap_pi(yaw_tgt - yaw)
    r_des = min(max(r_des, -lim[_YAW_RATE_MAX]), lim[_YAW_RATE_MAX])
    ra_des = min(max(lim[_K_V_YAW] * (r_des - rate), -lim[_YAW_ACC_MAX]), lim[_YAW_ACC_MAX])
    yjerk = lim[_K_A_YAW] * (ra_des - acc)
    # the internal heading kept near (-pi, pi] without a jump in its derivatives
    x[_YAW] = wrap_pi(yaw + rate * dt + acc * h2 + yjerk * h3)
    x[_YAW_RATE] = rate + acc * dt + yjerk * h2
    x[_YAW_ACC] = acc + yjerk * dt


@register_jitable
def _limit_norm(v, limit):
    """``v`` (3,) scaled in place (all three axes) so that its horizontal norm is at most
    ``limit``."""
    # (not math.hypot: Python's and the C library's differ in the last bit)
    n = math.sqrt(v[0] * v[0] + v[1] * v[1])
    if n > limit:
        for i in range(3):
            v[i] = v[i] * (limit / n)


@register_jitable
def _leash(v_des, pos, vehicle, leash):
    """Fade out the horizontal part of ``v_des`` (in place) along the lead of the reference
    ``pos`` over the ``vehicle`` beyond the leash."""
    lead_n, lead_e = pos[0] - vehicle[0], pos[1] - vehicle[1]
    dist = math.sqrt(lead_n * lead_n + lead_e * lead_e)
    if not dist > leash or not (math.isfinite(lead_n) and math.isfinite(lead_e)):
        return
    u_n, u_e = lead_n / dist, lead_e / dist
    ahead = v_des[0] * u_n + v_des[1] * u_e
    if ahead <= 0.0:
        return  # already coming back towards the vehicle
    keep = min(max((2.0 * leash - dist) / leash, 0.0), 1.0)
    v_des[0] -= (1.0 - keep) * ahead * u_n
    v_des[1] -= (1.0 - keep) * ahead * u_e


@functools.cache
def _compiled_step():
    """``_step_math`` compiled (on first use: numba loads only in a process that shapes)."""
    from autopilot.control.kernels import jit
    return jit(_step_math)


class SetpointShaper:
    """Third-order reference shaper (see the module docstring).

    ``reset(pos, yaw)`` starts at rest; ``sync(ref)`` takes over a reference from elsewhere
    (continuity when a mode produced a Reference directly); ``step(dt_s, target)`` advances and
    returns the reference. State: position, velocity, acceleration (NED) and yaw, yaw rate, yaw
    acceleration (one vector, ``N_STATE``, stepped by ``_step_math``).
    """

    def __init__(self, limits: ShaperLimits | None = None):
        self.limits = limits or ShaperLimits()
        self._x = np.zeros(N_STATE)
        self._step = _compiled_step()

    @property
    def limits(self) -> ShaperLimits:
        return self._limits

    @limits.setter
    def limits(self, limits: ShaperLimits) -> None:
        if limits is not getattr(self, "_limits", None):  # (the vehicle sets it every tick)
            self._limits = limits
            self._lim = np.array([getattr(limits, f) for f in _LIMIT_FIELDS], dtype=float)

    pos_ned_m = property(lambda self: self._x[0:3].copy())
    vel_ned_mps = property(lambda self: self._x[3:6].copy())
    acc_ned_mps2 = property(lambda self: self._x[6:9].copy())
    yaw_rad = property(lambda self: float(self._x[_YAW]))
    yaw_rate_radps = property(lambda self: float(self._x[_YAW_RATE]))
    yaw_acc_radps2 = property(lambda self: float(self._x[_YAW_ACC]))

    def reset(self, pos_ned_m, yaw_rad: float, vel_ned_mps=None) -> None:
        x = np.zeros(N_STATE)
        x[0:3] = np.asarray(pos_ned_m, dtype=float).reshape(3)
        if vel_ned_mps is not None:
            x[3:6] = np.asarray(vel_ned_mps, dtype=float).reshape(3)
        x[_YAW] = float(yaw_rad)
        self._x = x

    def sync(self, ref: Reference) -> None:
        """Continue from ``ref`` (position, velocity, acceleration, heading and its rates)."""
        x = np.empty(N_STATE)
        x[0:3] = np.asarray(ref.pos_ned_m, dtype=float).reshape(3)
        x[3:6] = np.asarray(ref.vel_ned_mps, dtype=float).reshape(3)
        x[6:9] = np.asarray(ref.acc_ned_mps2, dtype=float).reshape(3)
        x[_YAW] = float(ref.euler_rad[2])
        x[_YAW_RATE] = float(ref.euler_rate_radps[2])
        x[_YAW_ACC] = float(ref.euler_acc_radps2[2])
        self._x = x

    def stopping_point_ned_m(self) -> np.ndarray:
        """Where the reference would come to rest braking at the acceleration limits: HOLD's
        target when entered at speed (so the reference does not turn back abruptly)."""
        lim = self.limits
        v = self._x[3:6]
        acc = np.array([lim.acc_hor_mps2, lim.acc_hor_mps2, lim.acc_ver_mps2])
        return self._x[0:3] + v * np.abs(v) / (2.0 * acc)

    def step(self, dt_s: float, target: Target, bounds: Bounds | None = None,
             vehicle_pos_ned_m=None) -> Reference:
        """Advance ``dt_s`` towards ``target``; the returned reference carries ``bounds``.
        With ``vehicle_pos_ned_m`` the leash holds the reference near the vehicle."""
        dt = float(dt_s)
        if dt > 0.0:
            lim = self._limits
            speed = lim.cruise_mps if target.speed_mps is None else target.speed_mps
            climb = lim.climb_mps if target.climb_mps is None else target.climb_mps
            descent = lim.descent_mps if target.descent_mps is None else target.descent_mps
            self._step(self._x, dt, _vec3(target.pos_ned_m),
                       _ZERO3 if target.vel_ned_mps is None else _vec3(target.vel_ned_mps),
                       float(speed), float(climb), float(descent),
                       math.nan if target.yaw_rad is None else float(target.yaw_rad),
                       float(target.yaw_rate_radps),
                       _NO_VEHICLE if vehicle_pos_ned_m is None else _vec3(vehicle_pos_ned_m),
                       self._lim)
        return self.reference(bounds)

    def reference(self, bounds: Bounds | None = None) -> Reference:
        """The current reference (roll and pitch zero: a position controller makes its own):
        six views of one new array."""
        x = self._x
        r = np.zeros(18)
        r[0:9] = x[0:9]
        r[11], r[14], r[17] = x[_YAW], x[_YAW_RATE], x[_YAW_ACC]
        return Reference(pos_ned_m=r[0:3], vel_ned_mps=r[3:6], acc_ned_mps2=r[6:9],
                         euler_rad=r[9:12], euler_rate_radps=r[12:15],
                         euler_acc_radps2=r[15:18], bounds=bounds)


def _vec3(v) -> np.ndarray:
    """``v`` as the contiguous float (3,) array the compiled step takes."""
    return np.ascontiguousarray(v, dtype=float).reshape(3)
