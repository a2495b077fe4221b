"""A parameter sweep with plain pymavlink (``mavutil``) and, of ours, only the instance port rule
the autopilot publishes (``autopilot.mavlink.ports``): for each cruise speed MPC_XY_CRUISE, fly
a 40 m leg with DO_REPOSITION and time it on the vehicle's clock.

    heli-sitl --lockstep &
    python examples/param_sweep.py [-I N] [--speeds 2 4 6]

Shows the protocol a script needs: PARAM_SET answered by PARAM_VALUE, COMMAND_LONG/COMMAND_INT
answered by COMMAND_ACK, positions in LOCAL_POSITION_NED, time in ``time_boot_ms``.
"""

import argparse
import math
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot.mavlink.ports import Ports  # noqa: E402

C = mavutil.mavlink
_last_heartbeat = [0.0]


def keepalive(conn):
    """A GCS heartbeat once a second, as MAVLink asks of a ground station: the vehicle
    answers a udpout client only while it hears from it."""
    if time.monotonic() - _last_heartbeat[0] >= 1.0:
        conn.mav.heartbeat_send(C.MAV_TYPE_GCS, C.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        _last_heartbeat[0] = time.monotonic()


def command(conn, cmd, *params, use_int=False, frame=0, x=0, y=0, z=0.0):
    """Send a command until its COMMAND_ACK comes (MAVLink's retry rule); raise if refused."""
    p = list(params) + [0.0] * (7 - len(params))
    for attempt in range(5):
        if use_int:
            conn.mav.command_int_send(conn.target_system, 1, frame, cmd, 0, 0, *p[:4], x, y, z)
        else:
            conn.mav.command_long_send(conn.target_system, 1, cmd, attempt, *p)
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
            if ack is not None and ack.command == cmd:
                if ack.result != C.MAV_RESULT_ACCEPTED:
                    raise RuntimeError(f"command {cmd} refused: result {ack.result}")
                return
    raise TimeoutError(f"no COMMAND_ACK for command {cmd}")


def set_param(conn, name, value):
    for _ in range(5):
        conn.mav.param_set_send(conn.target_system, 1, name.encode(), value,
                                C.MAV_PARAM_TYPE_REAL32)
        msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if msg is not None and msg.param_id == name:
            if abs(msg.param_value - value) > 1e-4:
                raise RuntimeError(f"{name} = {value} refused (stays {msg.param_value})")
            return
    raise TimeoutError(f"no PARAM_VALUE for {name}")


def wait_position(conn, north, east, down, tol_m, sim_timeout_s=120.0):
    """Until within ``tol_m`` of the point; returns (time_boot_ms, max ground speed)."""
    start, vmax = None, 0.0
    while True:
        keepalive(conn)
        p = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=10)
        if p is None:
            raise TimeoutError("no LOCAL_POSITION_NED for 10 s")
        start = p.time_boot_ms if start is None else start
        vmax = max(vmax, math.hypot(p.vx, p.vy))
        if math.dist((p.x, p.y, p.z), (north, east, down)) < tol_m:
            return p.time_boot_ms, vmax
        if p.time_boot_ms - start > sim_timeout_s * 1e3:
            raise TimeoutError(f"not at {(north, east, down)} within {sim_timeout_s} s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-I", "--instance", type=int, default=0)
    ap.add_argument("--speeds", type=float, nargs="+", default=[2.0, 4.0, 6.0])
    args = ap.parse_args()
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{Ports(args.instance).api_local}",
                                      source_system=250, source_component=190)
    keepalive(conn)  # say hello: the vehicle starts answering
    if conn.wait_heartbeat(timeout=30) is None:
        print("no heartbeat: is heli-sitl running?", file=sys.stderr)
        return 3
    command(conn, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    # home is where the vehicle armed: ask for it now (the stream sends it every 2 s)
    command(conn, C.MAV_CMD_REQUEST_MESSAGE, C.MAVLINK_MSG_ID_HOME_POSITION)
    home = conn.recv_match(type="HOME_POSITION", blocking=True, timeout=10)
    command(conn, C.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, 10.0)
    wait_position(conn, home.x, home.y, home.z - 10.0, 0.5)
    rows, north = [], 0.0
    for speed in args.speeds:
        set_param(conn, "MPC_XY_CRUISE", speed)
        north += 40.0
        lat = home.latitude + round(north / 6378137.0 * 180 / math.pi * 1e7)
        t0 = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=10).time_boot_ms
        command(conn, C.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, use_int=True,
                frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=lat, y=home.longitude, z=10.0)
        t1, vmax = wait_position(conn, home.x + north, home.y, home.z - 10.0, 1.0)
        rows.append((speed, (t1 - t0) * 1e-3, vmax))
    print(" MPC_XY_CRUISE [m/s] | 40 m leg [s] | max ground speed [m/s]")
    for speed, leg_s, vmax in rows:
        print(f" {speed:19.1f} | {leg_s:12.1f} | {vmax:22.2f}")
    command(conn, C.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    while True:  # until disarmed
        keepalive(conn)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        if hb is not None and hb.get_srcComponent() == 1 and not (
                hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED):
            break
    print("returned, landed and disarmed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
