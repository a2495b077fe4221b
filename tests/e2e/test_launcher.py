"""The launcher as a user runs it: both processes up, the port table printed, Ctrl-C stops both
cleanly, a failing process stops the other and the launcher exits non-zero; ``--count 3``: three
vehicles that one script flies, one port table, Ctrl-C stops them all."""

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as c

from autopilot.mavlink.frames import EARTH_RADIUS_M
from autopilot.mavlink.ports import Ports

from .sitl import SimWaits


def _start(instance, tmp_path, *extra):
    env = dict(os.environ, HELI_SITL_STATE=str(tmp_path / "state"), MAVLINK20="1")
    return subprocess.Popen([sys.executable, "-m", "sitl_plant.launcher", "-I", str(instance),
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env)


def test_real_time_sitl_serves_heartbeats_and_stops_on_ctrl_c(tmp_path):
    instance = 73
    proc = _start(instance, tmp_path)  # default: real time, speed 1
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{Ports(instance).api_remote}",
                                      source_system=245, source_component=190)
    try:
        assert conn.wait_heartbeat(timeout=60) is not None
        first = conn.recv_match(type="SYSTEM_TIME", blocking=True, timeout=10)
        wall0 = time.monotonic()
        time.sleep(3.0)
        conn.recv_match(type="SYSTEM_TIME", blocking=True, timeout=10)  # skip a stale one
        later = conn.recv_match(type="SYSTEM_TIME", blocking=True, timeout=10)
        sim_s = (later.time_boot_ms - first.time_boot_ms) * 1e-3
        wall_s = time.monotonic() - wall0
        assert 0.5 * wall_s < sim_s < 2.0 * wall_s, (sim_s, wall_s)  # real time, roughly
    finally:
        conn.close()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert f"HIL link (plant)      udp 127.0.0.1:{Ports(instance).hil}" in out


def test_a_process_that_dies_stops_the_other_and_the_launcher_fails(tmp_path):
    instance = 74
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", Ports(instance).gcs_local))  # the autopilot cannot bind it
    try:
        proc = _start(instance, tmp_path, "--lockstep")
        out, _ = proc.communicate(timeout=60)
    finally:
        blocker.close()
    assert proc.returncode != 0
    assert f"UDP port {Ports(instance).gcs_local}" in out and "already in use" in out
    assert "the autopilot process exited" in out


def test_wait_gcs_holds_simulated_time_at_zero_until_the_api_link_hears_a_heartbeat(tmp_path):
    from .launch import free_instance
    instance = free_instance(75)
    proc = _start(instance, tmp_path, "--lockstep", "--wait-gcs")
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{Ports(instance).api_remote}",
                                      source_system=245, source_component=190)
    try:
        # GIVEN a lockstep SITL that serves heartbeats, and a listener that sends none
        assert conn.wait_heartbeat(timeout=60) is not None
        time.sleep(1.0)
        # THEN nothing runs on simulated time: no SYSTEM_TIME, no state
        assert conn.recv_match(type=["SYSTEM_TIME", "ATTITUDE"], blocking=True,
                               timeout=1.0) is None
        # WHEN a ground station's heartbeat arrives on the API link
        conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                0, 0, 0)
        # THEN simulated time starts from zero and runs on
        first = conn.recv_match(type="SYSTEM_TIME", blocking=True, timeout=10)
        assert first is not None and first.time_boot_ms < 1000, first
        time.sleep(0.5)
        conn.recv_match(type="SYSTEM_TIME", blocking=True, timeout=10)
        later = conn.recv_match(type="SYSTEM_TIME", blocking=True, timeout=10)
        assert later.time_boot_ms > first.time_boot_ms + 1000
    finally:
        conn.close()
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)


def _children(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def test_count_3_lockstep_one_script_flies_three_vehicles_and_ctrl_c_stops_all(tmp_path):
    from .launch import free_instance
    # GIVEN heli-sitl --count 3 --lockstep from instance 43 (43-45, or three other free ones),
    # one state log each, homes 10 m apart towards the east
    count = 3
    first = free_instance(43, count)
    log_path = tmp_path / "launcher.log"
    with open(log_path, "w") as log:
        env = dict(os.environ, HELI_SITL_STATE=str(tmp_path / "state"), MAVLINK20="1")
        proc = subprocess.Popen([sys.executable, "-m", "sitl_plant.launcher", "-I", str(first),
                                 "--count", str(count), "--lockstep", "--auto-offset-line",
                                 "90,10", "--state-log", str(tmp_path / "states.bin")],
                                stdout=log, stderr=subprocess.STDOUT, env=env)
    group = [Ports(n) for n in range(first, first + count)]
    conns = []
    try:
        for p in group:
            conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p.api_remote}",
                                              source_system=245, source_component=190)
            conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            conn.sitl_log = log_path
            conns.append(conn)
        # THEN each answers on its own API port with its own system id
        for p, conn in zip(group, conns):
            hb = conn.wait_heartbeat(timeout=120)
            assert hb is not None, log_path.read_text()
            assert conn.target_system == p.sysid and hb.get_srcComponent() == 1
        children = _children(proc.pid)
        assert len(children) == 2 * count, children
        lons = []
        for conn in conns:
            gp = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=30)
            assert gp is not None
            lons.append(gp.lon * 1e-7)
        lat_rad = math.radians(gp.lat * 1e-7)
        east_m = np.radians(np.diff(lons)) * EARTH_RADIUS_M * math.cos(lat_rad)
        assert np.allclose(east_m, 10.0, atol=0.5), east_m
        # WHEN one script arms all three and sends each a takeoff to 3 m
        waits = [SimWaits(conn) for conn in conns]
        for w in waits:
            w.until(lambda m: m.onboard_control_sensors_health & c.MAV_SYS_STATUS_PREARM_CHECK,
                    "pre-arm checks passed", sim_timeout_s=30, types="SYS_STATUS")
        for w in waits:
            ack = w.command(c.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack.result == c.MAV_RESULT_ACCEPTED and ack.get_srcSystem() == \
                w.conn.target_system
        for w in waits:
            ack = w.command(c.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 3.0)
            assert ack.result == c.MAV_RESULT_ACCEPTED
        # THEN all three climb, each on its own link
        for p, w in zip(group, waits):
            m = w.until(lambda m: m.z < -2.5, f"instance {p.instance} climbs", sim_timeout_s=40,
                        types="LOCAL_POSITION_NED")
            assert m.get_srcSystem() == p.sysid
    finally:
        for conn in conns:
            conn.close()
        # WHEN Ctrl-C
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    out = log_path.read_text()
    # THEN it exits cleanly, each process printed its summary, and no process is left
    assert proc.returncode == 0, out
    for p in group:
        assert f"[I{p.instance}] plant summary:" in out, out
        assert f"[I{p.instance}] autopilot: loop:" in out, out
        assert f"  {p.instance:<9}{p.sysid:<11}udp 127.0.0.1:{p.hil}" in out  # the one table
        assert (tmp_path / f"states-I{p.instance}.bin").stat().st_size > 0
    assert out.count("HIL link (plant)") == 1  # one port table, not one per process
    left = [pid for pid in children if Path(f"/proc/{pid}").exists()]
    assert left == [], f"processes left behind: {left}"
