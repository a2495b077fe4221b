"""Mission flight: the plan's items in the local NED frame, the checks a valid plan may still
fail on this vehicle (flyability), and the sequencer that flies them. Pure: time and state are
arguments.

The items are ``autopilot.mavlink.mission_plan.MissionItem`` (MISSION_ITEM_INT's fields and
units, the one item type of every process) and whether a plan is valid is decided there
(``plan_problem``: commands, frames, parameter ranges, fence polygons), once for the server, the
guidance and the ground tools. This module adds only what a valid plan may still not be
flyable for (``flight_problem``): a position beyond ``MAX_ALTITUDE_M`` or farther than
``MAX_RANGE_M`` from the origin (the flat-earth map's accurate range). ``validate_items`` is
both, for callers that hand the vehicle a plan without the server (in-process runs).

How the items are flown: NAV_WAYPOINT (param1 hold time s, param2 acceptance radius m, 0 or
NaN = the NAV_ACC_RAD parameter, param4 yaw deg, NaN = keep), NAV_LOITER_TIME (param1 loiter
time s), NAV_TAKEOFF (climb vertically to z; x, y ignored), NAV_LAND (fly to x, y, or land here
when both are 0, then LAND), NAV_RETURN_TO_LAUNCH (then RTL), DO_CHANGE_SPEED (param2: a speed
in m/s; -1 keeps the current speed, -2 returns to the cruise speed MPC_XY_CRUISE). Fence items
become ``geofence.Fence`` shapes (the return point is stored, not a shape).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopilot.mavlink import frames
from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.mission_plan import (
    FENCE, GLOBAL_FRAMES, MISSION, POSITION_FRAMES, RELATIVE_FRAMES, SPEED_DEFAULT, MissionItem,
    Problem, plan_problem)
from autopilot.snapshot import GeoOrigin

__all__ = ["FENCE", "MISSION", "MissionItem", "Problem", "MAX_RANGE_M", "MAX_ALTITUDE_M",
           "local_ned_m", "has_horizontal", "flight_problem", "validate_items",
           "with_home_item_skipped", "Leg", "SequencerStep", "MissionSequencer"]

MAX_RANGE_M = 20_000.0  # a SITL flight stays within the flat-earth map's accurate range
MAX_ALTITUDE_M = 10_000.0  # an item altitude beyond this is refused (a typo or junk)


def has_horizontal(item: MissionItem) -> bool:
    """False for the 'here' convention: x = y = 0 in a global frame (lat/lon 0, 0)."""
    return not (item.frame in GLOBAL_FRAMES and item.x == 0 and item.y == 0)


def local_ned_m(item: MissionItem, origin: GeoOrigin, home_ned_m) -> np.ndarray:
    """The item's position in the local NED frame [m] (NaN north/east when the item has no
    horizontal position)."""
    home = np.asarray(home_ned_m, dtype=float)
    if item.frame == d.MAV_FRAME_LOCAL_NED:
        return np.array([item.x_deg_or_m, item.y_deg_or_m, item.z])
    down = (home[2] if item.frame in RELATIVE_FRAMES else origin.alt_amsl_m) - item.z
    if not has_horizontal(item):
        return np.array([math.nan, math.nan, down])
    ned = frames.ned_from_geodetic(item.x_deg_or_m, item.y_deg_or_m, 0.0, origin.lat_deg,
                                   origin.lon_deg, 0.0)
    return np.array([float(ned[0]), float(ned[1]), down])


def flight_problem(items, origin: GeoOrigin | None = None) -> Problem | None:
    """The first item of a valid plan this vehicle cannot fly to: an altitude beyond
    +-``MAX_ALTITUDE_M``, a horizontal position farther than ``MAX_RANGE_M`` from ``origin``
    (not checked without one)."""
    for it in items:
        if not (it.located and it.frame in POSITION_FRAMES):
            continue
        if abs(it.z) > MAX_ALTITUDE_M:
            return Problem(it.seq, d.MAV_MISSION_INVALID_PARAM7, "z",
                           f"altitude {it.z:g} m beyond +-{MAX_ALTITUDE_M:g} m")
        if origin is not None and has_horizontal(it) and it.command != d.MAV_CMD_NAV_TAKEOFF:
            ned = local_ned_m(it, origin, np.zeros(3))
            dist = float(np.hypot(ned[0], ned[1]))
            if dist > MAX_RANGE_M:
                return Problem(it.seq, d.MAV_MISSION_INVALID_PARAM5_X, "x",
                               f"{dist / 1000:.1f} km from the origin; limit "
                               f"{MAX_RANGE_M / 1000:.0f} km")
    return None


def validate_items(items, mission_type: int = MISSION,
                   origin: GeoOrigin | None = None) -> Problem | None:
    """The first problem of a mission or fence plan: the plan rules (``mission_plan``), then
    flyability; None if the vehicle can take it."""
    return plan_problem(items, mission_type) or flight_problem(items, origin)


@dataclass
class Leg:
    """What the sequencer asks of the guidance now: fly to ``pos_ned_m`` (NaN north/east =
    stay where you are horizontally), at ``speed_mps`` (None = cruise), facing ``yaw_rad``."""

    pos_ned_m: np.ndarray
    speed_mps: float | None
    yaw_rad: float | None


@dataclass
class SequencerStep:
    leg: Leg | None
    reached: list[int] = field(default_factory=list)
    finished: str | None = None   # None while flying; "HOLD", "LAND" or "RTL" at the end


def with_home_item_skipped(items: list[MissionItem]) -> list[MissionItem]:
    """ArduPilot's convention (the ArduPilot identity, and QGC WPL files as MAVProxy sends
    them): seq 0 is home. It stays in the stored plan (a download returns it) but is not flown:
    the sequencer gets a no-op in its place (DO_CHANGE_SPEED without a change), so every other
    item keeps its seq for MISSION_CURRENT and MISSION_ITEM_REACHED."""
    if not items or items[0].mission_type != MISSION:
        return list(items)
    noop = MissionItem(seq=items[0].seq, frame=d.MAV_FRAME_MISSION,
                       command=d.MAV_CMD_DO_CHANGE_SPEED, param2=-1.0, param3=-1.0)
    return [noop] + list(items[1:])


class MissionSequencer:
    """Steps through a validated mission: acceptance radius, hold/loiter times, speed changes.

    ``step(t_s, pos_ned_m, speed_mps)`` returns the leg to fly now, the items reached since the
    last call (for MISSION_ITEM_REACHED) and, once the last item is done, what to do next. Item
    positions are converted once per item with the origin and the home position.
    """

    def __init__(self, items: list[MissionItem], origin: GeoOrigin, acc_rad_m: float,
                 takeoff_tol_m: float = 1.0):
        self.items = list(items)
        self.origin = origin
        self.acc_rad_m = acc_rad_m
        self.takeoff_tol_m = takeoff_tol_m
        self.current = 0
        self.speed_mps: float | None = None
        self._arrived_at_s: float | None = None
        self._leg: Leg | None = None
        self._home = np.zeros(3)
        self.last_seq = len(self.items) - 1

    def start(self, seq: int, home_ned_m, pos_ned_m, last: int | None = None) -> None:
        self.current = int(seq)
        self.last_seq = len(self.items) - 1 if last is None or last < 0 else min(
            int(last), len(self.items) - 1)
        self._home = np.asarray(home_ned_m, dtype=float).copy()
        self._arrived_at_s = None
        self._leg = None
        self._pos_at_item = np.asarray(pos_ned_m, dtype=float).copy()

    @property
    def done(self) -> bool:
        return self.current > self.last_seq

    def _leg_for(self, it: MissionItem, pos_ned_m: np.ndarray) -> Leg:
        p = local_ned_m(it, self.origin, self._home)
        if it.command == d.MAV_CMD_NAV_TAKEOFF or np.isnan(p[0]):
            p[:2] = self._pos_at_item[:2]
        if it.command == d.MAV_CMD_NAV_LAND:
            p[2] = self._pos_at_item[2]  # fly there at the current height, then LAND descends
        yaw = it.param4 if it.command == d.MAV_CMD_NAV_WAYPOINT else math.nan
        return Leg(p, self.speed_mps, None if not math.isfinite(yaw) else math.radians(yaw))

    def step(self, t_s: float, pos_ned_m, vel_ned_mps) -> SequencerStep:
        pos = np.asarray(pos_ned_m, dtype=float)
        out = SequencerStep(leg=None)
        for _ in range(len(self.items) + 1):  # instantaneous items chain within one step
            if self.done:
                last = self.items[self.last_seq] if self.items else None
                out.finished = (
                    "LAND" if last is not None and last.command == d.MAV_CMD_NAV_LAND else
                    "RTL" if last is not None and last.command == d.MAV_CMD_NAV_RETURN_TO_LAUNCH
                    else "HOLD")
                out.leg = self._leg
                return out
            it = self.items[self.current]
            if it.command == d.MAV_CMD_DO_CHANGE_SPEED:
                if it.param2 > 0 or it.param2 == SPEED_DEFAULT:  # -1 (no change) keeps it
                    self.speed_mps = it.param2 if it.param2 > 0 else None
                    if self._leg is not None:
                        self._leg.speed_mps = self.speed_mps
                self._advance(out, pos)
                continue
            if it.command == d.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                out.reached.append(it.seq)
                self.current = self.last_seq + 1  # RTL ends the mission
                continue
            if self._leg is None:
                self._leg = self._leg_for(it, pos)
            leg = self._leg
            if it.command == d.MAV_CMD_NAV_TAKEOFF:
                arrived = abs(pos[2] - leg.pos_ned_m[2]) < self.takeoff_tol_m
            else:
                radius = it.param2 if it.command == d.MAV_CMD_NAV_WAYPOINT and it.param2 > 0 \
                    else self.acc_rad_m
                arrived = float(np.linalg.norm(pos - leg.pos_ned_m)) < radius
            if arrived and self._arrived_at_s is None:
                self._arrived_at_s = t_s
            if self._arrived_at_s is None:
                out.leg = leg
                return out
            wait_s = it.param1 if it.command in (d.MAV_CMD_NAV_WAYPOINT,
                                                 d.MAV_CMD_NAV_LOITER_TIME) else 0.0
            if it.command == d.MAV_CMD_NAV_LAND:
                out.reached.append(it.seq)
                self.current = self.last_seq + 1  # the LAND mode takes over
                continue
            if t_s - self._arrived_at_s < wait_s:
                out.leg = leg
                return out
            self._advance(out, pos)
        out.leg = self._leg
        return out

    def _advance(self, out: SequencerStep, pos: np.ndarray) -> None:
        out.reached.append(self.items[self.current].seq)
        self.current += 1
        self._arrived_at_s = None
        self._pos_at_item = self._leg.pos_ned_m.copy() if self._leg is not None else pos.copy()
        if np.isnan(self._pos_at_item[0]):
            self._pos_at_item[:2] = pos[:2]
        self._leg = None
