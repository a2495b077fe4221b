"""Mission, geofence and rally plan files: load, validate, save, and the MISSION_ITEM_INT conversion.

Pure file I/O and arithmetic: no sockets. The client (``gcs_tools.client``) uploads what these
functions return and saves what it downloads. Parameter files are ``param_files.py``; the text
reading, the atomic writer and the float format both use are ``text_files.py``. Longer than
500 lines (about 610) because the two plan formats share the ``Plan``, the item checks, the
wire conversion and the error type, and each format's loader names the line or JSON path of
every field it refuses.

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
  frames for fence shapes: they load as ``current=0`` and MAV_FRAME_GLOBAL (z 0).

Conventions
-----------
* Items are ``autopilot.mavlink.mission_plan.MissionItem`` (the autopilot's published item, the
  fields of MISSION_ITEM_INT in its units: x/y are degE7 in global frames, metres * 1e4 in local
  frames, the raw integer in MAV_FRAME_MISSION). Files hold degrees and metres: they are
  converted on load (``MissionItem.at``) and save (``x_deg_or_m``/``y_deg_or_m``), so a
  latitude keeps 7 decimals (1 cm), a local position 4 (0.1 mm). In a ``Plan`` an item's index
  is its seq, **seq 0 is the first real item** (PX4's convention, as our autopilot numbers
  them); loaded items carry that seq and their list's mission type. The WPL home line is
  converted on load and save, and so is MAV_CMD_DO_JUMP's target (param1 is a file line number
  in WPL, a ``doJumpId`` in ``.plan``, an item index in a ``Plan``).
* What a file may hold is what MISSION_ITEM_INT can carry (``mission_plan.carriage_problem``;
  fences and rally points also the plan rules of their type), since a file may be meant for
  another autopilot; an upload (``items_to_wire``) is checked against the autopilot's whole
  rule set (``mission_plan.plan_problem``) before anything is sent, so it is refused here for
  the reason the vehicle would give. A downloaded float32 param or z becomes the shortest
  decimal that rounds to it, so a value written with up to 6 significant digits comes back
  exactly.
* A ``Plan`` with no home is written with a home of zeros, and a home of exactly (0, 0, 0) loads
  as ``None``.
* Every load returns a complete ``Plan`` or raises ``MissionFileError`` naming the file, line and
  field; every save validates first and writes atomically (temp file + ``os.replace``), so a file
  written here always loads again to the same items.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace

import numpy as np

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.mission_plan import (
    FENCE, FENCE_CIRCLES, FENCE_COMMANDS, FENCE_INCLUSIONS, FENCE_POLYGONS, MISSION, RALLY,
    MissionItem, PlanError, carriage_problem, plan_problem)

from gcs_tools.text_files import format_float, read_text, write_atomic

__all__ = ["FENCE", "MISSION", "RALLY", "MissionItem", "PlanError", "Plan", "MissionFileError",
           "load_plan", "load_waypoints", "save_waypoints", "load_qgc_plan", "save_qgc_plan",
           "item_to_wire_fields", "items_to_wire", "item_from_wire"]

_HOME_COMMANDS = (d.MAV_CMD_NAV_WAYPOINT, 0)  # Mission Planner has written home as command 0
_LISTS = (("mission", MISSION), ("fence", FENCE), ("rally", RALLY))


# --------------------------------------------------------------------------- data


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


# --------------------------------------------------------------------------- item checks


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _file_item(fail, command: int, frame: int, x: float, y: float, **other) -> MissionItem:
    """``MissionItem.at`` for a file's degrees/metres, held to what MISSION_ITEM_INT carries;
    ``fail(field, reason)`` makes the loader's error."""
    try:
        item = MissionItem.at(command, frame, x, y, **other)
    except PlanError as e:
        raise fail(e.problem.field, e.problem.detail) from None
    problem = carriage_problem(item)
    if problem:
        raise fail(problem.field, problem.detail)
    return item


