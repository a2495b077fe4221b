"""A controller gain set over MAVLink in flight (``heli-sitl --lockstep``: the six_dof model and
the 2023 paper's safe_sodo; real processes, real UDP on loopback, pymavlink on the API link):

* PARAM_SET SSODO_K1_XY in flight is answered by PARAM_VALUE with the new value and the vehicle
  flies on (holds its altitude, then reaches a goto point) with it;
* a value outside the row's range and one that breaks the DSC rule (SSODO_KLAM1 below the
  position gain just set) are refused with PARAM_ERROR and the old value, in flight.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as c

from autopilot.mavlink.frames import geodetic_from_ned

from .launch import free_instance
from .sitl import SimWaits, sitl
from .test_param_rules_sitl import START_TIMEOUT_S, _answers

HOME = (47.397742, 8.545594, 488.0)


def test_a_gain_set_in_flight_is_answered_and_flown_and_a_bad_one_is_refused(tmp_path):
    with sitl(free_instance(52), tmp_path, "--lockstep",
              startup_timeout_s=START_TIMEOUT_S) as conn:
        w = SimWaits(conn)
        w.until(lambda m: m.onboard_control_sensors_health & c.MAV_SYS_STATUS_PREARM_CHECK,
                "pre-arm checks passed", sim_timeout_s=30, types="SYS_STATUS")
        assert w.command(c.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == c.MAV_RESULT_ACCEPTED
        ack = w.command(c.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 10.0)
        assert ack.result == c.MAV_RESULT_ACCEPTED
        w.until(lambda m: m.z < -9.5, "climb to 10 m", sim_timeout_s=40,
                types="LOCAL_POSITION_NED")
        # WHEN a GCS raises the position gain in flight
        got = _answers(conn, "SSODO_K1_XY", 1.5)
        # THEN its PARAM_VALUE carries the new value, no refusal
        assert [m.get_type() for m in got if m.get_type() != "STATUSTEXT"] == ["PARAM_VALUE"]
        assert got[-1].param_value == np.float32(1.5)
        # WHEN it sets a value outside the range, or a filter gain below that position gain
        for name, value, old in (("SSODO_K5", 1000.0, 40.0), ("SSODO_KLAM1", 1.2, 5.0)):
            got = _answers(conn, name, value)
            errors = [m for m in got if m.get_type() == "PARAM_ERROR"]
            # THEN PARAM_ERROR and the old value
            assert len(errors) == 1 and errors[0].error == c.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
            assert got[-1].param_value == np.float32(old), (name, got)
        # AND the vehicle flies on with the new gain: it holds 10 m through the ramp ...
        hold = [w.recv("LOCAL_POSITION_NED") for _ in range(40)]
        assert max(abs(m.z + 10.0) for m in hold) < 0.5
        # ... and reaches a point 15 m north, still armed
        lat, lon, alt = geodetic_from_ned(np.array([15.0, 0.0, -10.0]), *HOME)
        conn.mav.command_int_send(conn.target_system, 1, c.MAV_FRAME_GLOBAL_INT,
                                  c.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, math.nan,
                                  int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
                                  float(alt))
        w.until(lambda m: math.hypot(m.x - 15.0, m.y) < 1.5 and abs(m.z + 10.0) < 1.0,
                "reach the goto point", sim_timeout_s=40, types="LOCAL_POSITION_NED")
        hb = w.recv("HEARTBEAT")
        assert hb.base_mode & c.MAV_MODE_FLAG_SAFETY_ARMED
