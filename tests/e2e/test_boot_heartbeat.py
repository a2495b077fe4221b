"""Start-up as a ground station sees it: ``heli-sitl`` is heard at once, with a HEARTBEAT that
says MAV_STATE_BOOT, in the mode it starts in and not armed, until the autopilot has loaded its
controller; then STANDBY, never BOOT again; a request sent while it boots is
answered once it is ready, exactly once (``autopilot/boot.py``)."""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot.mavlink.codec import dialect as d  # noqa: E402
from autopilot.mavlink.modes import Mode, custom_mode  # noqa: E402
from autopilot.mavlink.ports import Ports  # noqa: E402

from .launch import free_instance, log_tail, sitl_process  # noqa: E402


def test_the_vehicle_boots_in_view_then_stands_by_and_answers_what_came_meanwhile(tmp_path):
    instance = free_instance(57)
    ports = Ports(instance)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports.api_remote}",
                                      source_system=245, source_component=190)
    try:
        with sitl_process(instance, tmp_path, "--lockstep") as proc:
            first = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=60)
            assert first is not None, log_tail(proc.log_path)
            # GIVEN the first heartbeat: the autopilot, a helicopter, booting, in the mode it
            # starts in, not armed
            assert (first.get_srcSystem(), first.get_srcComponent()) == (ports.sysid, 1)
            assert first.type == d.MAV_TYPE_HELICOPTER
            assert first.autopilot == d.MAV_AUTOPILOT_GENERIC
            assert first.system_status == d.MAV_STATE_BOOT, first
            assert first.base_mode == d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            assert first.custom_mode == custom_mode(Mode.HOLD, "generic")
            # WHEN a ground station asks for AUTOPILOT_VERSION while the vehicle boots
            conn.mav.command_long_send(ports.sysid, 1, d.MAV_CMD_REQUEST_MESSAGE, 0,
                                       d.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
            statuses, acks, version = [first.system_status], [], None
            ready_at, standby = float("inf"), None
            deadline = time.monotonic() + 180.0
            while time.monotonic() < deadline and time.monotonic() < ready_at + 3.0:
                msg = conn.recv_match(type=["HEARTBEAT", "COMMAND_ACK", "AUTOPILOT_VERSION"],
                                      blocking=True, timeout=5)
                if msg is None or msg.get_srcComponent() != 1:
                    continue
                if msg.get_type() == "HEARTBEAT":
                    if not statuses or statuses[-1] != msg.system_status:
                        statuses.append(msg.system_status)
                        if msg.system_status == d.MAV_STATE_STANDBY:
                            ready_at, standby = time.monotonic(), msg
                elif msg.get_type() == "COMMAND_ACK":
                    acks.append(msg)
                else:
                    version = msg
            # THEN it stood by once ready, in the same mode, and never booted again
            assert statuses[:2] == [d.MAV_STATE_BOOT, d.MAV_STATE_STANDBY], (
                statuses, log_tail(proc.log_path))
            assert d.MAV_STATE_BOOT not in statuses[1:], statuses
            assert standby.base_mode & d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            assert standby.custom_mode == first.custom_mode
            # AND the request from the boot was answered, once
            assert [(a.command, a.result) for a in acks] == [
                (d.MAV_CMD_REQUEST_MESSAGE, d.MAV_RESULT_ACCEPTED)], acks
            assert version is not None and version.capabilities & \
                d.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    finally:
        conn.close()
