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
