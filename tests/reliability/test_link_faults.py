"""Link faults end to end (real plant and autopilot processes).

* A faulty loopback proxy between plant and autopilot (``hostile.FaultyProxy``) drops,
  duplicates, holds back (reorders) and corrupts a stated fraction of the lockstep traffic,
  then blacks it out for longer than the plant's stall report: lockstep recovers every time
  (no deadlock: simulated time goes on), the plant reports the stall, the autopilot reports
  the lost and regained link, and the vehicle holds where it was.
* Floods in real time (speed 1): SET_POSITION_TARGET_LOCAL_NED (the vehicle flies OFFBOARD on
  them) and PARAM_REQUEST_READ, each at a stated rate, from another process: the vehicle holds,
  telemetry keeps its rate (ATTITUDE per simulated second), the plant's answers come in time
  (the control loop kept its period), the loop's compute per tick stays far below the period,
  and the plant's period jitter (p50/p99) is reported.
"""

from __future__ import annotations

import math
import re
import signal
import socket
import time

import numpy as np

from autopilot.mavlink.modes import Mode
from autopilot.mavlink.ports import Ports
from tests.e2e.launch import free_instance

from .hostile import FaultyProxy
from .procs import (PY, autopilot_args, fly_to, logs, observer, plant_args, process,
                    sitl_pair, wait_for_log)

FAULTS = dict(drop=0.02, dup=0.02, reorder=0.02, corrupt=0.02)
BLACKOUT_S = 2.6  # longer than the plant's stall report (2 s), shorter than the failsafe's LAND


def _sim_wait(v, seconds: float, wall_s: float = 300.0) -> None:
    t0 = v.sim_time_s
    v.wait_until(lambda v: v.sim_time_s >= t0 + seconds, f"{seconds} s of simulated time",
                 sim_timeout_s=None, timeout_s=wall_s)


def test_lockstep_survives_loss_duplication_reordering_corruption_and_a_blackout(tmp_path):
    n = free_instance(53)
    proxy = FaultyProxy(Ports(n).hil, None, seed=7, **FAULTS)  # holds the autopilot's plant port
    m = free_instance(54)
    proxy.plant = ("127.0.0.1", Ports(m).hil)
    proxy.start()
    (tmp_path / "params.txt").write_text("COM_HIL_HOLD_T 10\n")
    try:
        with process(plant_args(m), tmp_path, "plant") as plant, \
                process(autopilot_args(n, tmp_path), tmp_path, "autopilot") as ap:
            v = observer(n)
            texts = v.subscribe("STATUSTEXT")
            try:
                fly_to(v, 5.0)
                hold = v.position_ned_m()
                proxy.faults.set()
                _sim_wait(v, 3.0)
                faulty = dict(proxy.counts)
                proxy.blackout.set()
                time.sleep(BLACKOUT_S)
                proxy.blackout.clear()
                _sim_wait(v, 3.0, wall_s=120)
                proxy.faults.clear()
                _sim_wait(v, 1.0)
                wait_for_log(plant.log_path, "stall: no HIL_ACTUATOR_CONTROLS", timeout_s=5)
                seen = []
                while (msg := texts.get(0.01)) is not None:
                    seen.append(msg.text)
                assert any("no state from the plant" in t for t in seen), seen
                assert any("plant link regained" in t for t in seen), seen
                assert v.mode is Mode.HOLD and v.armed
                drift = float(np.linalg.norm(v.position_ned_m() - hold))
                assert drift < 0.5, drift
                ap.send_signal(signal.SIGINT)
                plant.send_signal(signal.SIGINT)
                ap_summary = wait_for_log(ap.log_path, "HIL HilCounters", timeout_s=30)
                pl_summary = wait_for_log(plant.log_path, "plant summary", timeout_s=30)
                hil = re.search(r"HIL HilCounters\((.*)\)", ap_summary).group(1)
                plant_line = re.search(r"plant summary: (.*)", pl_summary).group(1)
                print(f"\nfaults {FAULTS} each way, then a {BLACKOUT_S} s blackout; proxy "
                      f"during the faulty phase: {faulty}; in all: {dict(proxy.counts)}\n"
                      f"autopilot HIL: {hil}\nplant: {plant_line}\ndrift {drift:.2f} m")
                assert proxy.counts["dropped"] > 0 and proxy.counts["duplicated"] > 0
                assert proxy.counts["reordered"] > 0 and proxy.counts["corrupted"] > 0
                assert int(re.search(r"duplicated=(\d+)", hil).group(1)) > 0
                assert int(re.search(r"restarts=(\d+)", hil).group(1)) == 0  # not fooled
            except BaseException:
                print(logs(tmp_path))
                raise
            finally:
                v.close()
    finally:
        proxy.close()