def _home_item(home) -> MissionItem:
    return MissionItem.at(d.MAV_CMD_NAV_WAYPOINT, d.MAV_FRAME_GLOBAL, home[0], home[1],
                          z=home[2])


def _numbered(items, mission_type: int) -> list[MissionItem]:
    """The items as a plan of ``mission_type`` sends them: seq = index, the plan's type."""
    return [it if (it.seq, it.mission_type) == (seq, mission_type)
            else replace(it, seq=seq, mission_type=mission_type) for seq, it in enumerate(items)]


def _valid_index(v: float, count: int) -> bool:
    return math.isfinite(v) and float(v).is_integer() and 0 <= v < count


def _plan_problems(plan: Plan):
    """Yield (list name, index, field, reason) for every problem a save must refuse."""
    if plan.home is not None:
        try:
            problem = carriage_problem(_home_item(plan.home))
        except PlanError as e:
            problem = e.problem
        if problem:
            yield "home", None, problem.field, problem.detail
    for name, mission_type in _LISTS:
        items = _numbered(getattr(plan, name), mission_type)
        for item in items:
            problem = carriage_problem(item)
            if problem:
                yield name, item.seq, problem.field, problem.detail
        if mission_type != MISSION:  # fences and rally points: their plan rules too
            problem = plan_problem(items, mission_type)
            if problem:
                yield name, problem.seq, problem.field, problem.detail
    for i, item in enumerate(plan.mission):
        if item.command == d.MAV_CMD_DO_JUMP and not _valid_index(item.param1, len(plan.mission)):
            yield "mission", i, "param1", f"DO_JUMP target {item.param1!r} is not an item index"


def _check_plan(plan: Plan) -> None:
    for name, i, fld, reason in _plan_problems(plan):
        raise ValueError(f"{name}{'' if i is None else f'[{i}]'}: field '{fld}': {reason}")


# --------------------------------------------------------------------------- wire conversion


def item_to_wire_fields(item: MissionItem, seq: int, mission_type: int = MISSION) -> dict:
    """The keyword fields of MISSION_ITEM_INT for ``item`` at ``seq`` (all but target_system and
    target_component). PlanError naming the field MISSION_ITEM_INT cannot carry."""
    item = replace(item, seq=seq, mission_type=mission_type)
    problem = carriage_problem(item)
    if problem:
        raise PlanError(problem)
    return item.wire_fields()


def items_to_wire(items, mission_type: int = MISSION) -> list[dict]:
    """MISSION_ITEM_INT's fields of a whole plan of one type, numbered from 0, after the
    autopilot's plan rules (``mission_plan.plan_problem``) accepted all of it: an upload never
    starts with a plan the vehicle would refuse. PlanError (a ValueError) says why not."""
    numbered = _numbered(items, mission_type)
    problem = plan_problem(numbered, mission_type)
    if problem:
        raise PlanError(problem)
    return [item.wire_fields() for item in numbered]


def _from_float32(v: float) -> float:
    """The shortest decimal that rounds to the float32 ``v`` (what the sender most likely wrote)."""
    return float(str(np.float32(v)))


def item_from_wire(msg) -> MissionItem:
    """A ``MissionItem`` from a MISSION_ITEM_INT (any object with its attributes), its float32
    params and z as the shortest decimals that round to them."""
    item = MissionItem.from_msg(msg)
    return replace(item, **{k: _from_float32(getattr(item, k))
                            for k in ("param1", "param2", "param3", "param4", "z")})


# --------------------------------------------------------------------------- either format


