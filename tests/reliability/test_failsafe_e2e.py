"""Failsafes end to end: real plant and autopilot processes (lockstep, UDP on loopback), real
ground clients (gcs_tools).

* A ground station (its own process, sending heartbeats on the GCS link) flies the vehicle up
  and is SIGKILLed: after COM_DL_LOSS_T the vehicle does what NAV_DLL_ACT says (RTL here),
  reported in STATUSTEXT, the heartbeat's mode and system_status, and SYS_STATUS, and lands.
* The autopilot frozen (SIGSTOP) for a while: the plant reports the stall and holds; the
  flight goes on when it resumes. Then the plant frozen: the autopilot reports the lost link,
  holds the last command for COM_HIL_HOLD_T, switches to LAND, and descends when the plant
  comes back (SIGCONT), landing where it was.
"""

from __future__ import annotations

import math
import re
import signal
import time

from autopilot.failsafe import Flag
from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.modes import Mode, custom_mode
from gcs_tools.link import instance_url

from .procs import PY, logs, observer, process, sitl_pair, wait_for_log

GCS_SCRIPT = """
import sys, time
from gcs_tools.client import Vehicle
v = Vehicle.connect(sys.argv[1], timeout_s=90)
v.wait_until(lambda v: v.latest("SYS_STATUS") is not None and
             v.latest("SYS_STATUS").onboard_control_sensors_health & (1 << 28), "armable",
             sim_timeout_s=None, timeout_s=90)
v.arm()
v.takeoff(8.0)
v.wait_altitude(8.0, tol_m=0.6, sim_timeout_s=60, timeout_s=300)
v.goto_local(20.0, 0.0, -8.0)
v.wait_position([20.0, 0.0, -8.0], tol_m=1.0, sim_timeout_s=60, timeout_s=300)
print("airborne", flush=True)
while True:
    time.sleep(1)
"""


def _heartbeat(v, predicate, what, timeout_s=30.0):
    return v.wait_message("HEARTBEAT", predicate, what=what, sim_timeout_s=None,
                          timeout_s=timeout_s)


def test_a_killed_ground_station_mid_flight_triggers_the_data_link_failsafe(tmp_path):
    params = {"COM_DL_LOSS_T": 3.0, "NAV_DLL_ACT": 2}
    with sitl_pair(50, tmp_path, params) as (n, _plant, _ap):
        obs = observer(n)
        try:
            with process([PY, "-c", GCS_SCRIPT, instance_url(n, "gcs", "udpout")], tmp_path,
                         "gcs") as gcs:
                wait_for_log(gcs.log_path, "airborne", timeout_s=300)
                texts = obs.subscribe("STATUSTEXT")
                time.sleep(4.0)  # longer than COM_DL_LOSS_T: its heartbeats keep it away
                assert obs.mode is Mode.HOLD and obs.armed
                gcs.send_signal(signal.SIGKILL)
                gcs.wait()
                fs = obs.wait_message("STATUSTEXT", lambda m: "Failsafe: no GCS heartbeat"
                                      in m.text, sim_timeout_s=None, timeout_s=30, sub=texts)
                assert "RTL" in fs.text, fs.text
                # not before COM_DL_LOSS_T of silence
                assert float(re.search(r"for ([0-9.]+) s", fs.text).group(1)) >= 3.0
                # the mode change, in words (a short RTL can fall between two 1 Hz wall
                # heartbeats, so the heartbeat is only asked to show a failsafe mode)
                obs.wait_message("STATUSTEXT", lambda m: m.text.startswith("Failsafe (")
                                 and m.text.endswith("RTL"), sim_timeout_s=None, timeout_s=30,
                                 sub=texts)
                failsafe_modes = (custom_mode(Mode.RTL, "px4"), custom_mode(Mode.LAND, "px4"))
                hb = _heartbeat(obs, lambda m: m.system_status == d.MAV_STATE_CRITICAL
                                and m.custom_mode in failsafe_modes, "CRITICAL heartbeat")
                st = obs.wait_message("SYS_STATUS", lambda m: m.errors_count1 & Flag.GCS_LOSS,
                                      sim_timeout_s=10, timeout_s=60)
                assert hb.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED and st is not None
                obs.wait_disarmed(sim_timeout_s=120, timeout_s=600)
                pos = obs.position_ned_m()
                # returned from 20 m north and landed at home
                assert math.hypot(pos[0], pos[1]) < 2.0 and abs(pos[2]) < 0.5
        except BaseException:
            print(logs(tmp_path))
            raise
        finally:
            obs.close()


def test_frozen_autopilot_then_frozen_plant(tmp_path):
    params = {"COM_HIL_LOSS_T": 1.0, "COM_HIL_HOLD_T": 2.0}
    with sitl_pair(51, tmp_path, params) as (n, plant, ap):
        v = observer(n)
        try:
            v.wait_until(lambda v: v.latest("SYS_STATUS") is not None
                         and v.latest("SYS_STATUS").onboard_control_sensors_health
                         & d.MAV_SYS_STATUS_PREARM_CHECK, "armable", sim_timeout_s=None,
                         timeout_s=90)
            v.arm()
            v.takeoff(8.0)
            v.wait_altitude(8.0, tol_m=0.5, sim_timeout_s=60, timeout_s=300)
            v.wait_mode(Mode.HOLD, sim_timeout_s=10, timeout_s=60)

            # the autopilot frozen: the plant reports the stall and waits on the held command
            ap.send_signal(signal.SIGSTOP)
            try:
                wait_for_log(plant.log_path, "stall: no HIL_ACTUATOR_CONTROLS", timeout_s=30)
            finally:
                ap.send_signal(signal.SIGCONT)
            v.wait_message("LOCAL_POSITION_NED", sim_timeout_s=None, timeout_s=30)
            assert abs(v.position_ned_m()[2] + 8.0) < 0.6 and v.mode is Mode.HOLD

            # the plant frozen: reported, last command held for COM_HIL_HOLD_T, then LAND
            texts = v.subscribe("STATUSTEXT")
            frozen_at_ned = v.position_ned_m()
            plant.send_signal(signal.SIGSTOP)
            try:
                lost = v.wait_message("STATUSTEXT", lambda m: "no state from the plant"
                                      in m.text, sim_timeout_s=None, timeout_s=30, sub=texts)
                st = v.wait_message("SYS_STATUS", lambda m: m.errors_count1 & Flag.HIL_LOSS,
                                    sim_timeout_s=None, timeout_s=10)
                assert not st.onboard_control_sensors_health & d.MAV_SYS_STATUS_SENSOR_3D_GYRO
                hb = _heartbeat(v, lambda m: m.system_status == d.MAV_STATE_CRITICAL,
                                "CRITICAL heartbeat")
                v.wait_mode(Mode.LAND, sim_timeout_s=None, timeout_s=30)
                assert "Failsafe" in lost.text and hb is not None
            finally:
                plant.send_signal(signal.SIGCONT)
            v.wait_message("STATUSTEXT", lambda m: "plant link regained" in m.text,
                           sim_timeout_s=None, timeout_s=30, sub=texts)
            v.wait_disarmed(sim_timeout_s=60, timeout_s=600)
            end = v.position_ned_m()
            assert abs(end[2]) < 0.5  # on the ground
            assert math.hypot(*(end[:2] - frozen_at_ned[:2])) < 1.5  # where it was: a descent
            assert "hard touchdown" not in plant.log_path.read_text()
        except BaseException:
            print(logs(tmp_path))
            raise
        finally:
            v.close()
