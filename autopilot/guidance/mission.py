"""Mission items as typed records, their validation, conversion to the local NED frame, and the
sequencer that flies them. Pure: time and state are arguments.

Units at the boundary (MISSION_ITEM_INT, converted here and nowhere else): in global frames x, y
are latitude, longitude in 1e7 deg; in local frames (MAV_FRAME_LOCAL_NED) x, y are north, east in
metres times 1e4 (MAVLink's MISSION_ITEM_INT definition); z is metres (AMSL for
MAV_FRAME_GLOBAL[_INT], above home for MAV_FRAME_GLOBAL_RELATIVE_ALT[_INT], down for LOCAL_NED).
``MissionItem.from_fields(..., x_is_scaled=False)`` takes x, y already in degrees / metres
(MISSION_ITEM, float fields).

Supported mission items: NAV_WAYPOINT (param1 hold time s, param2 acceptance radius m, 0 = the
NAV_ACC_RAD parameter, param4 yaw deg, NaN = keep), NAV_LOITER_TIME (param1 loiter time s),
NAV_TAKEOFF (climb vertically to z; x, y ignored), NAV_LAND (fly to x, y, or land here when both
are 0, then LAND), NAV_RETURN_TO_LAUNCH (then RTL), DO_CHANGE_SPEED (param2 speed m/s, -1 = no
change). Fence items: polygon vertices and circles (inclusion/exclusion) and the return point are
validated and stored (not yet enforced in flight).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopilot.mavlink import frames
from autopilot.snapshot import GeoOrigin

# MAVLink numbers (common.xml), written out so this pure module does not need the codec
MAV_FRAME_GLOBAL = 0
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6

NAV_WAYPOINT = 16
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_CHANGE_SPEED = 178
FENCE_RETURN_POINT = 5000
FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004

MISSION_COMMANDS = {NAV_WAYPOINT: "NAV_WAYPOINT", NAV_LOITER_TIME: "NAV_LOITER_TIME",
                    NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH", NAV_LAND: "NAV_LAND",
                    NAV_TAKEOFF: "NAV_TAKEOFF", DO_CHANGE_SPEED: "DO_CHANGE_SPEED"}
FENCE_COMMANDS = {FENCE_RETURN_POINT: "FENCE_RETURN_POINT",
                  FENCE_POLYGON_INCLUSION: "FENCE_POLYGON_VERTEX_INCLUSION",
                  FENCE_POLYGON_EXCLUSION: "FENCE_POLYGON_VERTEX_EXCLUSION",
                  FENCE_CIRCLE_INCLUSION: "FENCE_CIRCLE_INCLUSION",
                  FENCE_CIRCLE_EXCLUSION: "FENCE_CIRCLE_EXCLUSION"}
GLOBAL_FRAMES = {MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
RELATIVE_FRAMES = {MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
POSITION_FRAMES = GLOBAL_FRAMES | {MAV_FRAME_LOCAL_NED}

# MAV_MISSION_RESULT values
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_UNSUPPORTED_FRAME = 2
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_INVALID_PARAM1 = 6  # PARAM1..4 = 6..9, PARAM5_X = 10, PARAM6_Y = 11, PARAM7 = 12
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1

MAX_RANGE_M = 20_000.0  # a SITL flight stays within the flat-earth map's accurate range
MAX_ALTITUDE_M = 10_000.0  # an item altitude beyond this is refused (a typo or junk)


@dataclass(frozen=True)
class MissionItem:
    """One item, in MAVLink's terms but SI units: x_deg_or_m is latitude [deg] (global frames)
    or north [m] (local), y_deg_or_m longitude [deg] or east [m], z_m as the frame says."""

    seq: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    x_deg_or_m: float
    y_deg_or_m: float
    z_m: float
    autocontinue: bool = True
    mission_type: int = MAV_MISSION_TYPE_MISSION

    @classmethod
    def from_fields(cls, seq, frame, command, param1, param2, param3, param4, x, y, z,
                    autocontinue=1, mission_type=MAV_MISSION_TYPE_MISSION,
                    x_is_scaled: bool = True) -> "MissionItem":
        """From MISSION_ITEM_INT fields (``x_is_scaled``: 1e7 deg / 1e4 m integers) or from
        MISSION_ITEM's float fields (``x_is_scaled=False``)."""
        frame = int(frame)
        if x_is_scaled:
            scale = 1e-7 if frame in GLOBAL_FRAMES else 1e-4
            x, y = float(x) * scale, float(y) * scale
        return cls(seq=int(seq), frame=frame, command=int(command),
                   params=(float(param1), float(param2), float(param3), float(param4)),
                   x_deg_or_m=float(x), y_deg_or_m=float(y), z_m=float(z),
                   autocontinue=bool(autocontinue), mission_type=int(mission_type))

    def int_fields(self) -> dict:
        """Back to MISSION_ITEM_INT fields (for download)."""
        scale = 1e7 if self.frame in GLOBAL_FRAMES else 1e4
        return dict(seq=self.seq, frame=self.frame, command=self.command,
                    param1=self.params[0], param2=self.params[1], param3=self.params[2],
                    param4=self.params[3], x=int(round(self.x_deg_or_m * scale)),
                    y=int(round(self.y_deg_or_m * scale)), z=self.z_m,
                    autocontinue=int(self.autocontinue), mission_type=self.mission_type)

    @property
    def name(self) -> str:
        return MISSION_COMMANDS.get(self.command) or FENCE_COMMANDS.get(self.command) \
            or f"command {self.command}"

    @property
    def has_horizontal(self) -> bool:
        """False for the 'here' convention: x = y = 0 in a global frame (lat/lon 0, 0)."""
        return not (self.frame in GLOBAL_FRAMES and self.x_deg_or_m == 0.0
                    and self.y_deg_or_m == 0.0)

    def local_ned_m(self, origin: GeoOrigin, home_ned_m) -> np.ndarray:
        """The item's position in the local NED frame [m] (NaN north/east when the item has
        no horizontal position)."""
        home = np.asarray(home_ned_m, dtype=float)
        if self.frame == MAV_FRAME_LOCAL_NED:
            return np.array([self.x_deg_or_m, self.y_deg_or_m, self.z_m])
        if self.frame in RELATIVE_FRAMES:
            down = home[2] - self.z_m
        else:
            down = origin.alt_amsl_m - self.z_m
        if not self.has_horizontal:
            return np.array([math.nan, math.nan, down])
        ned = frames.ned_from_geodetic(self.x_deg_or_m, self.y_deg_or_m, 0.0, origin.lat_deg,
                                       origin.lon_deg, 0.0)
        return np.array([float(ned[0]), float(ned[1]), down])


