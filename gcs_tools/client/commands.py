"""MAVLink's command service for one vehicle: COMMAND_LONG / COMMAND_INT resent until their
COMMAND_ACK (retries on wall time, as the service defines them), a refusal raised with its
MAV_RESULT and STATUSTEXT reason, and the commands a script flies with (arm, modes, takeoff,
land, return, go-to) and HOME_POSITION, which the local-frame go-to and waits need. A mixin of
``Vehicle``: it uses the connection's ``send``, ``subscribe``, ``mav`` and ``identity``.
"""

from __future__ import annotations

import math
import time
from typing import Sequence

import numpy as np

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.conventions import ARM_FORCE_MAGIC
from autopilot.mavlink.frames import geodetic_from_ned
from autopilot.mavlink.modes import Mode, custom_mode

from ..messages import enum_name, join_statustext, parse_mode
from .results import CommandAck, CommandRefused, Home, VehicleTimeout


class Commands:
    """Commands and their acknowledgements."""

    def command_long(self, command: int, *params: float, timeout_s: float = 10.0,
                     resend_s: float = 1.0, check: bool = True) -> CommandAck:
        """COMMAND_LONG and its COMMAND_ACK, resent with a growing ``confirmation`` until
        answered (MAVLink's command service). Raises ``CommandRefused`` unless ACCEPTED
        (with ``check``); IN_PROGRESS keeps waiting for the final ACK."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        return self._command(command, lambda conf: self.mav.command_long_encode(
            self.sysid, self.compid, command, conf, *p), timeout_s, resend_s, check)

    def command_int(self, command: int, frame: int, *, params: Sequence[float] = (),
                    x: int = 0, y: int = 0, z: float = 0.0, timeout_s: float = 10.0,
                    check: bool = True) -> CommandAck:
        """COMMAND_INT (no confirmation field: resent as is) and its COMMAND_ACK."""
        p = [float(v) for v in params] + [0.0] * (4 - len(params))
        return self._command(command, lambda conf: self.mav.command_int_encode(
            self.sysid, self.compid, frame, command, 0, 0, *p, int(x), int(y), float(z)),
            timeout_s, 1.0, check)

    def _command(self, command, build, timeout_s, resend_s, check) -> CommandAck:
        with self.subscribe(["COMMAND_ACK", "STATUSTEXT"]) as sub:
            deadline = time.monotonic() + timeout_s
            confirmation, reasons = 0, []
            while time.monotonic() < deadline:
                self.send(build(confirmation))
                resend_at = min(time.monotonic() + resend_s, deadline)
                for msg in sub.until(lambda: resend_at):  # (IN_PROGRESS moves it)
                    if msg.get_type() == "STATUSTEXT":
                        reasons.append(msg)
                        continue
                    if msg.command != command:
                        continue
                    if msg.result == d.MAV_RESULT_IN_PROGRESS:
                        resend_at = deadline  # the final ACK follows; do not resend
                        continue
                    ack = CommandAck(command, msg.result, msg.progress, msg.result_param2)
                    if check and msg.result != d.MAV_RESULT_ACCEPTED:
                        # the reason is sent right with the ACK; give it a moment to arrive
                        late = sub.get(0.3)
                        while late is not None:
                            if late.get_type() == "STATUSTEXT":
                                reasons.append(late)
                            late = sub.get(0.05)
                        raise CommandRefused(command, msg.result, join_statustext(reasons))
                    return ack
                confirmation = min(confirmation + 1, 255)
        raise VehicleTimeout(f"no COMMAND_ACK for {enum_name('MAV_CMD', command)} from system "
                             f"{self.sysid} within {timeout_s:g} s")

    def request_message(self, message_id: int, *params: float) -> CommandAck:
        return self.command_long(d.MAV_CMD_REQUEST_MESSAGE, message_id, *params)

    def set_message_interval(self, message_id: int, rate_hz: float) -> CommandAck:
        """Stream ``message_id`` at ``rate_hz`` (0: off; negative: back to the default)."""
        interval = -1.0 if rate_hz == 0 else (0.0 if rate_hz < 0 else 1e6 / rate_hz)
        return self.command_long(d.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval)

    def home(self, timeout_s: float = 10.0) -> Home:
        """HOME_POSITION (asked for with MAV_CMD_GET_HOME_POSITION if none came yet)."""
        h = self.latest("HOME_POSITION")
        if h is None:
            with self.subscribe("HOME_POSITION") as sub:
                self.request_message(d.MAVLINK_MSG_ID_HOME_POSITION)
                h = sub.get(timeout_s)
            if h is None:
                raise VehicleTimeout(f"no HOME_POSITION from system {self.sysid} within "
                                     f"{timeout_s:g} s")
        return Home(h.latitude * 1e-7, h.longitude * 1e-7, h.altitude * 1e-3, (h.x, h.y, h.z))

    def arm(self, force: bool = False) -> CommandAck:
        return self._arm_disarm(1, force)

    def disarm(self, force: bool = False) -> CommandAck:
        return self._arm_disarm(0, force)

    def _arm_disarm(self, arm: int, force: bool) -> CommandAck:
        return self.command_long(d.MAV_CMD_COMPONENT_ARM_DISARM, arm,
                                 ARM_FORCE_MAGIC if force else 0)

    def set_mode(self, mode: Mode | str, wait: bool = True) -> CommandAck:
        """MAV_CMD_DO_SET_MODE in the vehicle's custom_mode layout; with ``wait``, until the
        heartbeat shows the mode."""
        m = parse_mode(mode)
        custom = custom_mode(m, self.identity)
        if self.identity == "ardupilot":
            ack = self.command_long(d.MAV_CMD_DO_SET_MODE, d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                    custom)
        else:
            ack = self.command_long(d.MAV_CMD_DO_SET_MODE, d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                    (custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
        if wait:
            self.wait_mode(m, sim_timeout_s=None, timeout_s=10.0)
        return ack

    def takeoff(self, alt_m: float | None = None) -> CommandAck:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m`` above home (None: the vehicle's MIS_TAKEOFF_ALT)."""
        return self.command_long(d.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6,
                                 math.nan if alt_m is None else alt_m)

    def land(self) -> CommandAck:
        return self.command_long(d.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan,
                                 math.nan)

    def return_to_launch(self) -> CommandAck:
        return self.command_long(d.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def hold(self) -> CommandAck:
        return self.set_mode(Mode.HOLD)

    def goto_global(self, lat_deg: float, lon_deg: float, alt_rel_m: float,
                    yaw_deg: float | None = None, speed_mps: float | None = None) -> CommandAck:
        """MAV_CMD_DO_REPOSITION (COMMAND_INT, altitude relative to home)."""
        return self.command_int(
            d.MAV_CMD_DO_REPOSITION, d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            params=[-1.0 if speed_mps is None else speed_mps,
                    d.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0,
                    math.nan if yaw_deg is None else yaw_deg],
            x=int(round(lat_deg * 1e7)), y=int(round(lon_deg * 1e7)), z=alt_rel_m)

    def goto_local(self, north_m: float, east_m: float, down_m: float,
                   yaw_deg: float | None = None, speed_mps: float | None = None) -> CommandAck:
        """Go to a point of the local NED frame: converted to latitude/longitude around the
        frame's origin (from HOME_POSITION) and sent as DO_REPOSITION."""
        home = self.home()
        lat0, lon0, alt0 = home.origin()
        lat, lon, _ = geodetic_from_ned(np.array([north_m, east_m, down_m]), lat0, lon0, alt0)
        return self.goto_global(float(lat), float(lon), home.pos_ned_m[2] - down_m,
                                yaw_deg, speed_mps)
