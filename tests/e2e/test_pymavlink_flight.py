"""End to end with pymavlink: the real SITL (plant and autopilot processes, lockstep, UDP on
loopback), a script on the API link: heartbeat, parameters, arm, take off, hold, go to a point,
a 4-waypoint mission, return to launch, land and disarm.

Tolerances: altitude within 0.5 m of 10 m after take-off; the goto point within 1.5 m; every
waypoint reported reached (acceptance radius 2 m); landed within 2 m of home."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as c

from autopilot.mavlink.frames import geodetic_from_ned

from .sitl import SimWaits, sitl, upload_mission

HOME = (47.397742, 8.545594, 488.0)
INSTANCE = 71


def _local(w: SimWaits, timeout_s=10.0):
    return w.recv("LOCAL_POSITION_NED", timeout_s)


def test_a_scripted_flight_through_the_whole_mavlink_stack(tmp_path):
    with sitl(INSTANCE, tmp_path, "--lockstep") as conn:
        w = SimWaits(conn)
        # identity: a helicopter autopilot on compid 1, sysid N + 1
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert hb.type == c.MAV_TYPE_HELICOPTER and hb.get_srcComponent() == 1
        assert hb.get_srcSystem() == INSTANCE + 1
        # all parameters, each once, with the right count
        conn.mav.param_request_list_send(conn.target_system, 1)
        seen, count = set(), None
        while count is None or len(seen) < count:
            p = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=10)
            assert p is not None, f"parameter list stalled at {len(seen)}/{count}"
            count = p.param_count
            seen.add(p.param_index)
        assert count >= 10 and seen == set(range(count))

        # armable once the pre-arm checks pass (what MAVSDK's health.is_armable reads)
        w.until(lambda m: m.onboard_control_sensors_health & c.MAV_SYS_STATUS_PREARM_CHECK,
                "pre-arm checks passed", sim_timeout_s=30, types="SYS_STATUS")
        ack = w.command(c.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == c.MAV_RESULT_ACCEPTED
        ack = w.command(c.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 10.0)
        assert ack.result == c.MAV_RESULT_ACCEPTED
        w.until(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -9.5,
                "climb to 10 m", sim_timeout_s=40, types="LOCAL_POSITION_NED")
        # the control loop's statistics are visible over MAVLink
        rate = w.until(lambda m: m.name == "CTL_HZ", "loop statistics", sim_timeout_s=5,
                       types="NAMED_VALUE_FLOAT")
        assert rate.value == 250.0
        hold = [_local(w) for _ in range(40)]
        assert max(abs(m.z + 10.0) for m in hold) < 0.5

        # go to a point 20 m north, as MAVSDK's goto_location does (DO_REPOSITION, COMMAND_INT)
        lat, lon, alt = geodetic_from_ned(np.array([20.0, 0.0, -10.0]), *HOME)
        conn.mav.command_int_send(conn.target_system, 1, c.MAV_FRAME_GLOBAL_INT,
                                  c.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, math.nan,
                                  int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
                                  float(alt))
        assert conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=10).result == \
            c.MAV_RESULT_ACCEPTED
        w.until(lambda m: math.hypot(m.x - 20.0, m.y) < 1.5 and abs(m.z + 10.0) < 1.0,
                "reach the goto point", sim_timeout_s=40, types="LOCAL_POSITION_NED")

        # a 4-waypoint square, flown in MISSION mode
        square = [(20.0, 20.0), (0.0, 20.0), (0.0, 0.0), (20.0, 0.0)]
        items = [tuple(float(v) for v in geodetic_from_ned(np.array([n, e, 0.0]), *HOME)[:2])
                 + (10.0,) for n, e in square]
        assert upload_mission(conn, items).type == c.MAV_MISSION_ACCEPTED
        ack = w.command(c.MAV_CMD_MISSION_START, 0, 3)
        assert ack.result == c.MAV_RESULT_ACCEPTED, ack
        reached = set()
        w.until(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and (reached.add(m.seq) or
                                                                        reached == {0, 1, 2, 3}),
                "every waypoint reached", sim_timeout_s=120, types="MISSION_ITEM_REACHED")

        ack = w.command(c.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        assert ack.result == c.MAV_RESULT_ACCEPTED
        w.until(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode
                & c.MAV_MODE_FLAG_SAFETY_ARMED, "landed and disarmed", sim_timeout_s=150,
                types="HEARTBEAT")
        last = _local(w)
        assert math.hypot(last.x, last.y) < 2.0 and abs(last.z) < 0.3
        ext = w.recv("EXTENDED_SYS_STATE")
        assert ext.landed_state == c.MAV_LANDED_STATE_ON_GROUND
