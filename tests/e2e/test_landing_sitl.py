"""LAND and the landed state through the real SITL (``heli-sitl --lockstep``, both processes,
UDP on loopback), measured on the plant's own state log (``--state-log``) and its ground
reports ("liftoff", "touchdown at ... m/s" on the SITL's output).

* Armed in HOLD (the mode after boot) on the ground for 60 s of simulated time, with each
  identity: no liftoff, the helicopter never rises, MAVLink's landed state ON_GROUND
  throughout; then a normal takeoff.
* A pymavlink script: takeoff to 10 m, goto 20 m north, LAND sent within about 1 m of the point
  while still moving (in still air): touchdown within 0.5 m of the point where LAND was
  accepted (the autopilot's "Landing at N .. E .." text), below 1 m/s.
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as c

from autopilot.mavlink.frames import geodetic_from_ned
from autopilot.mavlink.modes import Mode, custom_mode
from sitl_plant.state_log import read_state_log

from .launch import free_instance, log_tail
from .sitl import SimWaits, sitl
from .still_air import still_air_scenario

HOME = (47.397742, 8.545594, 488.0)


def _columns(log: Path):
    header, rows = read_state_log(log)
    cols = header["columns"]
    return rows, {k: cols.index(k) for k in cols}


def _arm(w: SimWaits) -> None:
    w.until(lambda m: m.onboard_control_sensors_health & c.MAV_SYS_STATUS_PREARM_CHECK,
            "pre-arm checks passed", sim_timeout_s=30, types="SYS_STATUS")
    assert w.command(c.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == c.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("identity, preferred", [("generic", 40), ("ardupilot", 41)])
def test_armed_in_hold_on_the_ground_60_s_no_liftoff_then_takeoff(tmp_path, identity,
                                                                   preferred):
    log = tmp_path / "states.bin"
    n = free_instance(preferred)
    with sitl(n, tmp_path, "--lockstep", "--identity", identity, "--state-log",
              str(log)) as conn:
        w = SimWaits(conn)
        # GIVEN the helicopter on the ground in the mode after boot (HOLD), armed
        hb = w.until(lambda m: m.get_srcSystem() == n + 1, "heartbeat", sim_timeout_s=10,
                     types="HEARTBEAT")
        assert hb.custom_mode == custom_mode(Mode.HOLD, identity)
        _arm(w)
        t_arm_ms = w.t_boot_ms
        # WHEN 60 s of simulated time pass with no command
        landed_states = []

        def waited(m):
            if m.get_type() == "EXTENDED_SYS_STATE":
                landed_states.append(m.landed_state)
            return w.t_boot_ms - t_arm_ms > 60_000
        w.until(waited, "60 s armed on the ground", sim_timeout_s=70,
                types=["EXTENDED_SYS_STATE", "SYSTEM_TIME", "LOCAL_POSITION_NED"])
        hb = w.until(lambda m: m.get_srcSystem() == n + 1, "heartbeat", sim_timeout_s=5,
                     types="HEARTBEAT")
        assert hb.base_mode & c.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == custom_mode(Mode.HOLD, identity)
        # THEN it stayed on the ground: landed throughout, never higher than 1 cm
        assert len(landed_states) > 30 and set(landed_states) == {c.MAV_LANDED_STATE_ON_GROUND}
        rows, col = _columns(log)
        t_s = rows[:, 0] * 1e-6
        waited_rows = rows[t_s > t_arm_ms * 1e-3]
        assert waited_rows[-1, 0] * 1e-6 - t_arm_ms * 1e-3 > 59.0
        assert waited_rows[:, col["pos_d_m"]].min() > -0.01, waited_rows[:, col["pos_d_m"]].min()
        assert "liftoff" not in Path(conn.sitl_log).read_text(errors="replace")
        # AND THEN a normal takeoff
        ack = w.command(c.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 5.0)
        assert ack.result == c.MAV_RESULT_ACCEPTED
        w.until(lambda m: m.z < -4.5, "climb to 5 m", sim_timeout_s=30,
                types="LOCAL_POSITION_NED")
        ext = w.until(lambda m: True, "landed state", sim_timeout_s=5, types="EXTENDED_SYS_STATE")
        assert ext.landed_state in (c.MAV_LANDED_STATE_TAKEOFF, c.MAV_LANDED_STATE_IN_AIR)
    assert Path(conn.sitl_log).read_text(errors="replace").count("liftoff") == 1


def _land_accepted_at(conn, timeout_s: float = 20.0) -> np.ndarray:
    """Send NAV_LAND; the ACK and the point it lands on, from the autopilot's STATUSTEXT."""
    point, ack, deadline, attempt = None, None, time.monotonic() + timeout_s, 0
    while (point is None or ack is None) and time.monotonic() < deadline:
        if ack is None:
            conn.mav.command_long_send(conn.target_system, 1, c.MAV_CMD_NAV_LAND, attempt,
                                       0, 0, 0, math.nan, math.nan, math.nan, math.nan)
            attempt += 1
        until = time.monotonic() + 1.5
        while time.monotonic() < until and (point is None or ack is None):
            m = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.5)
            if m is None:
                continue
            if m.get_type() == "COMMAND_ACK" and m.command == c.MAV_CMD_NAV_LAND:
                ack = m
            elif m.get_type() == "STATUSTEXT":
                found = re.match(r"Landing at N (-?[\d.]+) E (-?[\d.]+)", m.text)
                if found:
                    point = np.array([float(found.group(1)), float(found.group(2))])
    assert ack is not None and ack.result == c.MAV_RESULT_ACCEPTED, ack
    assert point is not None, f"no 'Landing at' text\n{log_tail(conn.sitl_log)}"
    return point


