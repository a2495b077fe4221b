"""The vehicle's side of a link's machines: its rows of the command table (MAV_CMD -> what the
vehicle is asked to do) and the mission server's callbacks into it (``plan_callbacks``).

``commands.CommandDispatcher`` is the protocol machine (decode, declared ranges, finiteness of
the parameters, ACKs, retries, the protocol-level requests) and knows no vehicle;
``register_vehicle_commands`` adds the handlers that turn a decoded ``Command`` into a call of
the vehicle's public command methods (each returns ``(MAV_RESULT, reason)``). What is MAVLink's
is converted here, once: the force magic of ARM_DISARM (``conventions.ARM_FORCE_MAGIC``), the
identity's mode numbers (DO_SET_MODE: ArduCopter's custom modes or PX4's main/sub modes;
ArduCopter's GUIDED is OFFBOARD entered without setpoints), and DO_REPOSITION's geodetic
position, altitude frame and unset fields (``reposition_target``). Pure: no clock, no socket.

Conventions (checklist item 9):

* COMPONENT_ARM_DISARM: p1 1 arm / 0 disarm; p2 = ARM_FORCE_MAGIC forces (despite the pre-arm
  checks; disarming in the air).
* NAV_TAKEOFF: p7 the altitude above home [m] (ArduPilot's and MAVSDK's generic convention);
  unset (NaN, as MAVSDK sends for PX4) means MIS_TAKEOFF_ALT.
* DO_REPOSITION (COMMAND_INT only): x/y lat/lon [degE7] (unset: keep the horizontal
  position), z the altitude [m], AMSL or, in a GLOBAL_RELATIVE_ALT frame, above home (unset:
  keep the height); p1 the ground speed [m/s] (<= 0 or unset: the cruise speed); p4 the yaw
  [rad] as PX4 and MAVSDK's goto_location send it (checklist item 9; unset: keep the heading).
* MISSION_START: p1 the first item (unset 0), p2 the last (unset or negative: to the end).
* Plans (``plan_callbacks``, the mission server's calls into the vehicle): an uploaded plan
  the vehicle cannot fly is refused (``mission_commands.plan_problem``); a new fence or
  mission replaces the vehicle's (``Vehicle.set_fence`` / ``set_mission``; a refusal is also
  sent as a STATUSTEXT). In the ArduPilot identity seq 0 of a mission is home
  (``mission.with_home_item_skipped``: stored, not flown); the generic identity flies seq 0
  (PX4's convention).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..mavlink.codec import dialect as d
from ..mavlink.conventions import ARM_FORCE_MAGIC
from ..mavlink.frames import ned_from_geodetic
from ..mavlink.modes import Mode, mode_from_custom, mode_from_px4_main_sub, mode_from_standard
from ..guidance import mission as msn
from ..guidance.mission_commands import plan_problem
from ..guidance.modes import make_mode
from ..snapshot import GeoOrigin
from .commands import Command, CommandDispatcher

DEG_E7 = 1e-7  # COMMAND_INT x/y in global frames: degrees * 1e7
TAKEOFF_P7_RANGE_M = (-1000.0, 10000.0)  # declared range of NAV_TAKEOFF's altitude (the
# vehicle refuses what it cannot fly with a reason of its own)
_RELATIVE_ALT_FRAMES = (d.MAV_FRAME_GLOBAL_RELATIVE_ALT, d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


def reposition_target(c: Command, origin: GeoOrigin, home_down_m: float
                      ) -> tuple[np.ndarray, float | None, float | None]:
    """``(pos_ned_m, yaw_rad, speed_mps)`` of a DO_REPOSITION (see the module docstring): NaN
    components keep the current value; yaw None keeps the heading, speed None is the
    cruise speed. ``home_down_m`` is home's down coordinate (relative-altitude frames)."""
    if c.x is None or c.y is None:
        ned = np.array([math.nan, math.nan, math.nan])
    else:
        ned = ned_from_geodetic(c.x * DEG_E7, c.y * DEG_E7, 0.0, origin.lat_deg,
                                origin.lon_deg, 0.0)
    if c.p7 is None:
        ned[2] = math.nan
    elif c.frame in _RELATIVE_ALT_FRAMES:
        ned[2] = home_down_m - c.p7
    else:
        ned[2] = origin.alt_amsl_m - c.p7
    speed = c.p1 if c.p1 is not None and c.p1 > 0 else None
    return ned, c.p4, speed


