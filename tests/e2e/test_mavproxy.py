"""End to end with MAVProxy, headless (``python -m MAVProxy.mavproxy --no-state``, driven through
its stdin, no GUI module loaded): the real SITL in lockstep with the ArduPilot-compatible
identity, MAVProxy on the API link, a pymavlink observer on the GCS link (it checks what the
vehicle really did: the parameter value, the heartbeat's armed bit and custom_mode).

MAVProxy connects and names the vehicle's mode, downloads every parameter, ``param set`` changes
one (read back by the observer), shows the mode list and changes modes by ArduCopter name
(LOITER 5, GUIDED 4), ``arm throttle`` arms and ``disarm`` disarms on the ground, ``wp load``
uploads a QGC WPL 110 file (home on line 0, as MAVProxy writes them), ``wp list`` reads the
same four items back, and ``mode AUTO`` flies them (home, line 0, is not flown)."""

from __future__ import annotations

import math
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot.mavlink.ports import Ports  # noqa: E402

from .launch import free_instance, log_tail, sitl_process, stop_process  # noqa: E402

try:
    import MAVProxy  # noqa: F401
except ImportError as exc:  # fail loudly, never skip: the client is a pinned test dependency
    raise ImportError(f"MAVProxy is not installed ({exc}); pip install -e '.[test]' installs "
                      f"the pinned MAVProxy") from exc

INSTANCE = 78  # preferred; free_instance() moves off it if its ports are busy
HOME = (47.397742, 8.545594, 488.0)
ARDUCOPTER = {"LOITER": 5, "GUIDED": 4}  # custom_mode numbers
# QGC WPL 110: seq, current, frame, command, p1..p4, lat, lon, alt, autocontinue; line 0 = home
WAYPOINTS = [(47.397922, 8.545594), (47.397922, 8.545860), (47.397742, 8.545860)]
WAYPOINTS_NE_M = [(20.04, 0.0), (20.04, 20.04), (0.0, 20.04)]  # the same, from home [m]


def _wpl_text() -> str:
    lines = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{HOME[0]:.7f}\t{HOME[1]:.7f}\t{HOME[2]}\t1"]
    for i, (lat, lon) in enumerate(WAYPOINTS, start=1):
        lines.append(f"{i}\t0\t3\t16\t0\t2\t0\t0\t{lat:.7f}\t{lon:.7f}\t10.0\t1")
    return "\n".join(lines) + "\n"


class MavProxy:
    """MAVProxy as a child process: commands to its stdin, its output read by a thread and
    searched with ``expect`` (every line is kept for the failure messages)."""

    def __init__(self, master: str, cwd, sitl, extra_args=(), env=None):
        env = dict(env or os.environ, MAVLINK20="1", HOME=str(cwd))  # no user ~/.mavinit.scr
        self.sitl = sitl
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master={master}", "--no-state",
             *extra_args],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            bufsize=1, cwd=str(cwd), env=env)
        self.lines: list[str] = []
        self._new: queue.Queue[str] = queue.Queue()
        self._cursor = 0
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self._new.put(line.rstrip("\n"))

    def send(self, command: str) -> None:
        self._cursor = len(self.lines)  # expect() looks at what this command printed
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float = 20.0) -> re.Match:
        """The first output line since the last command matching ``pattern``."""
        deadline = time.monotonic() + timeout_s
        rx = re.compile(pattern)
        while True:
            while self._cursor < len(self.lines):
                m = rx.search(self.lines[self._cursor])
                self._cursor += 1
                if m:
                    return m
            left = deadline - time.monotonic()
            if left <= 0 or self.proc.poll() is not None or self.sitl.poll() is not None:
                raise AssertionError(
                    f"MAVProxy printed no line matching {pattern!r} within {timeout_s} s "
                    f"(MAVProxy rc {self.proc.poll()}, SITL rc {self.sitl.poll()}); its output:\n"
                    + "\n".join(self.lines[-40:]) + f"\nSITL log:\n{log_tail(self.sitl.log_path)}")
            try:
                self.lines.append(self._new.get(timeout=min(left, 0.2)))
            except queue.Empty:
                pass

    def close(self):
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        stop_process(self.proc, signal.SIGTERM, grace_s=10.0)


