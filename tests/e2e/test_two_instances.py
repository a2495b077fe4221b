"""Two SITL instances at once (``heli-sitl -I 90`` and ``-I 91``, lockstep, real UDP on
loopback): a ground station on the shared GCS port 14550 sees both system ids (91 and 92); each
API link carries only its own vehicle; commanding one to take off leaves the other on the
ground, disarmed."""

from __future__ import annotations

import math
import time
from contextlib import ExitStack

from pymavlink.dialects.v20 import common as c

from autopilot.mavlink.ports import Ports

from .sitl import SimWaits, mavutil, sitl

A, B = 90, 91


def _sender(msg) -> int:
    """The system id of a message; pymavlink's common dialect leaves the project dialect's
    messages UNKNOWN_<id> without a parsed header, so read it from the raw frame (byte 5 of a
    MAVLink 2 header)."""
    if msg.get_type().startswith("UNKNOWN_"):
        b = msg.data[5]
        return b if isinstance(b, int) else int(b, 16)
    return msg.get_srcSystem()


def test_two_instances_fly_at_once_without_interfering(tmp_path):
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{Ports(A).gcs_remote}",
                                     source_system=255, source_component=190)
    with ExitStack() as stack:
        stack.callback(gcs.close)
        # GIVEN two instances, each with its own API link
        for name in ("a", "b"):
            (tmp_path / name).mkdir()
        conn_a = stack.enter_context(sitl(A, tmp_path / "a", "--lockstep"))
        conn_b = stack.enter_context(sitl(B, tmp_path / "b", "--lockstep"))
        # THEN the shared GCS port hears both system ids (other engineers' instances may
        # also be talking to 14550: only these two are looked for)
        heard, deadline = set(), time.monotonic() + 30
        while heard != {A + 1, B + 1} and time.monotonic() < deadline:
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
            if hb is not None and hb.get_srcSystem() in (A + 1, B + 1):
                heard.add(hb.get_srcSystem())
        assert heard == {A + 1, B + 1}, f"GCS port heard only {heard}"

        # WHEN A is armed and takes off
        wa, wb = SimWaits(conn_a), SimWaits(conn_b)
        for w in (wa, wb):
            w.until(lambda m: m.onboard_control_sensors_health & c.MAV_SYS_STATUS_PREARM_CHECK,
                    "pre-arm checks passed", sim_timeout_s=30, types="SYS_STATUS")
        assert wa.command(c.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == c.MAV_RESULT_ACCEPTED
        ack = wa.command(c.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 10.0)
        assert ack.result == c.MAV_RESULT_ACCEPTED
        wa.until(lambda m: m.z < -5.0, "A climbs through 5 m", sim_timeout_s=40,
                 types="LOCAL_POSITION_NED")

        # THEN B is still disarmed on the ground, and each API link carried only its vehicle
        for conn, own in ((conn_a, A + 1), (conn_b, B + 1)):
            senders = set()
            for _ in range(200):
                m = conn.recv_match(blocking=True, timeout=5)
                assert m is not None, "API link went quiet"
                if m.get_type() == "BAD_DATA":
                    continue  # pymavlink's record of bytes it could not parse: no sender
                senders.add(_sender(m))
            assert senders == {own}, f"API link of sysid {own} carried {senders}"
        hb = wb.until(lambda m: m.get_srcSystem() == B + 1, "B heartbeat", sim_timeout_s=30,
                      types="HEARTBEAT")
        assert not hb.base_mode & c.MAV_MODE_FLAG_SAFETY_ARMED
        for _ in range(20):
            m = wb.recv("LOCAL_POSITION_NED")
            assert abs(m.z) < 0.1 and math.hypot(m.vx, m.vy) < 0.1, m
        ext = wb.recv("EXTENDED_SYS_STATE")
        assert ext.landed_state == c.MAV_LANDED_STATE_ON_GROUND
        # AND A is still flying (its climb was not an artefact of the moment we looked)
        m = wa.recv("LOCAL_POSITION_NED")
        assert m.z < -5.0, m
