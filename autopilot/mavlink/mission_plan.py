"""The mission plan as MAVLink carries it, in one place: the item (``MissionItem``, the fields of
MISSION_ITEM_INT in that message's units), the commands and frames each plan type supports
(mission, fence, rally), and the rules a plan must satisfy, each refusal with the
MAV_MISSION_RESULT a ground station shows (``validate_item``, ``validate_plan``).

Who uses it: the autopilot's mission server checks every upload with it; its guidance flies
what it accepts and adds only what a valid plan may still not be flyable for (distances,
altitude; ``autopilot.guidance.mission``); the ground tools (``gcs_tools``) check a plan with
it before they upload, so all three refuse the same items for the same reason. Every MAVLink
number here comes from the generated dialect (``codec``).

Units (MISSION_ITEM_INT, MAVLink common.xml): ``x``, ``y`` are int32: latitude, longitude in
degrees * 1e7 in the global frames (MAV_FRAME_GLOBAL*), north, east in metres * 1e4 in local
frames, a raw integer in MAV_FRAME_MISSION; ``z`` [m] is AMSL in GLOBAL[_INT], above home in
GLOBAL_RELATIVE_ALT[_INT], down in LOCAL_NED; param1..4 are float32 and NaN means unset.
``MissionItem.at`` builds an item from degrees or metres, ``x_deg_or_m``/``y_deg_or_m`` read
them back. Seq 0 is the first real item (PX4's convention; home is not an item).

What MISSION_ITEM_INT can carry (``carriage_problem``; the mission of a ground file is held to
this only, since a file may be meant for another autopilot; its fence and rally lists also to
their plan rules):

| check | result |
|---|---|
| command outside 0..65535 / frame not a MAV_FRAME | UNSUPPORTED / UNSUPPORTED_FRAME |
| param1..4 infinite or beyond float32 | INVALID_PARAM1..4 |
| x / y beyond int32 | INVALID_PARAM5_X / 6_Y |
| x / y outside latitude / longitude (global frame, item with a location) | 5_X / 6_Y |
| z infinite, or NaN where the item has a location | INVALID_PARAM7 |

What this autopilot accepts (``validate_item``, ``validate_plan``), on top of that:

| check | result |
|---|---|
| item of another mission type / item whose seq is not its index | INVALID / INVALID_SEQUENCE |
| command not in the plan type's set (``COMMANDS``) | UNSUPPORTED |
| frame not one of ``frames_for`` the command | UNSUPPORTED_FRAME |
| a command's parameter out of its range (below) | INVALID_PARAM1..4 / 7 |
| fence polygon: not ``param1`` consecutive vertices of one command | INVALID_PARAM1 |

Mission commands: NAV_WAYPOINT (p1 hold [s] >= 0, p2 acceptance radius [m] >= 0, NaN = unset,
p4 yaw [deg]), NAV_LOITER_TIME (p1 time [s] >= 0, required), NAV_RETURN_TO_LAUNCH, NAV_LAND,
NAV_TAKEOFF (climbs: z > 0 above home in relative frames, z < 0 in LOCAL_NED), DO_CHANGE_SPEED
(p1 a SPEED_TYPE or NaN, p2 as below). Frames: the four global ones without terrain (GLOBAL,
GLOBAL_INT, GLOBAL_RELATIVE_ALT, GLOBAL_RELATIVE_ALT_INT; the deprecated float ones are what QGC
WPL files and MAVProxy send) and LOCAL_NED; commands without a location also MAV_FRAME_MISSION.
Fence commands (global frames): the return point, polygon vertices (p1 vertex count, an integer
>= 3) and circles (p1 radius [m] > 0), inclusion and exclusion. Rally: NAV_RALLY_POINT.

DO_CHANGE_SPEED's speed (param2, m/s): MAVLink defines -1 as "no change" and -2 as "return to the
vehicle's default speed" (common.xml, minValue -2). Accepted: -1, -2 and (0, SPEED_MAX_MPS].
Refused: 0, any other negative value, NaN, and faster speeds. 0 and NaN are refused because the
two reference autopilots read them in opposite ways: ArduCopter (ModeAuto::do_change_speed)
changes nothing for a speed <= 0, PX4 (Navigator, VEHICLE_CMD_DO_CHANGE_SPEED) goes back to its
default cruise speed for a speed <= 0; a plan whose meaning depends on the autopilot is refused
with a reason that names -1 and -2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from numbers import Integral, Real

from .codec import dialect as d
from .conventions import SPEED_MAX_MPS

MISSION, FENCE, RALLY = (d.MAV_MISSION_TYPE_MISSION, d.MAV_MISSION_TYPE_FENCE,
                         d.MAV_MISSION_TYPE_RALLY)
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}

# -- frames -------------------------------------------------------------------------------------
_FRAME_NAMES = {k: e.name for k, e in d.enums["MAV_FRAME"].items()
                if "RESERVED" not in e.name and not e.name.endswith("ENUM_END")}
KNOWN_FRAMES = frozenset(_FRAME_NAMES)
_DEGE7_FRAMES = frozenset(k for k, n in _FRAME_NAMES.items() if n.startswith("MAV_FRAME_GLOBAL"))
GLOBAL_FRAMES = frozenset({d.MAV_FRAME_GLOBAL, d.MAV_FRAME_GLOBAL_INT,
                           d.MAV_FRAME_GLOBAL_RELATIVE_ALT, d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
"""The global frames this autopilot flies (no terrain frames: it has no terrain data)."""
RELATIVE_FRAMES = frozenset({d.MAV_FRAME_GLOBAL_RELATIVE_ALT, d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
POSITION_FRAMES = GLOBAL_FRAMES | {d.MAV_FRAME_LOCAL_NED}

# -- commands -----------------------------------------------------------------------------------
MISSION_COMMANDS = frozenset({
    d.MAV_CMD_NAV_WAYPOINT, d.MAV_CMD_NAV_LOITER_TIME, d.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    d.MAV_CMD_NAV_LAND, d.MAV_CMD_NAV_TAKEOFF, d.MAV_CMD_DO_CHANGE_SPEED})
FENCE_POLYGONS = frozenset({d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                            d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION})
FENCE_CIRCLES = frozenset({d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                           d.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
FENCE_INCLUSIONS = frozenset({d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                              d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION})
FENCE_COMMANDS = FENCE_POLYGONS | FENCE_CIRCLES | {d.MAV_CMD_NAV_FENCE_RETURN_POINT}
RALLY_COMMANDS = frozenset({d.MAV_CMD_NAV_RALLY_POINT})
COMMANDS = {MISSION: MISSION_COMMANDS, FENCE: FENCE_COMMANDS, RALLY: RALLY_COMMANDS}

SPEED_TYPES = frozenset(k for k, e in d.enums["SPEED_TYPE"].items()
                        if not e.name.endswith("ENUM_END"))
SPEED_NO_CHANGE = -1.0  # DO_CHANGE_SPEED param2 (common.xml): keep the current speed
SPEED_DEFAULT = -2.0    # ... return to the vehicle's default speed

_INVALID_PARAM = (d.MAV_MISSION_INVALID_PARAM1, d.MAV_MISSION_INVALID_PARAM2,
                  d.MAV_MISSION_INVALID_PARAM3, d.MAV_MISSION_INVALID_PARAM4)
_PARAMS = ("param1", "param2", "param3", "param4")
_FLT_MAX = 3.4028234663852886e38
_INT32 = (-2 ** 31, 2 ** 31 - 1)


def command_name(command: int) -> str:
    entry = d.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command}"


def frame_name(frame: int) -> str:
    return _FRAME_NAMES[frame].removeprefix("MAV_FRAME_") if frame in _FRAME_NAMES \
        else f"frame {frame}"


def has_location(command: int) -> bool:
    """MAVLink's ``hasLocation`` of the command (x, y, z are a position); True if unknown."""
    entry = d.enums["MAV_CMD"].get(command)
    return True if entry is None else bool(entry.has_location)


