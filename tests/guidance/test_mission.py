"""Mission flight: items to the local NED frame, flyability on top of the plan rules,
sequencing (speed changes included)."""

import math

import numpy as np

from autopilot.guidance import mission as msn
from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.mission_plan import plan_problem
from autopilot.snapshot import GeoOrigin

ORIGIN = GeoOrigin(47.0, 8.0, 500.0)
WAYPOINT, LOITER, LAND = d.MAV_CMD_NAV_WAYPOINT, d.MAV_CMD_NAV_LOITER_TIME, d.MAV_CMD_NAV_LAND
SPEED = d.MAV_CMD_DO_CHANGE_SPEED


def local_wp(seq, n, e, down, hold_s=0.0, radius_m=0.0, cmd=WAYPOINT):
    return msn.MissionItem.at(cmd, d.MAV_FRAME_LOCAL_NED, n, e, seq=seq, param1=hold_s,
                              param2=radius_m, param4=math.nan, z=down)


def speed_item(seq, speed_mps):
    return msn.MissionItem(seq=seq, frame=d.MAV_FRAME_MISSION, command=SPEED, param1=1,
                           param2=speed_mps, param3=-1)


def test_int_fields_convert_to_local_ned():
    # 1e7 deg in a relative-altitude frame: z is above home
    it = msn.MissionItem(frame=d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=WAYPOINT,
                         x=int(47.0001 * 1e7), y=int(8.0 * 1e7), z=12.0)
    ned = msn.local_ned_m(it, ORIGIN, np.array([0.0, 0.0, -1.0]))
    assert abs(ned[0] - 11.13) < 0.05 and abs(ned[1]) < 1e-6 and ned[2] == -13.0
    # AMSL frame
    it = msn.MissionItem(frame=d.MAV_FRAME_GLOBAL_INT, command=WAYPOINT, x=int(47.0 * 1e7),
                         y=int(8.0 * 1e7), z=520.0)
    assert msn.local_ned_m(it, ORIGIN, np.zeros(3))[2] == -20.0
    # local metres * 1e4, and back
    it = local_wp(0, 3.5, -2.0, -7.0)
    assert np.allclose(msn.local_ned_m(it, ORIGIN, np.zeros(3)), [3.5, -2.0, -7.0])
    assert it.x == 35000 and it.x_deg_or_m == 3.5


def test_validation_is_the_plan_rules_then_flyability():
    ok = [local_wp(0, 0, 0, -5)]
    assert msn.validate_items(ok) is None
    # the plan rules are mission_plan's (tests/protocol/test_mission_plan.py): the same Problem
    bad_cmd = [local_wp(0, 0, 0, -5, cmd=31000)]
    assert msn.validate_items(bad_cmd) == plan_problem(bad_cmd, msn.MISSION)
    assert msn.validate_items(bad_cmd).result == d.MAV_MISSION_UNSUPPORTED
    # flyability: a valid plan this vehicle cannot fly, named by item and reason
    far = [msn.MissionItem(frame=6, command=16, x=int(48.0e7), y=int(8e7), z=10)]
    assert plan_problem(far, msn.MISSION) is None
    p = msn.validate_items(far, origin=ORIGIN)
    assert "km from the origin" in p.reason and "item 0" in p.reason
    assert p.result == d.MAV_MISSION_INVALID_PARAM5_X
    high = [local_wp(0, 0, 0, -12_000.0)]
    assert msn.flight_problem(high).result == d.MAV_MISSION_INVALID_PARAM7
    fence = [msn.MissionItem(frame=6, command=d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, param1=50,
                             x=int(47e7), y=int(8e7), mission_type=msn.FENCE)]
    assert msn.validate_items(fence, msn.FENCE, ORIGIN) is None


def test_change_speed_minus_1_keeps_and_minus_2_restores_the_cruise_speed():
    # GIVEN legs separated by speed changes 3 m/s, -1 (no change), -2 (default)
    items = [speed_item(0, 3.0), local_wp(1, 10, 0, -10), speed_item(2, -1.0),
             local_wp(3, 20, 0, -10), speed_item(4, -2.0), local_wp(5, 30, 0, -10)]
    assert msn.validate_items(items) is None
    seq = msn.MissionSequencer(items, ORIGIN, acc_rad_m=2.0)
    seq.start(0, np.zeros(3), np.array([0, 0, -10.0]))
    # THEN 3 m/s, still 3 m/s after -1, cruise (None) after -2
    assert seq.step(0.0, [0, 0, -10], None).leg.speed_mps == 3.0
    assert seq.step(1.0, [10, 0, -10], None).leg.speed_mps == 3.0
    st = seq.step(2.0, [20, 0, -10], None)
    assert st.reached == [3, 4] and st.leg.speed_mps is None


def test_sequencer_acceptance_radius_loiter_and_speed():
    # GIVEN waypoint (radius 2 m default), a speed change, a 3 s loiter, a final land
    items = [local_wp(0, 10, 0, -10), speed_item(1, 3.0),
             local_wp(2, 10, 10, -10, hold_s=3.0, cmd=LOITER),
             local_wp(3, 0, 0, 0, cmd=LAND)]
    seq = msn.MissionSequencer(items, ORIGIN, acc_rad_m=2.0)
    seq.start(0, np.zeros(3), np.array([0, 0, -10.0]))
    # WHEN 2.5 m away from item 0: not reached; 1.5 m away: reached, the speed changes
    st = seq.step(0.0, [7.5, 0, -10], None)
    assert st.reached == [] and np.allclose(st.leg.pos_ned_m, [10, 0, -10])
    st = seq.step(1.0, [8.5, 0, -10], None)
    assert st.reached == [0, 1] and st.leg.speed_mps == 3.0
    assert np.allclose(st.leg.pos_ned_m, [10, 10, -10])
    # loiter: reached the point at t = 5, released at t = 8
    assert seq.step(5.0, [10, 10, -10], None).reached == []
    assert seq.step(7.9, [10, 10, -10], None).reached == []
    st = seq.step(8.0, [10, 10, -10], None)
    assert st.reached == [2] and np.allclose(st.leg.pos_ned_m, [0, 0, -10])  # land: at height
    st = seq.step(12.0, [0.5, 0, -10], None)
    assert st.reached == [3] and st.finished == "LAND"