def load_plan(path) -> Plan:
    """Load a QGC WPL 110 or a QGroundControl ``.plan`` file, chosen by its content."""
    text = read_text(path, lambda r: MissionFileError(path, r))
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
    return _parse_wpl(path, read_text(path, lambda r: MissionFileError(path, r)))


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

    def fail_at(lineno, fld, reason):
        column = WPL_COLUMNS.index(fld) + 1 if fld in WPL_COLUMNS else None
        return MissionFileError(path, reason, line=lineno, field=fld, column=column)

    def item_of(lineno, row, seq, mission_type):
        return _file_item(lambda fld, reason: fail_at(lineno, fld, reason), row["command"],
                          row["frame"], row["x"], row["y"], seq=seq, mission_type=mission_type,
                          **{k: row[k] for k in WPL_COLUMNS[4:8] + ("z", "current",
                                                                     "autocontinue")})

    if rows and rows[0][1]["command"] in FENCE_COMMANDS:  # MAVProxy's fence file: no home line
        fence = [item_of(lineno, row, seq, FENCE) for seq, (lineno, row) in enumerate(rows)]
        problem = plan_problem(fence, FENCE)
        if problem:
            raise fail_at(rows[problem.seq][0], problem.field, problem.detail)
        return Plan(home=None, fence=fence)

    home = None
    if rows:
        lineno, row = rows[0]
        if row["command"] not in _HOME_COMMANDS:
            raise fail_at(lineno, "command", f"{row['command']}: seq 0 is home and must be "
                          "MAV_CMD_NAV_WAYPOINT (16) in a QGC WPL 110 mission")
        home = (row["x"], row["y"], row["z"])
        _file_item(lambda fld, reason: fail_at(lineno, fld, reason), d.MAV_CMD_NAV_WAYPOINT,
                   d.MAV_FRAME_GLOBAL, row["x"], row["y"], z=row["z"])
        if home == (0.0, 0.0, 0.0):
            home = None
    mission = []
    for seq, (lineno, row) in enumerate(rows[1:]):
        item = item_of(lineno, row, seq, MISSION)
        if item.command == d.MAV_CMD_DO_JUMP:  # file: target line seq; item: target index
            if not _valid_index(item.param1 - 1, len(rows) - 1):
                raise fail_at(lineno, "param1", f"DO_JUMP target {item.param1!r} is not the seq "
                              f"of an item (1..{len(rows) - 1})")
            item = replace(item, param1=item.param1 - 1)
        mission.append(item)
    return Plan(home=home, mission=mission)


def _wpl_line(seq: int, item: MissionItem) -> str:
    return _wpl_row(seq, item.current, item.frame, item.command,
                    (item.param1, item.param2, item.param3, item.param4, item.x_deg_or_m,
                     item.y_deg_or_m, item.z), item.autocontinue)


def _wpl_row(seq: int, current: int, frame: int, command: int, floats, autocontinue: int) -> str:
    return "\t".join([str(seq), str(current), str(frame), str(command),
                      *(format_float(float(v)) for v in floats), str(autocontinue)])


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
        lines.append(_wpl_row(0, 1, d.MAV_FRAME_GLOBAL, d.MAV_CMD_NAV_WAYPOINT,
                              (0.0, 0.0, 0.0, 0.0, lat, lon, alt), 1))
        for i, item in enumerate(plan.mission):
            if item.command == d.MAV_CMD_DO_JUMP:
                item = replace(item, param1=item.param1 + 1)
            lines.append(_wpl_line(i + 1, item))
    write_atomic(path, "\n".join(lines) + "\n")


# --------------------------------------------------------------------------- QGroundControl .plan

_PARAM_PATHS = {"param1": 0, "param2": 1, "param3": 2, "param4": 3, "x": 4, "y": 5, "z": 6}


def load_qgc_plan(path) -> Plan:
    """Load a QGroundControl ``.plan`` (mission, geofence, rally points)."""
    return _parse_qgc_plan(path, read_text(path, lambda r: MissionFileError(path, r)))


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
        return tuple(self.check(v, f"{where}[{k}]", "number") for k, v in enumerate(value))

    def item(self, paths: dict, command: int, frame: int, x: float, y: float,
             **other) -> MissionItem:
        """``_file_item`` whose errors name the JSON path ``paths`` gives the field (or
        ``paths[None]``)."""
        return _file_item(lambda fld, reason: self.fail(paths.get(fld, paths[None]), reason),
                          command, frame, x, y, **other)

    def plan_rules(self, items: list[MissionItem], paths: list[dict], mission_type: int) -> None:
        """The plan rules of a fence or rally list (``mission_plan.plan_problem``), an error
        naming the JSON path of the item and field at fault."""
        problem = plan_problem(items, mission_type)
        if problem:
            at = paths[problem.seq]
            raise self.fail(at.get(problem.field, at[None]), problem.detail)