class Observer:
    """pymavlink on the GCS link (udpout to the vehicle's bound port; it answers whoever spoke)."""

    def __init__(self, ports: Ports):
        self.sysid = ports.sysid
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{ports.gcs_local}",
                                               source_system=246, source_component=191)
        self._last_hb_s = 0.0

    def _ping(self):
        if time.monotonic() - self._last_hb_s > 0.5:  # keep the vehicle answering us
            self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                         mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._last_hb_s = time.monotonic()

    def heartbeat_until(self, predicate, what: str, timeout_s: float = 20.0):
        deadline, last = time.monotonic() + timeout_s, None
        while time.monotonic() < deadline:
            self._ping()
            hb = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is None or hb.get_srcSystem() != self.sysid or hb.get_srcComponent() != 1:
                continue
            last = hb
            if predicate(hb):
                return hb
        raise AssertionError(f"vehicle heartbeat: {what} not within {timeout_s} s (last {last})")

    def param(self, name: str, timeout_s: float = 10.0) -> float:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._ping()
            self.conn.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
            p = self.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if p is not None and p.param_id == name:
                return p.param_value
        raise AssertionError(f"no PARAM_VALUE for {name} within {timeout_s} s")

    def fly_until_reached(self, last_seq: int, timeout_s: float = 90.0):
        """Read until MISSION_ITEM_REACHED(last_seq); the local position (north, east, down) at
        each item reached, by seq."""
        deadline, pos, at = time.monotonic() + timeout_s, None, {}
        while time.monotonic() < deadline:
            self._ping()
            m = self.conn.recv_match(type=["LOCAL_POSITION_NED", "MISSION_ITEM_REACHED"],
                                     blocking=True, timeout=0.5)
            if m is None or m.get_srcSystem() != self.sysid:
                continue
            if m.get_type() == "LOCAL_POSITION_NED":
                pos = (m.x, m.y, m.z)
            elif pos is not None:
                at[m.seq] = pos
                if m.seq == last_seq:
                    return at
        raise AssertionError(f"MISSION_ITEM_REACHED({last_seq}) not within {timeout_s} s; "
                             f"reached {sorted(at)}")

    def close(self):
        self.conn.close()


