"""Mission items: MAVLink fields to SI, validation with reasons, sequencing."""

import math

import numpy as np

from autopilot.guidance import mission as msn
from autopilot.snapshot import GeoOrigin

ORIGIN = GeoOrigin(47.0, 8.0, 500.0)


def local_wp(seq, n, e, d, hold_s=0.0, radius_m=0.0, cmd=msn.NAV_WAYPOINT):
    return msn.MissionItem.from_fields(seq, msn.MAV_FRAME_LOCAL_NED, cmd, hold_s, radius_m, 0,
                                       math.nan, int(n * 1e4), int(e * 1e4), d)


def test_int_fields_convert_to_local_ned():
    # 1e7 deg in a relative-altitude frame: z is above home
    it = msn.MissionItem.from_fields(0, msn.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, msn.NAV_WAYPOINT,
                                     0, 0, 0, 0, int(47.0001 * 1e7), int(8.0 * 1e7), 12.0)
    ned = it.local_ned_m(ORIGIN, np.array([0.0, 0.0, -1.0]))
    assert abs(ned[0] - 11.13) < 0.05 and abs(ned[1]) < 1e-6 and ned[2] == -13.0
    # AMSL frame
    it = msn.MissionItem.from_fields(0, msn.MAV_FRAME_GLOBAL_INT, msn.NAV_WAYPOINT, 0, 0, 0, 0,
                                     int(47.0 * 1e7), int(8.0 * 1e7), 520.0)
    assert it.local_ned_m(ORIGIN, np.zeros(3))[2] == -20.0
    # local metres * 1e4, and back
    it = local_wp(0, 3.5, -2.0, -7.0)
    assert np.allclose(it.local_ned_m(ORIGIN, np.zeros(3)), [3.5, -2.0, -7.0])
    assert it.int_fields()["x"] == 35000


def test_validation_names_the_item_and_the_problem():
    ok = [local_wp(0, 0, 0, -5)]
    assert msn.validate_items(ok) is None
    bad_cmd = [local_wp(0, 0, 0, -5, cmd=31000)]
    p = msn.validate_items(bad_cmd)
    assert p.result == msn.MAV_MISSION_UNSUPPORTED and "item 0" in p.reason
    bad_lat = [msn.MissionItem.from_fields(0, 6, 16, 0, 0, 0, 0, int(95e7), 0, 10)]
    assert msn.validate_items(bad_lat).result == msn.MAV_MISSION_INVALID_PARAM1 + 4
    bad_frame = [msn.MissionItem.from_fields(0, 12, 16, 0, 0, 0, 0, 0, 0, 10)]
    assert msn.validate_items(bad_frame).result == msn.MAV_MISSION_UNSUPPORTED_FRAME
    bad_seq = [local_wp(1, 0, 0, -5)]
    assert msn.validate_items(bad_seq).result == msn.MAV_MISSION_INVALID_SEQUENCE
    far = [msn.MissionItem.from_fields(0, 6, 16, 0, 0, 0, 0, int(48.0e7), int(8e7), 10)]
    assert "km from the origin" in msn.validate_items(far, origin=ORIGIN).reason
    fence = [msn.MissionItem.from_fields(0, 6, msn.FENCE_CIRCLE_INCLUSION, 50, 0, 0, 0,
                                         int(47e7), int(8e7), 0, mission_type=1)]
    assert msn.validate_items(fence, msn.MAV_MISSION_TYPE_FENCE) is None
    assert msn.validate_items(ok, msn.MAV_MISSION_TYPE_FENCE).result == msn.MAV_MISSION_UNSUPPORTED


def test_sequencer_acceptance_radius_loiter_and_speed():
    # GIVEN waypoint (radius 2 m default), a speed change, a 3 s loiter, a final land
    items = [local_wp(0, 10, 0, -10),
             msn.MissionItem.from_fields(1, 2, msn.DO_CHANGE_SPEED, 1, 3.0, -1, 0, 0, 0, 0),
             local_wp(2, 10, 10, -10, hold_s=3.0, cmd=msn.NAV_LOITER_TIME),
             local_wp(3, 0, 0, 0, cmd=msn.NAV_LAND)]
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
