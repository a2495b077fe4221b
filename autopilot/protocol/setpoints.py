"""Offboard setpoints at the MAVLink boundary: SET_POSITION_TARGET_LOCAL_NED, SET_ATTITUDE_TARGET
and HELI_REFERENCE checked and converted into the guidance's setpoint types
(``guidance.modes.PositionSetpoint`` / ``AttitudeSetpoint``, a ``reference_stream`` sample).

Pure functions of the message fields, the time of receipt and what the vehicle can fly (``has
position``, the model's name for the reason): no clock, no socket. Here in ``protocol/``
because what is checked is MAVLink's (type_mask ignore bits, coordinate frames, a w,x,y,z
quaternion, thrust 0..1); the modes only ever see validated setpoints. A refusal raises
``SetpointRefused`` with the reason (the vehicle answers DENIED without a STATUSTEXT, the node
rate-limits one: setpoints stream at tens of Hz).

Rules: a component whose ignore bit is set is not read (NaN in the setpoint); one that is read
must be finite; at least a position or a velocity; positions within ``mission.MAX_RANGE_M`` of
the origin and velocities within ``conventions.SPEED_MAX_MPS`` (the mission plan's limits); no
horizontal component for a model without horizontal position. Accelerations are not used
(the shaper makes its own). Attitude targets: only for models that track attitude references
(no horizontal position), attitude not ignored, a unit quaternion (within
``QUAT_NORM_TOL``), thrust in [0, 1] when given.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.guidance.mission import MAX_RANGE_M
from autopilot.guidance.modes import AttitudeSetpoint, PositionSetpoint
from autopilot.guidance.reference_stream import sample_from_fields
from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.conventions import SPEED_MAX_MPS
from autopilot.mavlink.frames import euler_from_quat_wxyz

POSITION_FRAMES = (d.MAV_FRAME_LOCAL_NED, d.MAV_FRAME_LOCAL_OFFSET_NED)
_POS_IGNORE = (d.POSITION_TARGET_TYPEMASK_X_IGNORE, d.POSITION_TARGET_TYPEMASK_Y_IGNORE,
               d.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_VEL_IGNORE = (d.POSITION_TARGET_TYPEMASK_VX_IGNORE, d.POSITION_TARGET_TYPEMASK_VY_IGNORE,
               d.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
QUAT_NORM_TOL = 0.05  # |q| within this of 1 counts as a unit quaternion (float32 on the wire)


class SetpointRefused(ValueError):
    """A setpoint that cannot be flown; the message is the reason, for the ground."""


def frame_problem(coordinate_frame: int) -> str | None:
    """Why a SET_POSITION_TARGET_LOCAL_NED in ``coordinate_frame`` is refused, or None."""
    if coordinate_frame in POSITION_FRAMES:
        return None
    return f"setpoint refused: frame {coordinate_frame} unsupported (use MAV_FRAME_LOCAL_NED)"


def _limits_problem(what: str, pos, vel) -> str | None:
    if np.nanmax(np.abs(pos), initial=0.0) > MAX_RANGE_M or \
            np.nanmax(np.abs(vel), initial=0.0) > SPEED_MAX_MPS:
        return (f"{what} refused: position beyond {MAX_RANGE_M:g} m or velocity beyond "
                f"{SPEED_MAX_MPS:g} m/s")
    return None


def position_setpoint(t_s: float, type_mask: int, pos_ned_m, vel_ned_mps, yaw_rad: float,
                      yaw_rate_radps: float, has_position: bool,
                      model_name: str) -> PositionSetpoint:
    """The ``PositionSetpoint`` of a SET_POSITION_TARGET_LOCAL_NED received at ``t_s`` [s]
    (positions [m] and velocities [m/s] in the local NED frame, yaw [rad], yaw rate [rad/s]);
    raises ``SetpointRefused`` (see the module docstring)."""
    m = int(type_mask)
    pos = np.asarray(pos_ned_m, dtype=float).reshape(3).copy()
    vel = np.asarray(vel_ned_mps, dtype=float).reshape(3).copy()
    for what, values, bits in (("position", pos, _POS_IGNORE), ("velocity", vel, _VEL_IGNORE)):
        for i, bit in enumerate(bits):
            if m & bit:
                values[i] = math.nan
            elif not math.isfinite(values[i]):
                raise SetpointRefused(f"setpoint refused: {what} component {i} not finite")
    if np.all(np.isnan(pos)) and np.all(np.isnan(vel)):
        raise SetpointRefused("setpoint refused: neither position nor velocity given")
    problem = _limits_problem("setpoint", pos, vel)
    if problem:
        raise SetpointRefused(problem)
    if not has_position and not (np.all(np.isnan(pos[:2])) and np.all(np.isnan(vel[:2]))):
        raise SetpointRefused(f"setpoint refused: the {model_name} model has no horizontal "
                              f"position")
    yaw = (None if m & d.POSITION_TARGET_TYPEMASK_YAW_IGNORE or not math.isfinite(yaw_rad)
           else float(yaw_rad))
    yaw_rate = (None if m & d.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
                or not math.isfinite(yaw_rate_radps) else float(yaw_rate_radps))
    return PositionSetpoint(float(t_s), pos, vel, yaw, yaw_rate)


def attitude_setpoint(t_s: float, type_mask: int, q_wxyz, thrust: float, has_position: bool,
                      controller_name: str, model_name: str) -> AttitudeSetpoint:
    """The ``AttitudeSetpoint`` of a SET_ATTITUDE_TARGET received at ``t_s`` [s]: ZYX Euler
    angles of the quaternion (w, x, y, z), thrust 0..1 (None when ignored or unset); raises
    ``SetpointRefused``. Body rates are not used (the attitude-reference controllers make
    their own)."""
    if has_position:
        raise SetpointRefused(f"attitude setpoint refused: the {controller_name} controller "
                              f"of {model_name} tracks positions")
    m = int(type_mask)
    if m & d.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        raise SetpointRefused("attitude setpoint refused: attitude ignored (rates-only "
                              "unsupported)")
    q = np.asarray(q_wxyz, dtype=float).reshape(4)
    norm = float(np.linalg.norm(q))
    if not np.all(np.isfinite(q)) or abs(norm - 1.0) > QUAT_NORM_TOL:
        raise SetpointRefused("attitude setpoint refused: quaternion not finite or not unit")
    thr = (None if m & d.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE or not math.isfinite(thrust)
           else float(thrust))
    if thr is not None and not 0.0 <= thr <= 1.0:
        raise SetpointRefused(f"attitude setpoint refused: thrust {thr} not in [0, 1]")
    return AttitudeSetpoint(float(t_s), euler_from_quat_wxyz(q / norm), thr)


def reference_sample(t_us: int, pos_ned_m, vel_ned_mps, acc_ned_mps2, euler_rad,
                     euler_rate_radps, euler_acc_radps2, end: bool, has_position: bool,
                     model_name: str):
    """The ``reference_stream`` sample of a HELI_REFERENCE for control instant ``t_us``
    (``sample_from_fields`` checks finiteness and shapes); raises ``SetpointRefused``."""
    try:
        sample = sample_from_fields(t_us, pos_ned_m, vel_ned_mps, acc_ned_mps2, euler_rad,
                                    euler_rate_radps, euler_acc_radps2, end)
    except ValueError as exc:
        raise SetpointRefused(f"reference refused: {exc}") from None
    pos, vel = list(pos_ned_m), list(vel_ned_mps)
    problem = _limits_problem("reference", pos, vel)
    if problem:
        raise SetpointRefused(problem)
    if not has_position and (pos[0] != 0.0 or pos[1] != 0.0):
        raise SetpointRefused(f"reference refused: the {model_name} model has no horizontal "
                              f"position")
    return sample