def test_mavproxy_headless_params_arming_modes_and_waypoints(tmp_path):
    instance = free_instance(INSTANCE)
    ports = Ports(instance)
    with sitl_process(instance, tmp_path, "--lockstep", "--identity", "ardupilot") as sitl:
        obs = Observer(ports)
        mp = None
        try:
            # MAVProxy starts once the vehicle serves (as sim_vehicle.py does): a MAVProxy
            # started first sends its MAVFTP parameter request into the void and falls back to
            # PARAM_REQUEST_LIST only after its FTP timeout
            obs.heartbeat_until(lambda hb: True, "first heartbeat", timeout_s=90)
            mp = MavProxy(f"udpin:127.0.0.1:{ports.api_remote}", tmp_path, sitl)
            # GIVEN MAVProxy connected: vehicle detected, its ArduCopter mode named, params in
            mp.expect(rf"Detected vehicle {ports.sysid}:1", timeout_s=90)
            mp.expect(r"Mode LOITER")
            count = int(mp.expect(r"Received (\d+) parameters", timeout_s=60).group(1))
            assert count >= 10
            ardupilot = mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            obs.heartbeat_until(lambda hb: hb.autopilot == ardupilot
                                and hb.custom_mode == ARDUCOPTER["LOITER"], "LOITER at start")

            # WHEN one parameter is set THEN the vehicle holds the new value
            assert abs(obs.param("MPC_XY_CRUISE") - 5.0) < 1e-6
            mp.send("param set MPC_XY_CRUISE 7.5")
            deadline = time.monotonic() + 10.0
            while abs(obs.param("MPC_XY_CRUISE") - 7.5) > 1e-6:
                assert time.monotonic() < deadline, "param set did not reach the vehicle"
                time.sleep(0.2)
            mp.send("param show MPC_XY_CRUISE")  # MAVProxy's copy, from the vehicle's answer
            mp.expect(r"MPC_XY_CRUISE\s+7\.5")

            # modes by name: the list, then LOITER and GUIDED, each in the heartbeat
            mp.send("mode")
            listed = mp.expect(r"Available modes:(.*)").group(1)
            assert "LOITER" in listed and "GUIDED" in listed and "RTL" in listed
            mp.send("mode GUIDED")
            mp.expect(r"DO_SET_MODE: ACCEPTED")
            obs.heartbeat_until(lambda hb: hb.custom_mode == ARDUCOPTER["GUIDED"], "GUIDED")
            mp.expect(r"GUIDED>|Mode GUIDED")

            # arming (in GUIDED, as ArduCopter users do before a takeoff), then disarming
            mp.send("arm throttle")
            mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
            mp.expect(r"\bARMED")
            obs.heartbeat_until(lambda hb: hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                                and hb.custom_mode == ARDUCOPTER["GUIDED"], "armed in GUIDED")
            mp.send("disarm")
            mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
            obs.heartbeat_until(lambda hb: not hb.base_mode
                                & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "disarmed")
            mp.send("mode LOITER")
            mp.expect(r"DO_SET_MODE: ACCEPTED")
            obs.heartbeat_until(lambda hb: hb.custom_mode == ARDUCOPTER["LOITER"], "LOITER")

            # WHEN a QGC WPL 110 file is loaded THEN all 4 lines are sent and accepted
            wpl = tmp_path / "square.txt"
            wpl.write_text(_wpl_text())
            mp.send(f"wp load {wpl}")
            mp.expect(r"Sent all 4 waypoints")
            mp.expect(r"MISSION_ACK: TYPE_MISSION: ACCEPTED")
            # AND wp list reads the same items back (home first, then the waypoints)
            mp.send("wp list")
            mp.expect(r"Requesting 4 waypoints")
            got = []
            for _ in range(4):
                m = mp.expect(r"^\s*(\d+) (\d+) (-?[\d.]+) (-?[\d.]+) (-?[\d.]+) p1=")
                got.append((int(m.group(1)), int(m.group(2)), float(m.group(3)),
                            float(m.group(4)), float(m.group(5))))
            want = [(16, 0, HOME[0], HOME[1], HOME[2])] + [(16, 3, lat, lon, 10.0)
                                                            for lat, lon in WAYPOINTS]
            for g, w in zip(got, want):
                assert g[:2] == w[:2] and all(abs(a - b) < 1e-6 for a, b in zip(g[2:], w[2:])), \
                    (got, want)

            # WHEN armed and switched to AUTO THEN it flies the file: line 0 is home (ArduPilot's
            # convention: reached at once, not flown), then each waypoint at 10 m, within its
            # 2 m acceptance radius (+0.5 m for the 20 Hz position sampling)
            mp.send("arm throttle")
            mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
            mp.send("mode AUTO")
            mp.expect(r"DO_SET_MODE: ACCEPTED")
            at = obs.fly_until_reached(len(WAYPOINTS))
            assert sorted(at) == [0, 1, 2, 3], at
            assert math.hypot(at[0][0], at[0][1]) < 1.0  # home: where it armed
            for seq, (n, e) in enumerate(WAYPOINTS_NE_M, start=1):
                x, y, z = at[seq]
                assert math.dist((x, y, z), (n, e, -10.0)) < 2.5, (seq, at[seq])
        finally:
            if mp is not None:
                mp.close()
            obs.close()