def _point_paths(where: str, with_alt: bool = True, **more) -> dict:
    """JSON paths of a [lat, lon(, alt)] array's item fields."""
    paths = {None: where, "x": f"{where}[0]", "y": f"{where}[1]", **more}
    if with_alt:
        paths["z"] = f"{where}[2]"
    return paths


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
    j.item(_point_paths("mission.plannedHomePosition"), d.MAV_CMD_NAV_WAYPOINT,
           d.MAV_FRAME_GLOBAL, home[0], home[1], z=home[2])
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
        paths = {None: where, **{fld: f"{where}.params[{k}]" for fld, k in _PARAM_PATHS.items()},
                 "command": f"{where}.command", "frame": f"{where}.frame"}
        item = j.item(paths, j.get(obj, "command", where, "integer"),
                      j.get(obj, "frame", where, "integer"), values[4], values[5],
                      param1=values[0], param2=values[1], param3=values[2], param4=values[3],
                      z=values[6], autocontinue=j.get(obj, "autoContinue", where, "bool"),
                      seq=i)
        jump_id = j.get(obj, "doJumpId", where, "integer", required=False)
        if jump_id is not None:
            jump_ids.setdefault(jump_id, i)
        items.append(item)
    for i, item in enumerate(items):  # DO_JUMP's param1 is the target's doJumpId in a .plan
        if item.command == d.MAV_CMD_DO_JUMP:
            if item.param1 not in jump_ids:
                raise j.fail(f"mission.items[{i}].params[0]", f"DO_JUMP target doJumpId "
                             f"{item.param1!r} is not the doJumpId of any item")
            items[i] = replace(item, param1=float(jump_ids[item.param1]))

    return Plan(home=None if home == (0.0, 0.0, 0.0) else home, mission=items,
                fence=_parse_geofence(j, doc), rally=_parse_rally(j, doc))


