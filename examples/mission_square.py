"""Fly a four-waypoint square mission and follow its progress, with ``gcs_tools.client``.

    heli-sitl --lockstep &            # or: heli-sitl (real time)
    python examples/mission_square.py [-I N] [--side 30] [--alt 10]

Builds the mission as ``MissionItem``s around home, saves it as a QGC WPL file (open it in
QGroundControl or MAVProxy), uploads it, takes off, flies it (one line per waypoint reached),
returns to launch and waits until landed and disarmed.
"""

import argparse
import sys

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.frames import geodetic_from_ned
from gcs_tools.client import Vehicle
from gcs_tools.link import instance_url
from gcs_tools.missions import MissionItem, Plan, save_waypoints


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-I", "--instance", type=int, default=0)
    ap.add_argument("--side", type=float, default=30.0, help="square side [m]")
    ap.add_argument("--alt", type=float, default=10.0, help="altitude above home [m]")
    ap.add_argument("--save", default="square.waypoints", help="where to write the mission")
    args = ap.parse_args()

    with Vehicle.connect(instance_url(args.instance, "api", "udpout")) as v:
        home = v.home()
        corners = [(args.side, 0.0), (args.side, args.side), (0.0, args.side), (0.0, 0.0)]
        items = []
        for north, east in corners:
            lat, lon, _ = geodetic_from_ned([home.pos_ned_m[0] + north,
                                             home.pos_ned_m[1] + east, 0.0], *home.origin())
            items.append(MissionItem.at(d.MAV_CMD_NAV_WAYPOINT, d.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                        float(lat), float(lon), param2=2.0, z=args.alt))
        save_waypoints(args.save, Plan(home=(home.lat_deg, home.lon_deg, home.alt_amsl_m),
                                       mission=items))
        v.upload_mission(items)
        print(f"uploaded {len(items)} waypoints (saved to {args.save})")

        v.arm()
        v.takeoff(args.alt)
        v.wait_altitude(args.alt, tol_m=0.5, sim_timeout_s=60)
        print(f"t = {v.sim_time_s:6.1f} s  at {args.alt:g} m")
        v.start_mission()
        v.follow_mission(len(items), on_reached=lambda seq: print(
            f"t = {v.sim_time_s:6.1f} s  waypoint {seq} reached at NED "
            f"{v.position_ned_m().round(1)}"))
        v.return_to_launch()
        v.wait_disarmed(sim_timeout_s=180)
        print(f"t = {v.sim_time_s:6.1f} s  landed and disarmed at NED {v.position_ned_m().round(2)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