FLOOD_SCRIPT = """
import sys, time, math
from autopilot.mavlink.codec import make_codec, dialect as d
port, sysid, rate, seconds, n, e, down = (int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]),
                                          float(sys.argv[4]), *map(float, sys.argv[5:8]))
WARM_UP_S = float(sys.argv[8])
c = make_codec(250, 190)
sp = c.set_position_target_local_ned_encode(0, sysid, 1, d.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000,
                                            n, e, down, 0, 0, 0, 0, 0, 0, math.nan, math.nan).pack(c)
pr = c.param_request_read_encode(sysid, 1, b"MPC_XY_CRUISE", -1).pack(c)
import socket
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
sent = {"setpoint": 0, "param_request": 0}
# first the stream of an ordinary offboard client (50 Hz), in which the test enters OFFBOARD
print("flood: streaming", flush=True)
t0 = time.monotonic()
while time.monotonic() - t0 < WARM_UP_S:
    s.sendto(sp, ("127.0.0.1", port))
    time.sleep(0.02)
print("flood: sending", flush=True)
t0 = time.monotonic()
while time.monotonic() - t0 < seconds:
    due = int((time.monotonic() - t0) * rate)
    while sent["setpoint"] < due:
        s.sendto(sp, ("127.0.0.1", port)); sent["setpoint"] += 1
        s.sendto(pr, ("127.0.0.1", port)); sent["param_request"] += 1
    time.sleep(0.001)
wall = time.monotonic() - t0
print(f"flood: {sent['setpoint'] / wall:.0f} setpoints/s and {sent['param_request'] / wall:.0f} "
      f"param requests/s for {wall:.1f} s", flush=True)
"""
FLOOD_RATE_HZ = 5000.0  # of each kind: 10,000 datagrams per second in all
FLOOD_S = 8.0
WARM_UP_S = 3.0  # the ordinary stream before the flood


def test_setpoint_and_param_request_floods_do_not_stall_the_loop_or_starve_telemetry(tmp_path, busy_machine):
    with sitl_pair(55, tmp_path, lockstep=False) as (n, plant, ap):
        v = observer(n)
        try:
            fly_to(v, 5.0)
            hold = v.position_ned_m()
            p = Ports(n)
            args = [PY, "-c", FLOOD_SCRIPT, str(p.api_local), str(p.sysid), str(FLOOD_RATE_HZ),
                    str(FLOOD_S), *map(str, hold), str(WARM_UP_S)]
            with process(args, tmp_path, "flood") as flood:
                wait_for_log(flood.log_path, "flood: streaming", timeout_s=60)  # busy machine
                time.sleep(0.5)
                v.set_mode(Mode.OFFBOARD)  # flown on the flood's own setpoints
                # (during the flood itself a command may take many resends: beyond what the
                # loop can decode, the link's kernel buffer drops what does not fit)
                wait_for_log(flood.log_path, "flood: sending", timeout_s=60)
                flood_end = time.monotonic() + FLOOD_S
                att = v.subscribe("ATTITUDE")
                time.sleep(flood_end - 1.5 - time.monotonic())  # judged while the flood runs
                got = []
                while (msg := att.get(0.01)) is not None:
                    got.append(msg.time_boot_ms)
                att.close()
                assert v.mode is Mode.OFFBOARD
                drift = float(np.linalg.norm(v.position_ned_m() - hold))
                flood.wait(timeout=30)
            rate_line = wait_for_log(flood.log_path, "flood:").strip().splitlines()[-1]
            span_s = (got[-1] - got[0]) * 1e-3
            att_hz = (len(got) - 1) / span_s
            ap.send_signal(signal.SIGINT)
            plant.send_signal(signal.SIGINT)
            pl = wait_for_log(plant.log_path, "plant summary", timeout_s=30)
            ap_log = wait_for_log(ap.log_path, "autopilot: loop:", timeout_s=30)
            line = re.search(r"plant summary: (.*)", pl).group(1)
            steps = int(re.search(r"(\d+) steps", line).group(1))
            accepted = int(re.search(r"answers accepted (\d+)", line).group(1))
            print(f"\n{rate_line}; ATTITUDE {att_hz:.1f} Hz of simulated time (20 Hz asked) over "
                  f"{span_s:.1f} s; drift {drift:.2f} m; answers in time {accepted}/{steps}\n"
                  f"plant: {line}\n"
                  + next(s for s in ap_log.splitlines() if s.startswith("autopilot: loop:")))
            assert drift < 0.5
            assert att_hz > 15.0  # telemetry keeps its rate
            assert accepted >= 0.95 * steps  # the loop answered (nearly) every period
            # the loop's own work per tick (its CPU time) stays a small part of the 4 ms period
            # (its wall time and the plant's jitter are reported, not asserted: on a busy
            # machine they are the whole machine's load)
            mean_us = float(re.search(r"CPU mean (\d+) us", ap_log).group(1))
            assert mean_us < 1000.0
        except BaseException:
            print(logs(tmp_path))
            raise
        finally:
            v.close()