def _parse_geofence(j: _Json, doc: dict) -> list[MissionItem]:
    """A .plan's geoFence as fence items: each polygon's vertices (param1 = vertex count),
    then the circles (param1 = radius), then the breach return point."""
    fence, paths = [], []
    geofence = j.get(doc, "geoFence", "", "object", required=False)
    if geofence is None:
        return fence

    def add(where: dict, command: int, frame: int, lat: float, lon: float, **other) -> None:
        fence.append(j.item(where, command, frame, lat, lon, seq=len(fence), mission_type=FENCE,
                            **other))
        paths.append(where)

    if j.get(geofence, "version", "geoFence", "integer") != 2:
        raise j.fail("geoFence.version", "only geoFence version 2 (polygons and circles)")
    for i, poly in enumerate(j.get(geofence, "polygons", "geoFence", "array")):
        where = f"geoFence.polygons[{i}]"
        j.check(poly, where, "object")
        inclusion = j.get(poly, "inclusion", where, "bool")
        vertices = j.get(poly, "polygon", where, "array")
        if not vertices:
            raise j.fail(f"{where}.polygon", "a fence polygon without vertices")
        command = (d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if inclusion
                   else d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
        for k, vertex in enumerate(vertices):
            at = f"{where}.polygon[{k}]"
            lat, lon = j.latlon(vertex, at, with_alt=False)
            add(_point_paths(at, with_alt=False, param1=f"{where}.polygon"), command,
                d.MAV_FRAME_GLOBAL, lat, lon, param1=float(len(vertices)))
    for i, circ in enumerate(j.get(geofence, "circles", "geoFence", "array")):
        where = f"geoFence.circles[{i}]"
        j.check(circ, where, "object")
        inclusion = j.get(circ, "inclusion", where, "bool")
        shape = j.get(circ, "circle", where, "object")
        lat, lon = j.latlon(j.get(shape, "center", f"{where}.circle", "array"),
                            f"{where}.circle.center", with_alt=False)
        radius = j.get(shape, "radius", f"{where}.circle", "number")
        command = (d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if inclusion
                   else d.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
        add(_point_paths(f"{where}.circle.center", with_alt=False,
                         param1=f"{where}.circle.radius"), command, d.MAV_FRAME_GLOBAL, lat, lon,
            param1=radius)
    ret = j.get(geofence, "breachReturn", "geoFence", "array", required=False)
    if ret is not None:  # QGroundControl uploads it with a relative altitude
        lat, lon, alt = j.latlon(ret, "geoFence.breachReturn", with_alt=True)
        add(_point_paths("geoFence.breachReturn"), d.MAV_CMD_NAV_FENCE_RETURN_POINT,
            d.MAV_FRAME_GLOBAL_RELATIVE_ALT, lat, lon, z=alt)
    j.plan_rules(fence, paths, FENCE)
    return fence


def _parse_rally(j: _Json, doc: dict) -> list[MissionItem]:
    rally, paths = [], []
    rally_json = j.get(doc, "rallyPoints", "", "object", required=False)
    if rally_json is not None:
        for k, point in enumerate(j.get(rally_json, "points", "rallyPoints", "array")):
            where = _point_paths(f"rallyPoints.points[{k}]")
            lat, lon, alt = j.latlon(point, where[None], with_alt=True)
            rally.append(j.item(where, d.MAV_CMD_NAV_RALLY_POINT,
                                d.MAV_FRAME_GLOBAL_RELATIVE_ALT, lat, lon, z=alt, seq=k,
                                mission_type=RALLY))
            paths.append(where)
    j.plan_rules(rally, paths, RALLY)
    return rally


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
                                                           item.param4, item.x_deg_or_m,
                                                           item.y_deg_or_m, item.z)]})
    polygons, circles, i = [], [], 0
    while i < len(plan.fence):  # _check_plan has checked the grouping
        item = plan.fence[i]
        if item.command in FENCE_POLYGONS:
            n = int(item.param1)
            inclusion = item.command in FENCE_INCLUSIONS
            polygons.append({"inclusion": inclusion, "version": 1,
                             "polygon": [[v.x_deg_or_m, v.y_deg_or_m]
                                         for v in plan.fence[i:i + n]]})
            i += n
            continue
        if item.command in FENCE_CIRCLES:
            circles.append({"circle": {"center": [item.x_deg_or_m, item.y_deg_or_m],
                                       "radius": _json_number(item.param1)},
                            "inclusion": item.command in FENCE_INCLUSIONS,
                            "version": 1})
        i += 1
    geofence = {"circles": circles, "polygons": polygons, "version": 2}
    if returns:
        ret = returns[0]
        geofence["breachReturn"] = [ret.x_deg_or_m, ret.y_deg_or_m, ret.z]
    home = plan.home if plan.home is not None else (0.0, 0.0, 0.0)
    doc = {
        "fileType": "Plan",
        "geoFence": geofence,
        "groundStation": "heli-sitl",
        "mission": {"cruiseSpeed": cruise_speed_m_s, "firmwareType": firmware_type,
                    "hoverSpeed": hover_speed_m_s, "items": items,
                    "plannedHomePosition": list(home), "vehicleType": vehicle_type, "version": 2},
        "rallyPoints": {"points": [[p.x_deg_or_m, p.y_deg_or_m, p.z] for p in plan.rally],
                        "version": 2},
        "version": 1,
    }
    write_atomic(path, json.dumps(doc, indent=4, sort_keys=True, allow_nan=False) + "\n")
