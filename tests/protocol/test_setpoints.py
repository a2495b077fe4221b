"""Offboard setpoints checked and converted at the MAVLink boundary
(``autopilot/protocol/setpoints.py``): ignore bits, finiteness, limits, frames, attitude
quaternions and thrust. (Through the vehicle and its modes: tests/guidance/test_guided.py,
test_modes.py, test_reference_stream.py.)"""

import math

import numpy as np
import pytest

from autopilot.mavlink.codec import dialect as d
from autopilot.protocol.setpoints import (SetpointRefused, attitude_setpoint, frame_problem,
                                          position_setpoint, reference_sample)

NAN = math.nan
VEL_ONLY = 1 | 2 | 4 | 64 | 128 | 256 | 1024 | 2048  # MAVSDK's velocity-only type_mask


def test_ignored_components_are_not_read_and_the_rest_must_be_finite():
    # GIVEN a velocity-only mask whose ignored fields carry garbage
    sp = position_setpoint(2.5, VEL_ONLY, [NAN, math.inf, 1e30], [1.0, -2.0, 0.5], NAN, 7.0,
                           True, "six_dof")
    assert np.all(np.isnan(sp.pos_ned_m)) and list(sp.vel_ned_mps) == [1.0, -2.0, 0.5]
    assert sp.t_s == 2.5 and sp.yaw_rad is None and sp.yaw_rate_radps is None
    # WHEN a field that is read is NaN THEN refused, saying which
    with pytest.raises(SetpointRefused, match="velocity component 1 not finite"):
        position_setpoint(0.0, VEL_ONLY, [0, 0, 0], [1.0, NAN, 0.0], NAN, NAN, True, "six_dof")
    with pytest.raises(SetpointRefused, match="neither position nor velocity"):
        position_setpoint(0.0, 0xFFF, [0, 0, 0], [0, 0, 0], NAN, NAN, True, "six_dof")


def test_position_setpoint_limits_and_the_model_without_horizontal_position():
    pos_only = (d.POSITION_TARGET_TYPEMASK_VX_IGNORE | d.POSITION_TARGET_TYPEMASK_VY_IGNORE
                | d.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
    sp = position_setpoint(0.0, pos_only, [10.0, 0.0, -5.0], [0, 0, 0], 0.3, NAN, True,
                           "six_dof")
    assert list(sp.pos_ned_m) == [10.0, 0.0, -5.0] and sp.yaw_rad == 0.3
    with pytest.raises(SetpointRefused, match="beyond"):
        position_setpoint(0.0, pos_only, [1e7, 0.0, -5.0], [0, 0, 0], NAN, NAN, True, "six_dof")
    with pytest.raises(SetpointRefused, match="no horizontal position"):
        position_setpoint(0.0, pos_only, [10.0, 0.0, -5.0], [0, 0, 0], NAN, NAN, False,
                          "flapping_attitude")
    z_only = pos_only | d.POSITION_TARGET_TYPEMASK_X_IGNORE | d.POSITION_TARGET_TYPEMASK_Y_IGNORE
    assert position_setpoint(0.0, z_only, [NAN, NAN, -5.0], [0, 0, 0], NAN, NAN, False,
                             "flapping_attitude").pos_ned_m[2] == -5.0


def test_only_local_ned_frames_are_accepted():
    assert frame_problem(d.MAV_FRAME_LOCAL_NED) is None
    assert frame_problem(d.MAV_FRAME_LOCAL_OFFSET_NED) is None
    assert "unsupported" in frame_problem(d.MAV_FRAME_BODY_FRD)


def test_attitude_setpoint_quaternion_thrust_and_who_may_use_it():
    half = math.sqrt(0.5)
    sp = attitude_setpoint(1.0, 0, [half, 0.0, 0.0, half], 0.6, False, "ppc", "flapping_attitude")
    np.testing.assert_allclose(sp.euler_rad, [0.0, 0.0, math.pi / 2], atol=1e-12)
    assert sp.thrust == 0.6
    ignored = attitude_setpoint(1.0, d.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE, [1, 0, 0, 0],
                                5.0, False, "ppc", "flapping_attitude")
    assert ignored.thrust is None
    for q, thrust, match in (([1, 0, 0, 0.5], 0.5, "not unit"), ([1, 0, 0, 0], 1.5, "thrust")):
        with pytest.raises(SetpointRefused, match=match):
            attitude_setpoint(1.0, 0, q, thrust, False, "ppc", "flapping_attitude")
    with pytest.raises(SetpointRefused, match="tracks positions"):
        attitude_setpoint(1.0, 0, [1, 0, 0, 0], 0.5, True, "safe_sodo", "six_dof")
    with pytest.raises(SetpointRefused, match="rates-only"):
        attitude_setpoint(1.0, d.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE, [1, 0, 0, 0], 0.5,
                          False, "ppc", "flapping_attitude")


def test_reference_sample_refuses_non_finite_and_out_of_range():
    z3 = [0.0, 0.0, 0.0]
    assert reference_sample(4000, [1.0, 2.0, -3.0], z3, z3, z3, z3, z3, False, True,
                            "six_dof").t_us == 4000
    with pytest.raises(SetpointRefused, match="reference refused"):
        reference_sample(4000, [NAN, 0.0, 0.0], z3, z3, z3, z3, z3, False, True, "six_dof")
    with pytest.raises(SetpointRefused, match="beyond"):
        reference_sample(4000, z3, [500.0, 0.0, 0.0], z3, z3, z3, z3, False, True, "six_dof")
    with pytest.raises(SetpointRefused, match="no horizontal position"):
        reference_sample(4000, [1.0, 0.0, 0.0], z3, z3, z3, z3, z3, False, False,
                         "flapping_attitude")