@dataclass(frozen=True)
class Problem:
    """Why an upload is refused: the item, the MAV_MISSION_RESULT and words."""

    seq: int
    result: int
    reason: str


def validate_items(items: list[MissionItem], mission_type: int = MAV_MISSION_TYPE_MISSION,
                   origin: GeoOrigin | None = None) -> Problem | None:
    """The first problem of a mission or fence upload, or None if it is acceptable."""
    allowed = MISSION_COMMANDS if mission_type == MAV_MISSION_TYPE_MISSION else FENCE_COMMANDS
    kind = "mission" if mission_type == MAV_MISSION_TYPE_MISSION else "fence"
    for i, it in enumerate(items):
        if it.seq != i:
            return Problem(i, MAV_MISSION_INVALID_SEQUENCE,
                           f"{kind} item {i} carries seq {it.seq}")
        if it.command not in allowed:
            return Problem(i, MAV_MISSION_UNSUPPORTED,
                           f"{kind} item {i}: {it.name} is not supported in a {kind}; "
                           f"supported: {sorted(allowed.values())}")
        if it.command == DO_CHANGE_SPEED:
            if it.frame not in POSITION_FRAMES | {MAV_FRAME_MISSION}:
                return Problem(i, MAV_MISSION_UNSUPPORTED_FRAME,
                               f"{kind} item {i}: frame {it.frame} not supported")
            speed = it.params[1]
            if not math.isfinite(speed) or (speed <= 0.0 and speed != -1.0) or speed > 50.0:
                return Problem(i, MAV_MISSION_INVALID_PARAM1 + 1,
                               f"mission item {i}: DO_CHANGE_SPEED speed {speed} m/s must be "
                               f"in (0, 50] or -1 (no change)")
            continue
        if it.command == NAV_RETURN_TO_LAUNCH:
            continue
        if it.frame not in POSITION_FRAMES:
            return Problem(i, MAV_MISSION_UNSUPPORTED_FRAME,
                           f"{kind} item {i}: frame {it.frame} not supported; use "
                           f"GLOBAL_RELATIVE_ALT_INT (6), GLOBAL_INT (5) or LOCAL_NED (1)")
        if it.frame in GLOBAL_FRAMES:
            if not (math.isfinite(it.x_deg_or_m) and -90.0 <= it.x_deg_or_m <= 90.0):
                return Problem(i, MAV_MISSION_INVALID_PARAM1 + 4,
                               f"{kind} item {i}: latitude {it.x_deg_or_m} deg out of range")
            if not (math.isfinite(it.y_deg_or_m) and -180.0 <= it.y_deg_or_m <= 180.0):
                return Problem(i, MAV_MISSION_INVALID_PARAM1 + 5,
                               f"{kind} item {i}: longitude {it.y_deg_or_m} deg out of range")
        elif not (math.isfinite(it.x_deg_or_m) and math.isfinite(it.y_deg_or_m)):
            return Problem(i, MAV_MISSION_INVALID_PARAM1 + 4,
                           f"{kind} item {i}: non-finite local position")
        if not math.isfinite(it.z_m):
            return Problem(i, MAV_MISSION_INVALID_PARAM1 + 6,
                           f"{kind} item {i}: non-finite altitude {it.z_m}")
        if abs(it.z_m) > MAX_ALTITUDE_M:
            return Problem(i, MAV_MISSION_INVALID_PARAM1 + 6,
                           f"{kind} item {i}: altitude {it.z_m:g} m beyond "
                           f"+-{MAX_ALTITUDE_M:g} m")
        if origin is not None and it.has_horizontal and it.command not in (NAV_TAKEOFF,):
            ned = it.local_ned_m(origin, np.zeros(3))
            dist = float(np.hypot(ned[0], ned[1]))
            if dist > MAX_RANGE_M:
                return Problem(i, MAV_MISSION_INVALID_PARAM1 + 4,
                               f"{kind} item {i} is {dist / 1000:.1f} km from the origin; "
                               f"limit {MAX_RANGE_M / 1000:.0f} km")
        p1, p2 = it.params[0], it.params[1]
        if it.command in (NAV_WAYPOINT, NAV_LOITER_TIME) and not (math.isfinite(p1) and p1 >= 0):
            return Problem(i, MAV_MISSION_INVALID_PARAM1,
                           f"mission item {i}: {it.name} time {p1} s must be >= 0")
        if it.command == NAV_WAYPOINT and not (math.isfinite(p2) and p2 >= 0):
            return Problem(i, MAV_MISSION_INVALID_PARAM1 + 1,
                           f"mission item {i}: acceptance radius {p2} m must be >= 0")
        if it.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION) and not (
                math.isfinite(p1) and p1 > 0):
            return Problem(i, MAV_MISSION_INVALID_PARAM1,
                           f"fence item {i}: circle radius {p1} m must be > 0")
        if it.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION) and not (
                math.isfinite(p1) and p1 >= 3 and p1 == int(p1)):
            return Problem(i, MAV_MISSION_INVALID_PARAM1,
                           f"fence item {i}: polygon vertex count {p1} must be an integer >= 3")
    return None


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
    if not items or items[0].mission_type != MAV_MISSION_TYPE_MISSION:
        return list(items)
    noop = MissionItem(seq=items[0].seq, frame=MAV_FRAME_MISSION, command=DO_CHANGE_SPEED,
                       params=(0.0, -1.0, -1.0, 0.0), x_deg_or_m=0.0, y_deg_or_m=0.0, z_m=0.0)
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
        p = it.local_ned_m(self.origin, self._home)
        if it.command == NAV_TAKEOFF or np.isnan(p[0]):
            p[:2] = self._pos_at_item[:2]
        if it.command == NAV_LAND:
            p[2] = self._pos_at_item[2]  # fly there at the current height, then LAND descends
        yaw = it.params[3] if it.command == NAV_WAYPOINT else math.nan
        return Leg(p, self.speed_mps, None if not math.isfinite(yaw) else math.radians(yaw))

    def step(self, t_s: float, pos_ned_m, vel_ned_mps) -> SequencerStep:
        pos = np.asarray(pos_ned_m, dtype=float)
        out = SequencerStep(leg=None)
        for _ in range(len(self.items) + 1):  # instantaneous items chain within one step
            if self.done:
                last = self.items[self.last_seq] if self.items else None
                out.finished = ("LAND" if last is not None and last.command == NAV_LAND else
                                "RTL" if last is not None and last.command == NAV_RETURN_TO_LAUNCH
                                else "HOLD")
                out.leg = self._leg
                return out
            it = self.items[self.current]
            if it.command == DO_CHANGE_SPEED:
                if it.params[1] > 0:
                    self.speed_mps = it.params[1]
                    if self._leg is not None:
                        self._leg.speed_mps = self.speed_mps
                self._advance(out, pos)
                continue
            if it.command == NAV_RETURN_TO_LAUNCH:
                out.reached.append(it.seq)
                self.current = self.last_seq + 1  # RTL ends the mission
                continue
            if self._leg is None:
                self._leg = self._leg_for(it, pos)
            leg = self._leg
            if it.command == NAV_TAKEOFF:
                arrived = abs(pos[2] - leg.pos_ned_m[2]) < self.takeoff_tol_m
            else:
                radius = it.params[1] if it.command == NAV_WAYPOINT and it.params[1] > 0 \
                    else self.acc_rad_m
                arrived = float(np.linalg.norm(pos - leg.pos_ned_m)) < radius
            if arrived and self._arrived_at_s is None:
                self._arrived_at_s = t_s
            if self._arrived_at_s is None:
                out.leg = leg
                return out
            wait_s = it.params[0] if it.command in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
            if it.command == NAV_LAND:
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