def frames_for(mission_type: int, command: int) -> frozenset:
    """The frames an item of ``command`` may use in a plan of ``mission_type``."""
    if mission_type != MISSION:
        return GLOBAL_FRAMES
    return POSITION_FRAMES if has_location(command) else POSITION_FRAMES | {d.MAV_FRAME_MISSION}


def xy_scale(frame: int) -> float:
    """MISSION_ITEM_INT's x, y per degree (global frames) or per metre (local), 1 in
    MAV_FRAME_MISSION. PlanError if ``frame`` is no MAV_FRAME."""
    if frame in _DEGE7_FRAMES:
        return 1e7
    if frame == d.MAV_FRAME_MISSION:
        return 1.0
    if frame in KNOWN_FRAMES:
        return 1e4
    raise PlanError(Problem(0, d.MAV_MISSION_UNSUPPORTED_FRAME, "frame",
                            f"{frame!r} is not a known MAV_FRAME number"))


# -- the item -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Problem:
    """Why an item or a plan is refused: the item's seq, the MAV_MISSION_RESULT, the
    MISSION_ITEM_INT field at fault and ``detail`` in words; ``reason`` says all of it."""

    seq: int
    result: int
    field: str
    detail: str

    @property
    def reason(self) -> str:
        return f"item {self.seq}: field '{self.field}': {self.detail}"


