"""The launcher as a user runs it: both processes up, the port table printed, Ctrl-C stops both
cleanly, a failing process stops the other and the launcher exits non-zero."""

import os
import signal
import socket
import subprocess
import sys
import time

from pymavlink import mavutil

from autopilot.mavlink.ports import Ports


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
