"""Fly a figure-eight with offboard setpoints (position, velocity and acceleration, so the
controller gets the derivatives it wants), with ``gcs_tools.client``.

    heli-sitl --lockstep &
    python examples/offboard_figure_eight.py [-I N] [--size 15] [--period 40] [--laps 1]

The eight is a lemniscate of Gerono in the north-east plane at 10 m, streamed at 50 Hz as a
function of the vehicle's simulated time; the script reports the tracking error it saw.
"""

import argparse
import math
import sys

import numpy as np

from gcs_tools.client import Vehicle
from gcs_tools.link import instance_url


def eight(t_s: float, size_m: float, period_s: float, down_m: float) -> dict:
    """Position, velocity, acceleration of the figure-eight at ``t_s`` (exact derivatives)."""
    w = 2 * math.pi / period_s
    s, c = math.sin(w * t_s), math.cos(w * t_s)
    s2, c2 = math.sin(2 * w * t_s), math.cos(2 * w * t_s)
    return dict(pos_ned_m=[size_m * s, 0.5 * size_m * s2, down_m],
                vel_ned_mps=[size_m * w * c, size_m * w * c2, 0.0],
                acc_ned_mps2=[-size_m * w * w * s, -2 * size_m * w * w * s2, 0.0])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-I", "--instance", type=int, default=0)
    ap.add_argument("--size", type=float, default=15.0, help="half-length of the eight [m]")
    ap.add_argument("--period", type=float, default=40.0, help="one lap [s]")
    ap.add_argument("--laps", type=float, default=1.0)
    args = ap.parse_args()
    down = -10.0

    with Vehicle.connect(instance_url(args.instance, "api", "udpout")) as v:
        v.arm()
        v.takeoff(10.0)
        v.wait_altitude(10.0, tol_m=0.5, sim_timeout_s=60)
        errors = []
        with v.offboard(rate_hz=50) as stream, v.subscribe("LOCAL_POSITION_NED") as sub:
            t0 = v.sim_time_s
            stream.follow(lambda t: eight(t - t0, args.size, args.period, down))
            stream.start_mode()
            while v.sim_time_s - t0 < args.laps * args.period:
                p = v.wait_message("LOCAL_POSITION_NED", sub=sub)
                target = eight(p.time_boot_ms * 1e-3 - t0, args.size, args.period, down)
                errors.append(np.linalg.norm(np.array([p.x, p.y, p.z])
                                             - target["pos_ned_m"]))
        v.hold()
        half = len(errors) // 2  # the second half: after the vehicle caught up with the eight
        print(f"figure-eight: {len(errors)} samples, tracking error after the start "
              f"max {max(errors[half:]):.2f} m, rms "
              f"{math.sqrt(np.mean(np.square(errors[half:]))):.2f} m")
        v.land()
        v.wait_disarmed(sim_timeout_s=120)
        print("landed and disarmed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