def test_land_sent_while_moving_touches_down_where_it_was_accepted(tmp_path):
    log = tmp_path / "states.bin"
    scenario = still_air_scenario(tmp_path)
    with sitl(free_instance(42), tmp_path, "--lockstep", "--scenario", str(scenario),
              "--state-log", str(log)) as conn:
        w = SimWaits(conn)
        # GIVEN the helicopter at 10 m in still air, sent to a point 20 m north (goto)
        _arm(w)
        ack = w.command(c.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 10.0)
        assert ack.result == c.MAV_RESULT_ACCEPTED
        w.until(lambda m: m.z < -9.5, "climb to 10 m", sim_timeout_s=40,
                types="LOCAL_POSITION_NED")
        lat, lon, alt = geodetic_from_ned(np.array([20.0, 0.0, -10.0]), *HOME)
        conn.mav.command_int_send(conn.target_system, 1, c.MAV_FRAME_GLOBAL_INT,
                                  c.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, math.nan,
                                  int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
                                  float(alt))
        # WHEN LAND is sent about 1 m before the point, still moving
        w.until(lambda m: m.x > 18.5, "18.5 m north", sim_timeout_s=30,
                types="LOCAL_POSITION_NED")
        point = _land_accepted_at(conn)
        # THEN it lands and disarms
        w.until(lambda m: m.get_srcSystem() == conn.target_system
                and not m.base_mode & c.MAV_MODE_FLAG_SAFETY_ARMED, "landed and disarmed",
                sim_timeout_s=60, types="HEARTBEAT")
        sitl_log = conn.sitl_log
    rows, col = _columns(log)
    ned = rows[:, [col["pos_n_m"], col["pos_e_m"], col["pos_d_m"]]]
    vel_ne = rows[:, [col["vel_n_mps"], col["vel_e_mps"]]]
    # LAND was accepted while moving (the first state at the LAND point's north, +-1 cm)
    at_land = int(np.argmax(ned[:, 0] >= point[0] - 0.01))
    speed_mps = float(np.hypot(*vel_ne[at_land]))
    assert speed_mps > 2.0, speed_mps
    # the touchdown: the first state back on the ground after the LAND
    down = at_land + int(np.argmax(ned[at_land:, 2] >= 0.0))
    miss_m = float(np.hypot(*(ned[down, :2] - point)))
    overshoot_m = float(ned[at_land:, 0].max() - point[0])
    touchdowns = re.findall(r"touchdown at ([\d.]+) m/s",
                            Path(sitl_log).read_text(errors="replace"))
    print(f"LAND at N {point[0]:.2f} moving {speed_mps:.2f} m/s, braked {overshoot_m:.2f} m "
          f"past it, touchdown {miss_m:.3f} m from it at {touchdowns} m/s")
    assert miss_m < 0.5 and float(np.hypot(*(ned[-1, :2] - point))) < 0.5
    assert len(touchdowns) == 1 and float(touchdowns[0]) < 1.0