class PlanError(ValueError):
    """An item that cannot be built or a plan that is refused; ``problem`` says why."""

    def __init__(self, problem: Problem):
        self.problem = problem
        super().__init__(problem.reason)


_INT_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type")


@dataclass(frozen=True, kw_only=True, eq=False)
class MissionItem:
    """One plan item: the fields of MISSION_ITEM_INT in its units (module docstring). Integers
    and floats are checked and normalised on construction; equality treats NaN as equal to
    NaN (an unset param)."""

    command: int
    frame: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    seq: int = 0
    current: int = 0
    autocontinue: int = 1
    mission_type: int = MISSION

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in _INT_FIELDS:
                if not isinstance(v, Integral):
                    raise TypeError(f"MissionItem.{f.name} must be an integer, got {v!r} (x, y "
                                    "are MISSION_ITEM_INT's degE7 or m * 1e4: MissionItem.at "
                                    "takes degrees or metres)")
                object.__setattr__(self, f.name, int(v))
            else:
                if isinstance(v, bool) or not isinstance(v, Real):
                    raise TypeError(f"MissionItem.{f.name} must be a number, got {v!r}")
                object.__setattr__(self, f.name, float(v))

    @classmethod
    def at(cls, command: int, frame: int, x_deg_or_m: float = 0.0, y_deg_or_m: float = 0.0,
           **other) -> "MissionItem":
        """An item with x, y given in degrees (global frames) or metres (local frames), rounded
        to MISSION_ITEM_INT's integers. PlanError naming the field if they cannot be carried."""
        scale = xy_scale(frame)
        seq = other.get("seq", 0)
        return cls(command=command, frame=frame, x=_scaled("x", x_deg_or_m, scale, seq),
                   y=_scaled("y", y_deg_or_m, scale, seq), **other)

    @classmethod
    def from_msg(cls, msg) -> "MissionItem":
        """From a decoded MISSION_ITEM_INT."""
        return cls(**{f.name: getattr(msg, f.name) for f in fields(cls)
                      if f.name != "mission_type"},
                   mission_type=getattr(msg, "mission_type", MISSION) or MISSION)

    def wire_fields(self) -> dict:
        """MISSION_ITEM_INT's fields but the targets, as keywords."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def to_msg(self, target_system: int, target_component: int):
        return d.MAVLink_mission_item_int_message(
            target_system=target_system, target_component=target_component,
            **self.wire_fields())

    @property
    def x_deg_or_m(self) -> float:
        """x as latitude [deg] in global frames, north [m] in local frames."""
        return self.x / xy_scale(self.frame)

    @property
    def y_deg_or_m(self) -> float:
        return self.y / xy_scale(self.frame)

    @property
    def located(self) -> bool:
        """x, y, z are a position: the command has a location and the frame is not MISSION."""
        return self.frame != d.MAV_FRAME_MISSION and has_location(self.command)

    def _key(self) -> tuple:
        return tuple("nan" if isinstance(v, float) and math.isnan(v) else v
                     for v in (getattr(self, f.name) for f in fields(self)))

    def __eq__(self, other):
        return self._key() == other._key() if isinstance(other, MissionItem) else NotImplemented

    def __hash__(self):
        return hash(self._key())


def _scaled(name: str, v: float, scale: float, seq: int) -> int:
    result = d.MAV_MISSION_INVALID_PARAM5_X if name == "x" else d.MAV_MISSION_INVALID_PARAM6_Y
    what = "a raw integer" if scale == 1.0 else "a position"
    if isinstance(v, bool) or not isinstance(v, Real) or not math.isfinite(v):
        raise PlanError(Problem(seq, result, name, f"{v!r} is not a finite number; "
                                f"MISSION_ITEM_INT carries {name} as an int32 ({what})"))
    if scale == 1.0 and not float(v).is_integer():
        raise PlanError(Problem(seq, result, name, f"{v!r} is not an integer (in "
                                f"MAV_FRAME_MISSION {name} is a raw int32)"))
    n = round(v * scale)
    if not _INT32[0] <= n <= _INT32[1]:
        raise PlanError(Problem(seq, result, name,
                                f"{v!r} does not fit MISSION_ITEM_INT's int32 {name}"))
    return n


# -- what MISSION_ITEM_INT can carry ------------------------------------------------------------
def carriage_problem(item: MissionItem) -> Problem | None:
    """The first field of ``item`` that MISSION_ITEM_INT cannot carry, whatever the command."""
    if not 0 <= item.command <= 0xFFFF:
        return Problem(item.seq, d.MAV_MISSION_UNSUPPORTED, "command",
                       f"{item.command} is not a MAV_CMD number (0..65535)")
    if item.frame not in KNOWN_FRAMES:
        return Problem(item.seq, d.MAV_MISSION_UNSUPPORTED_FRAME, "frame",
                       f"{item.frame} is not a known MAV_FRAME number")
    return _values_problem(item)


def _values_problem(item: MissionItem) -> Problem | None:
    s = item.seq
    for i, name in enumerate(_PARAMS):
        v = getattr(item, name)
        if math.isinf(v) or abs(v) > _FLT_MAX:
            return Problem(s, _INVALID_PARAM[i], name, f"{v!r} does not fit a float32 param "
                           "(NaN means unset; infinity is refused)")
    located = item.located
    for name, what, limit, result in (("x", "latitude", 90, d.MAV_MISSION_INVALID_PARAM5_X),
                                      ("y", "longitude", 180, d.MAV_MISSION_INVALID_PARAM6_Y)):
        v = getattr(item, name)
        if not _INT32[0] <= v <= _INT32[1]:
            return Problem(s, result, name, f"{v} does not fit MISSION_ITEM_INT's int32 {name}")
        if located and item.frame in _DEGE7_FRAMES and abs(v) > limit * 10_000_000:
            return Problem(s, result, name, f"{what} {v / 1e7!r} is outside [{-limit}, {limit}] "
                           "degrees")
    if math.isinf(item.z) or abs(item.z) > _FLT_MAX:
        return Problem(s, d.MAV_MISSION_INVALID_PARAM7, "z", f"{item.z!r} does not fit a float32")
    if located and math.isnan(item.z):
        return Problem(s, d.MAV_MISSION_INVALID_PARAM7, "z",
                       "nan is not a finite number; a position needs an altitude")
    return None


# -- what this autopilot accepts ----------------------------------------------------------------
def item_problem(item: MissionItem, mission_type: int | None = None) -> Problem | None:
    """The first rule ``item`` breaks in a plan of ``mission_type`` (default: its own)."""
    t = item.mission_type if mission_type is None else mission_type
    s, c = item.seq, item.command
    kind = TYPE_NAMES.get(t, f"type {t}")
    if item.mission_type != t:
        return Problem(s, d.MAV_MISSION_INVALID, "mission_type",
                       f"an item of mission type {item.mission_type} in a {kind} plan")
    if t not in COMMANDS:
        return Problem(s, d.MAV_MISSION_UNSUPPORTED, "mission_type",
                       f"mission type {t} is not a plan type (0 mission, 1 fence, 2 rally)")
    if c not in COMMANDS[t]:
        names = ", ".join(sorted(command_name(k) for k in COMMANDS[t]))
        return Problem(s, d.MAV_MISSION_UNSUPPORTED, "command",
                       f"{command_name(c)} is not supported in a {kind}; supported: {names}")
    allowed = frames_for(t, c)
    if item.frame not in allowed:
        names = ", ".join(sorted(frame_name(f) for f in allowed))
        return Problem(s, d.MAV_MISSION_UNSUPPORTED_FRAME, "frame",
                       f"{frame_name(item.frame)} is not supported for {command_name(c)}; "
                       f"use {names}")
    return _values_problem(item) or _COMMAND_RULES.get(c, _no_rule)(item)


def validate_item(item: MissionItem, mission_type: int | None = None) -> tuple[int, str]:
    """(MAV_MISSION_RESULT, reason) of one item; (ACCEPTED, "") if valid."""
    p = item_problem(item, mission_type)
    return (d.MAV_MISSION_ACCEPTED, "") if p is None else (p.result, p.reason)


def plan_problem(items, mission_type: int) -> Problem | None:
    """The first rule a whole plan breaks, item by item: the item's own rules, seq = index, and
    (fence) a polygon's vertices consecutive and as many as each vertex's param1 says."""
    polygon_end = 0
    for i, it in enumerate(items):
        if it.seq != i:
            return Problem(i, d.MAV_MISSION_INVALID_SEQUENCE, "seq",
                           f"item {i} carries seq {it.seq}")
        p = item_problem(it, mission_type)
        if p is not None:
            return p
        if mission_type == FENCE and it.command in FENCE_POLYGONS and i >= polygon_end:
            p = _polygon_problem(items, i)
            if p is not None:
                return p
            polygon_end = i + int(it.param1)
    return None


def validate_plan(items, mission_type: int) -> tuple[int, str]:
    """(MAV_MISSION_RESULT, reason) of a whole plan; (ACCEPTED, "") if valid."""
    p = plan_problem(items, mission_type)
    return (d.MAV_MISSION_ACCEPTED, "") if p is None else (p.result, p.reason)


def _polygon_problem(items, first: int) -> Problem | None:
    """The polygon whose first vertex is ``items[first]``: its ``param1`` vertices follow."""
    it = items[first]
    n = int(it.param1)
    for k in range(1, n):
        nxt = items[first + k] if first + k < len(items) else None
        if nxt is None or nxt.command != it.command or nxt.param1 != it.param1:
            return Problem(it.seq, d.MAV_MISSION_INVALID_PARAM1, "param1",
                           f"this polygon declares {n} vertices but only {k} consecutive "
                           "vertices follow")
    return None


def speed_problem(speed_mps: float) -> str:
    """Why ``speed_mps`` is no DO_CHANGE_SPEED speed ("" if it is one; module docstring)."""
    if speed_mps in (SPEED_NO_CHANGE, SPEED_DEFAULT) or 0.0 < speed_mps <= SPEED_MAX_MPS:
        return ""
    return (f"speed {speed_mps:g} m/s: give a speed in (0, {SPEED_MAX_MPS:g}] m/s, "
            f"{SPEED_NO_CHANGE:g} (no change) or {SPEED_DEFAULT:g} (default speed)")


def _bad(item: MissionItem, i: int, detail: str) -> Problem:
    return Problem(item.seq, _INVALID_PARAM[i - 1], f"param{i}", detail)


def _waypoint(it: MissionItem) -> Problem | None:
    if it.param1 < 0:
        return _bad(it, 1, f"hold time {it.param1:g} s must be >= 0")
    if it.param2 < 0:
        return _bad(it, 2, f"acceptance radius {it.param2:g} m must be >= 0")
    return None


def _loiter_time(it: MissionItem) -> Problem | None:
    if not it.param1 >= 0:  # NaN fails too: a loiter needs its time
        return _bad(it, 1, f"loiter time {it.param1:g} s must be set and >= 0")
    return None


def _takeoff(it: MissionItem) -> Problem | None:
    climbs = (it.z > 0 if it.frame in RELATIVE_FRAMES else
              it.z < 0 if it.frame == d.MAV_FRAME_LOCAL_NED else True)
    if not climbs:
        return Problem(it.seq, d.MAV_MISSION_INVALID_PARAM7, "z",
                       f"takeoff altitude {it.z:g} m must be above home")
    return None


def _change_speed(it: MissionItem) -> Problem | None:
    if not math.isnan(it.param1) and it.param1 not in SPEED_TYPES:
        return _bad(it, 1, f"speed type {it.param1:g} is not a SPEED_TYPE "
                    f"({min(SPEED_TYPES)}..{max(SPEED_TYPES)})")
    why = speed_problem(it.param2)
    return _bad(it, 2, why) if why else None


def _polygon_vertex(it: MissionItem) -> Problem | None:
    if not (it.param1 >= 3 and it.param1 == int(it.param1)):
        return _bad(it, 1, f"{it.param1:g} vertices; a fence polygon needs at least 3 "
                    "(param1 is the vertex count, an integer)")
    return None


def _circle(it: MissionItem) -> Problem | None:
    if not it.param1 > 0:
        return _bad(it, 1, f"circle radius {it.param1:g} m must be > 0")
    return None


def _no_rule(it: MissionItem) -> None:
    return None


_COMMAND_RULES = {
    d.MAV_CMD_NAV_WAYPOINT: _waypoint, d.MAV_CMD_NAV_LOITER_TIME: _loiter_time,
    d.MAV_CMD_NAV_TAKEOFF: _takeoff, d.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    **{c: _polygon_vertex for c in FENCE_POLYGONS}, **{c: _circle for c in FENCE_CIRCLES},
}