def mode_of_set_mode(c: Command, identity: str):
    """The ``(Mode, prepared mode object or None)`` a DO_SET_MODE asks for in ``identity``'s
    numbering, or ``(None, reason)``."""
    if c.p1 is None or not int(c.p1) & d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None, "DO_SET_MODE: only custom modes are supported"
    if identity == "ardupilot":
        mode = mode_from_custom(int(c.p2 or 0), "ardupilot")
    else:
        mode = mode_from_px4_main_sub(int(c.p2 or 0), int(c.p3 or 0))
    if mode is None:
        return None, f"DO_SET_MODE: no mode {c.p2}/{c.p3} in the mode table"
    if identity == "ardupilot" and mode is Mode.OFFBOARD:
        # ArduCopter's GUIDED: accepted without setpoints, holds until they come
        return mode, make_mode(Mode.OFFBOARD, guided=True)
    return mode, None


def register_vehicle_commands(dispatcher: CommandDispatcher, vehicle, identity: str,
                              set_mission_current: Callable) -> None:
    """Add the vehicle's commands to ``dispatcher`` (one link's table); ``vehicle`` is the
    ``Vehicle`` (its public command methods), ``identity`` "generic" or "ardupilot",
    ``set_mission_current`` the link's DO_SET_MISSION_CURRENT handler (the mission server's)."""
    v, reg = vehicle, dispatcher.register

    def arm(now_s: float, c: Command):
        force = c.p2 is not None and int(c.p2) == ARM_FORCE_MAGIC
        return v.arm(force) if c.p1 == 1 else v.disarm(force)

    def set_mode(now_s: float, c: Command):
        mode, obj = mode_of_set_mode(c, identity)
        if mode is None:
            return d.MAV_RESULT_DENIED, obj
        return v.set_mode(mode, obj)

    def set_standard_mode(now_s: float, c: Command):
        mode = mode_from_standard(int(c.p1 or 0))
        if mode is None:
            return d.MAV_RESULT_DENIED, f"standard mode {c.p1} is not offered"
        return v.set_mode(mode)

    def reposition(now_s: float, c: Command):
        return v.reposition(*reposition_target(c, v.origin, float(v.home_ned_m[2])))

    def mission_start(now_s: float, c: Command):
        first = int(c.p1) if c.p1 is not None else 0
        last = int(c.p2) if c.p2 is not None and c.p2 >= 0 else -1
        return v.mission_start(first, last)

    reg(d.MAV_CMD_COMPONENT_ARM_DISARM, arm, {"p1": (0, 1)})
    reg(d.MAV_CMD_NAV_TAKEOFF, lambda now_s, c: v.takeoff(c.p7), {"p7": TAKEOFF_P7_RANGE_M})
    reg(d.MAV_CMD_NAV_LAND, lambda now_s, c: v.land())
    reg(d.MAV_CMD_NAV_RETURN_TO_LAUNCH, lambda now_s, c: v.return_to_launch())
    reg(d.MAV_CMD_DO_SET_MODE, set_mode)
    reg(d.MAV_CMD_DO_SET_STANDARD_MODE, set_standard_mode)
    reg(d.MAV_CMD_DO_REPOSITION, reposition, forms=("int",))
    reg(d.MAV_CMD_MISSION_START, mission_start)
    reg(d.MAV_CMD_DO_SET_MISSION_CURRENT, set_mission_current)


def plan_callbacks(vehicle, identity: str, warn: Callable[[str], None]) -> dict:
    """The ``MissionServer`` callbacks of one link into ``vehicle`` (its public methods):
    ``vehicle_check``, ``on_change`` and ``set_current`` (see the module docstring); ``warn``
    sends a refusal's words as a STATUSTEXT."""
    v = vehicle

    def vehicle_check(mission_type: int, items) -> str:
        return plan_problem(mission_type, items, v.origin, v.has_position, v.model_name)

    def on_change(mission_type: int, items) -> None:
        items = list(items)
        if mission_type == msn.FENCE:
            result, reason = v.set_fence(items)
        else:
            if identity == "ardupilot":  # ArduPilot's convention: seq 0 is home
                items = msn.with_home_item_skipped(items)
            result, reason = v.set_mission(items)
        if result != d.MAV_RESULT_ACCEPTED:
            warn(reason)

    def set_current(seq: int, reset: bool) -> str:
        result, reason = v.set_mission_current(seq)
        return "" if result == d.MAV_RESULT_ACCEPTED else reason

    return {"vehicle_check": vehicle_check, "on_change": on_change, "set_current": set_current}
