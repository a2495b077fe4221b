"""Helpers for end-to-end tests: start the real SITL (two processes, real UDP on loopback),
connect with pymavlink, wait on simulated time. Every started process is stopped by the
fixture that started it."""

from __future__ import annotations

import os
import socket
import time
from contextlib import contextmanager

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot.mavlink.ports import Ports  # noqa: E402

from .launch import log_tail, sitl_process  # noqa: E402


@contextmanager
def sitl(instance: int, tmp_path, *extra: str, startup_timeout_s: float = 60.0):
    """Run ``heli-sitl -I instance ...`` and yield a pymavlink connection on the API link."""
    with sitl_process(instance, tmp_path, *extra) as proc:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{Ports(instance).api_remote}",
                                          source_system=245, source_component=190)
        # a script decoding every message in Python lags a full-speed lockstep run: a deep
        # receive buffer (as gcs_tools' links have) keeps the bursts instead of dropping them
        conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        conn.sitl_log = proc.log_path  # SimWaits quotes its tail when a wait fails
        try:
            hb = conn.wait_heartbeat(timeout=startup_timeout_s)
            assert hb is not None, (f"no heartbeat within {startup_timeout_s} s\n"
                                    f"{log_tail(proc.log_path)}")
            yield conn
        finally:
            conn.close()


class SimWaits:
    """Waits measured in simulated time (the vehicle's ``time_boot_ms``), with a wall-clock
    guard that fails loudly."""

    def __init__(self, conn, wall_limit_s: float = 300.0):
        self.conn = conn
        self.wall_limit_s = wall_limit_s
        self.t_boot_ms = 0

    def recv(self, types, timeout_s: float = 10.0):
        msg = self.conn.recv_match(type=types, blocking=True, timeout=timeout_s)
        if msg is not None and hasattr(msg, "time_boot_ms"):
            self.t_boot_ms = max(self.t_boot_ms, msg.time_boot_ms)
        return msg

    def until(self, predicate, what: str, sim_timeout_s: float, types=None):
        """Read messages until ``predicate(msg)`` is true; fail after ``sim_timeout_s`` of
        simulated time (or the wall guard) saying what it waited for."""
        start_ms, wall0 = None, time.monotonic()
        while True:
            msg = self.recv(types, timeout_s=30.0)
            if msg is None:
                raise AssertionError(f"no telemetry for 30 s while waiting for {what}\n"
                                     f"{log_tail(getattr(self.conn, 'sitl_log', ''))}")
            if start_ms is None and self.t_boot_ms:
                start_ms = self.t_boot_ms
            if predicate(msg):
                return msg
            if start_ms is not None and self.t_boot_ms - start_ms > sim_timeout_s * 1e3:
                raise AssertionError(f"{what}: not within {sim_timeout_s} s of simulated time\n"
                                     f"{log_tail(getattr(self.conn, 'sitl_log', ''))}")
            if time.monotonic() - wall0 > self.wall_limit_s:
                raise AssertionError(f"{what}: not within {self.wall_limit_s} s of wall time\n"
                                     f"{log_tail(getattr(self.conn, 'sitl_log', ''))}")

    def command(self, command: int, *params: float, timeout_s: float = 20.0):
        """COMMAND_LONG, then its COMMAND_ACK, resent every 1.5 s with a growing
        ``confirmation`` as MAVSDK and MAVProxy do (a lockstep run at full speed can overrun
        this script's socket buffer, so a lost ACK is part of real life)."""
        p = list(params) + [0.0] * (7 - len(params))
        deadline = time.monotonic() + timeout_s
        confirmation = 0
        while time.monotonic() < deadline:
            self.conn.mav.command_long_send(self.conn.target_system, 1, command, confirmation,
                                            *p)
            resend_at = time.monotonic() + 1.5
            while time.monotonic() < min(resend_at, deadline):
                ack = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
                if ack is not None and ack.command == command:
                    return ack
            confirmation = min(confirmation + 1, 255)
        raise AssertionError(f"no COMMAND_ACK for command {command} within {timeout_s} s\n"
                             f"{log_tail(getattr(self.conn, 'sitl_log', ''))}")


def upload_mission(conn, items: list[tuple], timeout_s: float = 20.0):
    """Upload a mission with the MISSION_*_INT handshake; returns the MISSION_ACK. An item is
    a waypoint ``(lat, lon, relative alt)`` (acceptance radius 2 m), or any item as
    ``(frame, command, lat, lon, alt)`` ([deg], [m] in that frame)."""
    from pymavlink.dialects.v20 import common as c
    n = len(items)
    conn.mav.mission_count_send(conn.target_system, 1, n, c.MAV_MISSION_TYPE_MISSION)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                              blocking=True, timeout=2.0)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            return msg
        item = items[msg.seq]
        if len(item) == 3:
            item = (c.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, c.MAV_CMD_NAV_WAYPOINT, *item)
        frame, command, lat, lon, alt = item
        conn.mav.mission_item_int_send(
            conn.target_system, 1, msg.seq, frame, command, 1 if msg.seq == 0 else 0, 1, 0.0,
            2.0, 0.0, float("nan"), int(round(lat * 1e7)), int(round(lon * 1e7)), alt,
            c.MAV_MISSION_TYPE_MISSION)
    raise AssertionError("mission upload: no MISSION_ACK")
