"""Mission, geofence and parameter files: load, validate, save, and the MISSION_ITEM_INT conversion.

Pure file I/O and arithmetic: no sockets. The client (``gcs_tools.client``) uploads what these
functions return and saves what it downloads.

Formats
-------
* **QGC WPL 110** (``.waypoints``, what MAVProxy's ``wp save`` and Mission Planner write): line 1
  ``QGC WPL 110``, then one item per line, ``seq current frame command p1 p2 p3 p4 x y z
  autocontinue`` separated by tabs (spaces are read too, as MAVProxy reads them); ``#`` lines are
  comments. In a mission file seq 0 is **home** (lat, lon, alt AMSL), not an item. A file whose
  first line after the header is a fence command (MAV_CMD_NAV_FENCE_*, what MAVProxy's ``fence
  save`` writes) is a fence file: no home, every line is a fence item.
* **QGroundControl ``.plan``** (JSON, ``fileType`` "Plan"): mission items of type "SimpleItem"
  (``params`` = p1..p4, x, y, z; ``null`` = NaN), ``plannedHomePosition`` [lat, lon, alt], a
  ``geoFence`` of ``polygons``/``circles`` (and an optional ``breachReturn``, loaded as a
  MAV_CMD_NAV_FENCE_RETURN_POINT item in MAV_FRAME_GLOBAL_RELATIVE_ALT as QGroundControl uploads
  it) and ``rallyPoints`` (MAV_CMD_NAV_RALLY_POINT items, relative altitude).
  "ComplexItem" patterns (survey, corridor/structure scan, landing patterns) are refused: only
  QGroundControl can expand them into items. A ``.plan`` keeps no ``current`` flag and no item
  frames for fence shapes: they load as ``current=False`` and MAV_FRAME_GLOBAL (z 0).
* **Parameter files**: MAVProxy/ArduPilot ``NAME VALUE`` (or ``NAME,VALUE``) lines with ``#``
  comments, and QGroundControl's tab-separated ``sysid compid name value type`` rows.

Conventions
-----------
* ``MissionItem`` holds the fields of MISSION_ITEM_INT in file units: x/y are latitude/longitude
  [deg] in global frames, metres in local frames; z [m]. An item has no seq: its index in the list
  is its seq, **seq 0 is the first real item** (PX4's convention, as our autopilot numbers them).
  The WPL home line is converted on load and save, and so is MAV_CMD_DO_JUMP's target (param1 is a
  file line number in WPL, a ``doJumpId`` in ``.plan``, an item index in a ``MissionItem``).
* On the wire (``item_to_wire_fields``/``item_from_wire``) x/y are int32: degrees * 1e7 in global
  frames, metres * 1e4 in local frames (as MAVLink defines MISSION_ITEM_INT; QGroundControl scales
  local frames by 1e7 instead), the raw integer in MAV_FRAME_MISSION. Params and z are float32; a
  downloaded float32 becomes the shortest decimal that rounds to it, so a value written with up to
  6 significant digits (and lat/lon with up to 7 decimals) comes back exactly.
* A ``Plan`` with no home is written with a home of zeros, and a home of exactly (0, 0, 0) loads
  as ``None``.
* Every load returns a complete ``Plan`` or raises ``MissionFileError`` naming the file, line and
  field; every save validates first and writes atomically (temp file + ``os.replace``), so a file
  written here always loads again to the same items.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import struct
import tempfile
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from autopilot.mavlink.codec import dialect as d

MISSION, FENCE, RALLY = (d.MAV_MISSION_TYPE_MISSION, d.MAV_MISSION_TYPE_FENCE,
                         d.MAV_MISSION_TYPE_RALLY)

FENCE_POLYGONS = frozenset({d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                            d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION})
FENCE_CIRCLES = frozenset({d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                           d.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
FENCE_COMMANDS = FENCE_POLYGONS | FENCE_CIRCLES | {d.MAV_CMD_NAV_FENCE_RETURN_POINT}

_FRAME_NAMES = {k: e.name for k, e in d.enums["MAV_FRAME"].items()
                if "RESERVED" not in e.name and not e.name.endswith("ENUM_END")}
GLOBAL_FRAMES = frozenset(k for k, n in _FRAME_NAMES.items() if n.startswith("MAV_FRAME_GLOBAL"))
LOCAL_FRAMES = frozenset(_FRAME_NAMES) - GLOBAL_FRAMES - {d.MAV_FRAME_MISSION}

_FLT_MAX = 3.4028234663852886e38
_INT32 = (-2 ** 31, 2 ** 31 - 1)
_HOME_COMMANDS = (d.MAV_CMD_NAV_WAYPOINT, 0)  # Mission Planner has written home as command 0


# --------------------------------------------------------------------------- data


@dataclass(frozen=True)
class MissionItem:
    """One plan item: the fields of MISSION_ITEM_INT in file units (see the module docstring).

    Equality treats NaN as equal to NaN (NaN is "unset" in MAVLink params)."""

    command: int
    frame: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True
    current: bool = False

    def _key(self) -> tuple:
        return tuple("nan" if isinstance(v, float) and math.isnan(v) else v
                     for v in (getattr(self, f.name) for f in fields(self)))

    def __eq__(self, other):
        return self._key() == other._key() if isinstance(other, MissionItem) else NotImplemented

    def __hash__(self):
        return hash(self._key())


@dataclass
class Plan:
    """What a plan file holds. ``home`` = (lat [deg], lon [deg], alt AMSL [m]) or None."""

    home: tuple[float, float, float] | None = None
    mission: list[MissionItem] = field(default_factory=list)
    fence: list[MissionItem] = field(default_factory=list)
    rally: list[MissionItem] = field(default_factory=list)


class MissionFileError(ValueError):
    """A plan file that cannot be loaded: ``path``, ``line`` (1-based, or None), ``field`` (a WPL
    column name or a JSON path such as ``mission.items[2].params[4]``, or None), ``reason``."""

    def __init__(self, path, reason: str, *, line: int | None = None, field: str | None = None,
                 column: int | None = None):
        self.path, self.line, self.field, self.column, self.reason = (
            os.fspath(path), line, field, column, reason)
        where = self.path + (f":{line}" if line is not None else "")
        if field is not None:
            where += f": field '{field}'" + (f" (column {column})" if column else "")
        elif column is not None:
            where += f":{column}"
        super().__init__(f"{where}: {reason}")


class ParamFileError(ValueError):
    """A parameter file that cannot be loaded: ``path``, ``line`` (1-based), ``field`` (None for
    the whole line), ``reason``."""

    def __init__(self, path, line: int, field: str | None, reason: str):
        self.path, self.line, self.field, self.reason = os.fspath(path), line, field, reason
        super().__init__(f"{self.path}:{line}: " + (f"field '{field}': " if field else "") + reason)


# --------------------------------------------------------------------------- item checks


def _frame_kind(frame: int) -> str:
    if frame in GLOBAL_FRAMES:
        return "global"
    if frame in LOCAL_FRAMES:
        return "local"
    if frame == d.MAV_FRAME_MISSION:
        return "mission"
    raise ValueError(f"{frame!r} is not a MAV_FRAME number")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _item_problem(item: MissionItem) -> tuple[str, str] | None:
    """The first field of ``item`` that MISSION_ITEM_INT cannot carry, as (field, reason)."""
    if not _is_int(item.command) or not 0 <= item.command <= 65535:
        return "command", f"{item.command!r} is not a MAV_CMD number (0..65535)"
    if not _is_int(item.frame) or item.frame not in _FRAME_NAMES:
        return "frame", f"{item.frame!r} is not a known MAV_FRAME number"
    for name in ("param1", "param2", "param3", "param4"):
        v = getattr(item, name)
        if math.isinf(v) or abs(v) > _FLT_MAX:
            return name, (f"{v!r} does not fit a float32 param (NaN means unset; infinity is "
                          "refused)")
    kind = _frame_kind(item.frame)
    for name, what, limit in (("x", "latitude", 90.0), ("y", "longitude", 180.0)):
        v = getattr(item, name)
        if not math.isfinite(v):
            return name, (f"{v!r} is not a finite number; MISSION_ITEM_INT carries {name} as an "
                          f"int32 ({'a position' if kind != 'mission' else 'a raw integer'})")
        if kind == "global" and not -limit <= v <= limit:
            return name, f"{what} {v!r} is outside [{-limit:g}, {limit:g}] degrees"
        if kind == "mission" and not float(v).is_integer():
            return name, f"{v!r} is not an integer (in MAV_FRAME_MISSION {name} is a raw int32)"
        if kind != "global" and not _INT32[0] <= round(v * _SCALE[kind]) <= _INT32[1]:
            return name, f"{v!r} does not fit MISSION_ITEM_INT's int32 {name}"
    if kind != "mission" and not math.isfinite(item.z):
        return "z", f"{item.z!r} is not a finite number; a position needs an altitude"
    if math.isinf(item.z) or abs(item.z) > _FLT_MAX:
        return "z", f"{item.z!r} does not fit a float32"
    return None


_SCALE = {"global": 1e7, "local": 1e4, "mission": 1.0}


def _fence_problem(items: list[MissionItem]) -> tuple[int, str, str] | None:
    """The first fence item that breaks MAVLink's fence plan rules, as (index, field, reason):
    fence commands only, global frames, polygons of >= 3 consecutive vertices whose param1 is the
    vertex count, circles of radius param1 > 0."""
    i = 0
    while i < len(items):
        item = items[i]
        if item.command not in FENCE_COMMANDS:
            return i, "command", f"{item.command} is not a fence command (MAV_CMD_NAV_FENCE_*)"
        if item.frame not in GLOBAL_FRAMES:
            return i, "frame", f"{item.frame} is not a global frame; fence items are lat/lon"
        if item.command in FENCE_POLYGONS:
            n = item.param1
            if not (math.isfinite(n) and float(n).is_integer() and n >= 3):
                return i, "param1", (f"vertex count {n!r}: a fence polygon needs an integer "
                                     "count of at least 3 vertices")
            for k in range(1, int(n)):
                if (i + k >= len(items) or items[i + k].command != item.command
                        or items[i + k].param1 != n):
                    return i, "param1", (f"this polygon declares {int(n)} vertices but only {k} "
                                         "consecutive vertices follow")
            i += int(n)
            continue
        if item.command in FENCE_CIRCLES and not (math.isfinite(item.param1) and item.param1 > 0):
            return i, "param1", f"circle radius {item.param1!r} m must be > 0"
        i += 1
    return None


def _plan_problems(plan: Plan):
    """Yield (list name, index, field, reason) for every problem a save or an upload must refuse."""
    home = plan.home
    if home is not None:
        problem = _item_problem(MissionItem(d.MAV_CMD_NAV_WAYPOINT, d.MAV_FRAME_GLOBAL,
                                            x=home[0], y=home[1], z=home[2]))
        if problem:
            yield "home", None, *problem
    for name in ("mission", "fence", "rally"):
        for i, item in enumerate(getattr(plan, name)):
            problem = _item_problem(item)
            if problem:
                yield name, i, *problem
    for i, item in enumerate(plan.mission):
        if item.command == d.MAV_CMD_DO_JUMP and not _valid_index(item.param1, len(plan.mission)):
            yield "mission", i, "param1", f"DO_JUMP target {item.param1!r} is not an item index"
    fence = _fence_problem(plan.fence)
    if fence:
        yield "fence", *fence


def _valid_index(v: float, count: int) -> bool:
    return math.isfinite(v) and float(v).is_integer() and 0 <= v < count


def _check_plan(plan: Plan) -> None:
    for name, i, fld, reason in _plan_problems(plan):
        raise ValueError(f"{name}{'' if i is None else f'[{i}]'}: field '{fld}': {reason}")


# --------------------------------------------------------------------------- wire conversion


def item_to_wire_fields(item: MissionItem, seq: int, mission_type: int = MISSION) -> dict:
    """The keyword fields of MISSION_ITEM_INT for ``item`` at ``seq`` (all but target_system and
    target_component). Raises ValueError naming the field MISSION_ITEM_INT cannot carry."""
    problem = _item_problem(item)
    if problem:
        raise ValueError(f"item {seq}: field '{problem[0]}': {problem[1]}")
    scale = _SCALE[_frame_kind(item.frame)]
    return dict(seq=seq, frame=item.frame, command=item.command, current=int(bool(item.current)),
                autocontinue=int(bool(item.autocontinue)), param1=float(item.param1),
                param2=float(item.param2), param3=float(item.param3), param4=float(item.param4),
                x=round(item.x * scale), y=round(item.y * scale), z=float(item.z),
                mission_type=mission_type)


def items_to_wire(items: list[MissionItem], mission_type: int = MISSION) -> list[dict]:
    """``item_to_wire_fields`` for a whole plan of one type, checked in full before anything is
    returned (and, for a fence, the polygon/circle rules), so an upload never starts with a plan
    it cannot finish."""
    if mission_type == FENCE:
        problem = _fence_problem(items)
        if problem:
            raise ValueError(f"item {problem[0]}: field '{problem[1]}': {problem[2]}")
    return [item_to_wire_fields(item, seq, mission_type) for seq, item in enumerate(items)]


def _from_float32(v: float) -> float:
    """The shortest decimal that rounds to the float32 ``v`` (what the sender most likely wrote)."""
    return float(str(np.float32(v)))


def item_from_wire(msg) -> MissionItem:
    """A ``MissionItem`` from a MISSION_ITEM_INT (any object with its attributes)."""
    scale = _SCALE[_frame_kind(msg.frame)]
    return MissionItem(command=int(msg.command), frame=int(msg.frame),
                       param1=_from_float32(msg.param1), param2=_from_float32(msg.param2),
                       param3=_from_float32(msg.param3), param4=_from_float32(msg.param4),
                       x=msg.x / scale if scale != 1.0 else float(msg.x),
                       y=msg.y / scale if scale != 1.0 else float(msg.y),
                       z=_from_float32(msg.z), autocontinue=bool(msg.autocontinue),
                       current=bool(msg.current))


# --------------------------------------------------------------------------- shared file helpers


def _write_atomic(path, text: str) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        # mkstemp makes the file private; keep the mode of the file we replace, else rw-r--r--
        os.chmod(tmp, path.stat().st_mode & 0o777 if path.exists() else 0o644)
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _format_float(v: float) -> str:
    """``%f`` as MAVProxy writes when that is exact, else the shortest exact repr."""
    if math.isnan(v):
        return "nan"
    s = "%f" % v
    return s if float(s) == v else repr(float(v))


def _read_text(path, error) -> str:
    try:
        return Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise error(f"not a text file ({e.reason} at byte {e.start})") from None


def load_plan(path) -> Plan:
    """Load a QGC WPL 110 or a QGroundControl ``.plan`` file, chosen by its content."""
    text = _read_text(path, lambda r: MissionFileError(path, r))
    first = text.lstrip().split("\n", 1)[0].strip()
    if first.startswith("QGC WPL"):
        return _parse_wpl(path, text)
    if first.startswith("{"):
        return _parse_qgc_plan(path, text)
    if not text.strip():
        raise MissionFileError(path, "the file is empty", line=1)
    raise MissionFileError(path, f"first line {first[:40]!r} is neither 'QGC WPL 110' nor the "
                           "start of a QGroundControl .plan (JSON)", line=1)


# --------------------------------------------------------------------------- QGC WPL 110

WPL_COLUMNS = ("seq", "current", "frame", "command", "param1", "param2", "param3", "param4",
               "x", "y", "z", "autocontinue")
_WPL_INTS = {"seq", "current", "frame", "command", "autocontinue"}
_WPL_HEADER = "QGC WPL 110"


def load_waypoints(path) -> Plan:
    """Load a QGC WPL 110 file: a mission (line seq 0 = home) or a MAVProxy fence file."""
    return _parse_wpl(path, _read_text(path, lambda r: MissionFileError(path, r)))


def _parse_wpl(path, text: str) -> Plan:
    lines = text.splitlines()
    if not text.strip():
        raise MissionFileError(path, f"the file is empty; expected '{_WPL_HEADER}'", line=1)
    if lines[0].strip() != _WPL_HEADER:
        raise MissionFileError(path, f"header {lines[0].strip()!r}: only '{_WPL_HEADER}' is "
                               "supported", line=1)
    rows: list[tuple[int, dict]] = []
    for lineno, raw in enumerate(lines[1:], start=2):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        tokens = s.split()
        if len(tokens) != len(WPL_COLUMNS):
            raise MissionFileError(path, f"{len(tokens)} fields, expected 12: "
                                   + " ".join(WPL_COLUMNS), line=lineno)
        row = {}
        for col, (name, tok) in enumerate(zip(WPL_COLUMNS, tokens), start=1):
            def fail(reason, name=name, col=col):
                return MissionFileError(path, reason, line=lineno, field=name, column=col)
            if name in _WPL_INTS:
                try:
                    row[name] = int(tok)
                except ValueError:
                    raise fail(f"{tok!r} is not an integer") from None
            else:
                try:
                    row[name] = float(tok)
                except ValueError:
                    raise fail(f"{tok!r} is not a number") from None
            if name in ("current", "autocontinue") and row[name] not in (0, 1):
                raise fail(f"{tok!r} must be 0 or 1")
        if row["seq"] != len(rows):
            raise MissionFileError(path, f"seq {row['seq']} where {len(rows)} was expected "
                                   "(seq numbers count up from 0, one per line)",
                                   line=lineno, field="seq", column=1)
        rows.append((lineno, row))

    def item_of(row):
        return MissionItem(**{k: row[k] for k in WPL_COLUMNS if k != "seq"})

    def fail_at(lineno, fld, reason):
        return MissionFileError(path, reason, line=lineno, field=fld,
                                column=WPL_COLUMNS.index(fld) + 1)

    if rows and rows[0][1]["command"] in FENCE_COMMANDS:  # MAVProxy's fence file: no home line
        fence = [item_of(row) for _, row in rows]
        for (lineno, _), item in zip(rows, fence):
            problem = _item_problem(item)
            if problem:
                raise fail_at(lineno, *problem)
        problem = _fence_problem(fence)
        if problem:
            raise fail_at(rows[problem[0]][0], problem[1], problem[2])
        return Plan(home=None, fence=fence)

    home = None
    if rows:
        lineno, row = rows[0]
        if row["command"] not in _HOME_COMMANDS:
            raise fail_at(lineno, "command", f"{row['command']}: seq 0 is home and must be "
                          "MAV_CMD_NAV_WAYPOINT (16) in a QGC WPL 110 mission")
        home = (row["x"], row["y"], row["z"])
        problem = _item_problem(MissionItem(d.MAV_CMD_NAV_WAYPOINT, d.MAV_FRAME_GLOBAL,
                                            x=home[0], y=home[1], z=home[2]))
        if problem:
            raise fail_at(lineno, *problem)
        if home == (0.0, 0.0, 0.0):
            home = None
    mission = []
    for lineno, row in rows[1:]:
        item = item_of(row)
        problem = _item_problem(item)
        if problem:
            raise fail_at(lineno, *problem)
        if item.command == d.MAV_CMD_DO_JUMP:  # file: target line seq; item: target index
            if not _valid_index(item.param1 - 1, len(rows) - 1):
                raise fail_at(lineno, "param1", f"DO_JUMP target {item.param1!r} is not the seq "
                              f"of an item (1..{len(rows) - 1})")
            item = _replace(item, param1=item.param1 - 1)
        mission.append(item)
    return Plan(home=home, mission=mission)


def _replace(item: MissionItem, **changes) -> MissionItem:
    return MissionItem(**{**{f.name: getattr(item, f.name) for f in fields(item)}, **changes})


def _wpl_line(seq: int, item: MissionItem) -> str:
    floats = (item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z)
    return "\t".join([str(seq), str(int(bool(item.current))), str(item.frame), str(item.command),
                      *(_format_float(float(v)) for v in floats),
                      str(int(bool(item.autocontinue)))])


def save_waypoints(path, plan: Plan, mission_type: int = MISSION) -> None:
    """Write ``plan.mission`` (after a home line of ``plan.home``, zeros if None) or, with
    ``mission_type=FENCE``, ``plan.fence`` as MAVProxy writes a fence file. A WPL file holds one
    item list, so a plan that also has items of another type is refused (save it as ``.plan``)."""
    if mission_type not in (MISSION, FENCE):
        raise ValueError("a QGC WPL file holds a mission or a fence; save rally points as .plan")
    others = [n for n, t in (("mission", MISSION), ("fence", FENCE), ("rally", RALLY))
              if t != mission_type and getattr(plan, n)]
    if others:
        raise ValueError(f"this plan also has {' and '.join(others)} items, which a QGC WPL file "
                         "of one list would lose: save it as .plan or save each list separately")
    _check_plan(plan)
    lines = [_WPL_HEADER]
    if mission_type == FENCE:
        lines += [_wpl_line(seq, item) for seq, item in enumerate(plan.fence)]
    else:
        lat, lon, alt = plan.home if plan.home is not None else (0.0, 0.0, 0.0)
        lines.append(_wpl_line(0, MissionItem(d.MAV_CMD_NAV_WAYPOINT, d.MAV_FRAME_GLOBAL,
                                              x=lat, y=lon, z=alt, current=True)))
        for i, item in enumerate(plan.mission):
            if item.command == d.MAV_CMD_DO_JUMP:
                item = _replace(item, param1=item.param1 + 1)
            lines.append(_wpl_line(i + 1, item))
    _write_atomic(path, "\n".join(lines) + "\n")


# --------------------------------------------------------------------------- QGroundControl .plan

_PARAM_PATHS = {"param1": 0, "param2": 1, "param3": 2, "param4": 3, "x": 4, "y": 5, "z": 6}


def load_qgc_plan(path) -> Plan:
    """Load a QGroundControl ``.plan`` (mission, geofence, rally points)."""
    return _parse_qgc_plan(path, _read_text(path, lambda r: MissionFileError(path, r)))


class _Json:
    """Typed access into a parsed JSON document, every error naming its JSON path."""

    def __init__(self, path):
        self.path = path

    def fail(self, where: str, reason: str):
        return MissionFileError(self.path, reason, field=where)

    def get(self, obj: dict, key: str, where: str, kind, required: bool = True):
        here = f"{where}.{key}" if where else key
        if key not in obj:
            if required:
                raise self.fail(here, f"missing key '{key}'")
            return None
        return self.check(obj[key], here, kind)

    def check(self, value, where: str, kind):
        ok = {"object": isinstance(value, dict), "array": isinstance(value, list),
              "bool": isinstance(value, bool), "string": isinstance(value, str),
              "number": isinstance(value, (int, float)) and not isinstance(value, bool),
              "integer": _is_int(value) or (isinstance(value, float) and value.is_integer())}[kind]
        if not ok:
            article = "an" if kind[0] in "aio" else "a"
            raise self.fail(where, f"{json.dumps(value)[:40]} is not {article} {kind}")
        return int(value) if kind == "integer" else float(value) if kind == "number" else value

    def number_or_null(self, value, where: str) -> float:
        return math.nan if value is None else self.check(value, where, "number")

    def latlon(self, value, where: str, with_alt: bool) -> tuple[float, ...]:
        n = 3 if with_alt else 2
        self.check(value, where, "array")
        if len(value) != n:
            expected = "[lat, lon, alt]" if with_alt else "[lat, lon]"
            raise self.fail(where, f"{len(value)} values, expected {expected}")
        coords = tuple(self.check(v, f"{where}[{k}]", "number") for k, v in enumerate(value))
        for k, (what, limit) in enumerate((("latitude", 90.0), ("longitude", 180.0))):
            if not -limit <= coords[k] <= limit:
                raise self.fail(f"{where}[{k}]", f"{what} {coords[k]!r} is outside "
                                f"[{-limit:g}, {limit:g}] degrees")
        return coords


def _parse_qgc_plan(path, text: str) -> Plan:
    if not text.strip():
        raise MissionFileError(path, "the file is empty", line=1)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise MissionFileError(path, f"invalid JSON: {e.msg}", line=e.lineno,
                               column=e.colno) from None
    j = _Json(path)
    j.check(doc, "(top level)", "object")
    if doc.get("fileType") != "Plan":
        raise j.fail("fileType", f"{json.dumps(doc.get('fileType'))} is not \"Plan\" (a "
                     "QGroundControl plan file)")
    if j.get(doc, "version", "", "integer") != 1:
        raise j.fail("version", f"plan file version {doc['version']} is not supported (only 1)")
    mission = j.get(doc, "mission", "", "object")
    if j.get(mission, "version", "mission", "integer") != 2:
        raise j.fail("mission.version", "only mission version 2 (QGroundControl 3.2 and later)")
    home = j.latlon(j.get(mission, "plannedHomePosition", "mission", "array"),
                    "mission.plannedHomePosition", with_alt=True)
    items_json = j.get(mission, "items", "mission", "array")

    items, jump_ids = [], {}
    for i, obj in enumerate(items_json):
        where = f"mission.items[{i}]"
        j.check(obj, where, "object")
        kind = j.get(obj, "type", where, "string")
        if kind == "ComplexItem":
            raise j.fail(f"{where}.type", f"a ComplexItem ({obj.get('complexItemType', '?')}) is a "
                         "pattern only QGroundControl expands into waypoints: expand it there "
                         "(upload to a vehicle or SITL and download again) and save the plan "
                         "with SimpleItems only")
        if kind != "SimpleItem":
            raise j.fail(f"{where}.type", f"unknown item type {kind!r} (expected SimpleItem)")
        params = j.get(obj, "params", where, "array")
        if len(params) != 7:
            raise j.fail(f"{where}.params", f"{len(params)} values, expected 7 (p1..p4, x, y, z)")
        values = [j.number_or_null(v, f"{where}.params[{k}]") for k, v in enumerate(params)]
        item = MissionItem(command=j.get(obj, "command", where, "integer"),
                           frame=j.get(obj, "frame", where, "integer"),
                           param1=values[0], param2=values[1], param3=values[2], param4=values[3],
                           x=values[4], y=values[5], z=values[6],
                           autocontinue=j.get(obj, "autoContinue", where, "bool"))
        problem = _item_problem(item)
        if problem:
            fld = problem[0]
            raise j.fail(f"{where}.{fld}" if fld not in _PARAM_PATHS
                         else f"{where}.params[{_PARAM_PATHS[fld]}]", problem[1])
        jump_id = j.get(obj, "doJumpId", where, "integer", required=False)
        if jump_id is not None:
            jump_ids.setdefault(jump_id, i)
        items.append(item)
    for i, item in enumerate(items):  # DO_JUMP's param1 is the target's doJumpId in a .plan
        if item.command == d.MAV_CMD_DO_JUMP:
            if item.param1 not in jump_ids:
                raise j.fail(f"mission.items[{i}].params[0]", f"DO_JUMP target doJumpId "
                             f"{item.param1!r} is not the doJumpId of any item")
            items[i] = _replace(item, param1=float(jump_ids[item.param1]))

    fence = []
    geofence = j.get(doc, "geoFence", "", "object", required=False)
    if geofence is not None:
        if j.get(geofence, "version", "geoFence", "integer") != 2:
            raise j.fail("geoFence.version", "only geoFence version 2 (polygons and circles)")
        for i, poly in enumerate(j.get(geofence, "polygons", "geoFence", "array")):
            where = f"geoFence.polygons[{i}]"
            j.check(poly, where, "object")
            inclusion = j.get(poly, "inclusion", where, "bool")
            vertices = j.get(poly, "polygon", where, "array")
            if len(vertices) < 3:
                raise j.fail(f"{where}.polygon", f"{len(vertices)} vertices; a fence polygon "
                             "needs at least 3")
            command = (d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if inclusion
                       else d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
            for k, vertex in enumerate(vertices):
                lat, lon = j.latlon(vertex, f"{where}.polygon[{k}]", with_alt=False)
                fence.append(MissionItem(command, d.MAV_FRAME_GLOBAL, param1=float(len(vertices)),
                                         x=lat, y=lon))
        for i, circ in enumerate(j.get(geofence, "circles", "geoFence", "array")):
            where = f"geoFence.circles[{i}]"
            j.check(circ, where, "object")
            inclusion = j.get(circ, "inclusion", where, "bool")
            shape = j.get(circ, "circle", where, "object")
            lat, lon = j.latlon(j.get(shape, "center", f"{where}.circle", "array"),
                                f"{where}.circle.center", with_alt=False)
            radius = j.get(shape, "radius", f"{where}.circle", "number")
            if not (math.isfinite(radius) and radius > 0):
                raise j.fail(f"{where}.circle.radius", f"radius {radius!r} m must be > 0")
            command = (d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if inclusion
                       else d.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
            fence.append(MissionItem(command, d.MAV_FRAME_GLOBAL, param1=radius, x=lat, y=lon))
        ret = j.get(geofence, "breachReturn", "geoFence", "array", required=False)
        if ret is not None:  # QGroundControl uploads it with a relative altitude
            lat, lon, alt = j.latlon(ret, "geoFence.breachReturn", with_alt=True)
            fence.append(MissionItem(d.MAV_CMD_NAV_FENCE_RETURN_POINT,
                                     d.MAV_FRAME_GLOBAL_RELATIVE_ALT, x=lat, y=lon, z=alt))

    rally = []
    rally_json = j.get(doc, "rallyPoints", "", "object", required=False)
    if rally_json is not None:
        for k, point in enumerate(j.get(rally_json, "points", "rallyPoints", "array")):
            lat, lon, alt = j.latlon(point, f"rallyPoints.points[{k}]", with_alt=True)
            rally.append(MissionItem(d.MAV_CMD_NAV_RALLY_POINT, d.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                     x=lat, y=lon, z=alt))
    return Plan(home=None if home == (0.0, 0.0, 0.0) else home, mission=items, fence=fence,
                rally=rally)


def _json_number(v: float):
    """NaN as null (QGroundControl's convention), integral values without '.0' as QGC writes."""
    if math.isnan(v):
        return None
    return int(v) if float(v).is_integer() and abs(v) < 2 ** 53 else float(v)


def save_qgc_plan(path, plan: Plan, *, firmware_type: int = d.MAV_AUTOPILOT_GENERIC,
                  vehicle_type: int = d.MAV_TYPE_HELICOPTER, cruise_speed_m_s: float = 15.0,
                  hover_speed_m_s: float = 5.0) -> None:
    """Write ``plan`` as QGroundControl writes a ``.plan`` (sorted keys, 4-space indent), so QGC
    opens it. Fence items become polygons/circles/breachReturn (at most one return point); rally
    items become points. ``firmware_type``/``vehicle_type``/speeds are QGC's planning settings."""
    _check_plan(plan)
    returns = [it for it in plan.fence if it.command == d.MAV_CMD_NAV_FENCE_RETURN_POINT]
    if len(returns) > 1:
        raise ValueError("a .plan holds one fence return point (breachReturn); this fence has "
                         f"{len(returns)}")
    items = []
    for i, item in enumerate(plan.mission):
        p1 = item.param1 + 1 if item.command == d.MAV_CMD_DO_JUMP else item.param1
        items.append({"autoContinue": bool(item.autocontinue), "command": item.command,
                      "doJumpId": i + 1, "frame": item.frame, "type": "SimpleItem",
                      "params": [_json_number(v) for v in (p1, item.param2, item.param3,
                                                           item.param4, item.x, item.y, item.z)]})
    polygons, circles, i = [], [], 0
    while i < len(plan.fence):  # _check_plan has checked the grouping
        item = plan.fence[i]
        if item.command in FENCE_POLYGONS:
            n = int(item.param1)
            inclusion = item.command == d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            polygons.append({"inclusion": inclusion, "version": 1,
                             "polygon": [[v.x, v.y] for v in plan.fence[i:i + n]]})
            i += n
            continue
        if item.command in FENCE_CIRCLES:
            circles.append({"circle": {"center": [item.x, item.y],
                                       "radius": _json_number(item.param1)},
                            "inclusion": item.command == d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                            "version": 1})
        i += 1
    geofence = {"circles": circles, "polygons": polygons, "version": 2}
    if returns:
        geofence["breachReturn"] = [returns[0].x, returns[0].y, returns[0].z]
    home = plan.home if plan.home is not None else (0.0, 0.0, 0.0)
    doc = {
        "fileType": "Plan",
        "geoFence": geofence,
        "groundStation": "heli-sitl",
        "mission": {"cruiseSpeed": cruise_speed_m_s, "firmwareType": firmware_type,
                    "hoverSpeed": hover_speed_m_s, "items": items,
                    "plannedHomePosition": list(home), "vehicleType": vehicle_type, "version": 2},
        "rallyPoints": {"points": [[p.x, p.y, p.z] for p in plan.rally], "version": 2},
        "version": 1,
    }
    _write_atomic(path, json.dumps(doc, indent=4, sort_keys=True, allow_nan=False) + "\n")


# --------------------------------------------------------------------------- parameter files

PARAM_NAME_MAX = 16  # MAVLink param_id is char[16]
_PARAM_NAME = re.compile(r"[A-Za-z0-9_]+")


def load_params(path) -> dict[str, float]:
    """Load a parameter file: MAVProxy/ArduPilot ``NAME VALUE`` or ``NAME,VALUE`` lines (``#``
    starts a comment, ``0x`` hex values accepted), or QGroundControl's tab-separated ``sysid
    compid name value type`` rows. A name given twice is an error."""
    text = _read_text(path, lambda r: ParamFileError(path, 1, None, r))
    params: dict[str, float] = {}
    first_line: dict[str, int] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        s = raw.split("#", 1)[0].strip()
        if not s:
            continue
        tokens = s.replace(",", " ").split()
        if len(tokens) == 2:
            name, value = tokens
        elif len(tokens) == 5:  # QGroundControl: sysid compid name value type
            for fld, tok in (("sysid", tokens[0]), ("compid", tokens[1]), ("type", tokens[4])):
                if not re.fullmatch(r"\d+", tok):
                    raise ParamFileError(path, lineno, fld, f"{tok!r} is not an integer")
            name, value = tokens[2], tokens[3]
        else:
            raise ParamFileError(path, lineno, None, f"{len(tokens)} fields; expected NAME VALUE "
                                 "(or QGroundControl's sysid compid name value type)")
        if not _PARAM_NAME.fullmatch(name) or len(name) > PARAM_NAME_MAX:
            raise ParamFileError(path, lineno, "name", f"{name!r} is not a parameter name "
                                 f"(letters, digits, '_', at most {PARAM_NAME_MAX} characters)")
        try:
            number = float(int(value[2:], 16)) if value.lower().startswith("0x") else float(value)
        except ValueError:
            raise ParamFileError(path, lineno, "value", f"{value!r} is not a number") from None
        if not math.isfinite(number):
            raise ParamFileError(path, lineno, "value", f"{value!r} is not a finite number")
        if name in params:
            raise ParamFileError(path, lineno, "name", f"{name} is set again (first on line "
                                 f"{first_line[name]})")
        params[name], first_line[name] = number, lineno
    return params


def save_params(path, params: dict[str, float]) -> None:
    """Write ``NAME VALUE`` lines sorted by name, as MAVProxy's ``param save`` does (name padded
    to 16, ``%f`` values), with the exact repr where ``%f`` would round."""
    lines = []
    for name in sorted(params):
        value = params[name]
        if not _PARAM_NAME.fullmatch(name) or len(name) > PARAM_NAME_MAX:
            raise ValueError(f"{name!r} is not a parameter name (letters, digits, '_', at most "
                             f"{PARAM_NAME_MAX} characters)")
        if not math.isfinite(value):
            raise ValueError(f"{name}: {value!r} is not a finite number")
        lines.append(f"{name:<16} {_format_float(float(value))}")
    _write_atomic(path, "".join(line + "\n" for line in lines))


def _as_float32(v: float) -> float:
    try:
        return struct.unpack("<f", struct.pack("<f", v))[0]
    except OverflowError:  # beyond float32: compare as it is
        return v


def diff_params(a: dict[str, float], b: dict[str, float]
                ) -> list[tuple[str, float | None, float | None]]:
    """(name, value in a, value in b) for every name whose values differ, sorted by name; a name
    missing on one side has None there. Values equal as float32 (what PARAM_VALUE carries) are
    not differences, so a file and the vehicle it was read from agree."""
    out = []
    for name in sorted(set(a) | set(b)):
        old, new = a.get(name), b.get(name)
        if old is None or new is None or _as_float32(old) != _as_float32(new):
            out.append((name, old, new))
    return out
