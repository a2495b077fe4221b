"""The autopilot's one declarative parameter table, the store that validates and persists it, and
the cross-field rules.

This file is the one source of every parameter's name, default, range and cross-field rules:
code reads parameters through typed views built from it (``autopilot/param_views.py``), which
hold no defaults of their own.

Every parameter is one ``P`` row: name (at most 16 ASCII characters, MAVLink's ``param_id``
limit, with a subsystem prefix), default, range ``[lo, hi]``, unit, group, description, type
(``"float"`` or ``"int"``), a stable index and ``reboot_required`` (as PX4's metadata flag:
the value is read once, at start; a change applies at the next start and the parameter server
says so in a STATUSTEXT). The controllers' main gains are rows like any other, with a prefix
per controller (``PPC_``, ``BS_``, ``SSODO_``, ``PPC6_``), declared in ``params_gains.py``
(``GAIN_TABLE``, ``GAIN_RULES``: the papers' stability conditions between gains) and read
through the views of ``control/gain_params.py``, which also apply them live. ``P`` and ``Rule``
are declared in ``param_rows.py`` (so that file can declare rows without importing this one).

Stable indices are never reused: a retired parameter moves to ``RETIRED`` with its index. On
the wire every parameter travels as MAV_PARAM_TYPE_REAL32 (the one encoding every client reads
the same way, checklist item 12); an ``"int"`` parameter is a float that must be integral.
Its PARAM_VALUE ``param_index`` is its position in ``TABLE`` (sorted by stable index, so the
two agree while nothing is retired).

What is *not* a parameter: the vehicle identity (``--identity generic|px4|ardupilot``, the
``autopilot`` field and custom_mode layout of the heartbeat, PX4's SYS_AUTOSTART counterpart),
the model, the scenario and the instance are start-up options of the process: changing them
means another vehicle, not a tuning.

CTL_CONTROLLER is an index into ``CONTROLLERS[model]`` (a fixed, documented list per model,
index 0 = the model's default), so it stays a number like every other parameter; the
``--controller NAME`` start-up option is turned into that index with ``controller_index``.

    flapping_attitude: 0 ppc_nn, 1 backstepping, 2 hover, 3 ppc_nn_sat
    six_dof:           0 safe_sodo, 1 safe_sodo_nospa, 2 safe_sodo_nosodo, 3 safe_sodo_rbp,
                       4 safe_sodo_nopred, 5 hover, 6 safe_sodo_sat, 7 ppc_nn

Cross-field rules are ``Rule`` rows (``RULES``): the parameters each reads and its words. A rule
marked ``on_set`` (a combination that can never start or fly: CTL_CONTROLLER naming no
controller of the store's model) refuses the ``set`` that breaks it (``ParamRejected``
CONFLICT, a PARAM_ERROR on the wire) and a file entry that breaks it; the others (LND_SPEED
above MPC_Z_VEL_MAX_DN, GF_ACTION 4) are reported after each change and block arming only, so
a user may edit two parameters one at a time through an inconsistent state, as PX4 and
ArduPilot allow (ArduPilot's heli ``parameter_check``).

Persistence: ``ParamStore(path=...)`` loads the file at start and rewrites it after every
accepted change, atomically (write a temporary file in the same folder, flush, fsync, rename
over the old one, fsync the folder): a crash at any point leaves the old file or the new one,
never half of each. The file is text, one ``NAME VALUE`` line per parameter that differs from
its default, ``#`` comments allowed. Loading never raises: a line that does not parse, an
unknown name or a value the table refuses is reported (``ParamStore.load_problems`` and the
``logging`` warning) and skipped, entry by entry; the other entries still load.
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import Mapping

from autopilot.mavlink.files import write_atomic
from autopilot.param_rows import Get, P, Rule
from autopilot.params_gains import GAIN_RULES, GAIN_TABLE

log = logging.getLogger(__name__)

NAME_MAX = 16  # MAVLink param_id is char[16], no terminator needed at 16


CONTROLLERS: dict[str, tuple[str, ...]] = {
    "flapping_attitude": ("ppc_nn", "backstepping", "hover", "ppc_nn_sat"),
    "six_dof": ("safe_sodo", "safe_sodo_nospa", "safe_sodo_nosodo", "safe_sodo_rbp",
                "safe_sodo_nopred", "hover", "safe_sodo_sat", "ppc_nn"),
}
"""CTL_CONTROLLER's meaning per model: index -> controller name (registry names). Append only."""

_N_CTL = max(len(v) for v in CONTROLLERS.values())

TABLE: tuple[P, ...] = (
    P("CTL_RATE_HZ", 250, 200, 2000, "Hz", "control",
      "Control loop rate; one plant step per control period in lockstep", "int", 0),
    P("CTL_CONTROLLER", 0, 0, _N_CTL - 1, "", "control",
      "Controller, an index into the model's list (params.CONTROLLERS); 0 = the model's "
      "default; read at start (reboot required)", "int", 1, reboot_required=True),
    P("MIS_TAKEOFF_ALT", 10.0, 0.5, 100.0, "m", "mission",
      "Takeoff altitude above home when NAV_TAKEOFF carries none", "float", 2),
    P("RTL_RETURN_ALT", 15.0, 2.0, 150.0, "m", "rtl",
      "Altitude above home at which return to launch flies home", "float", 3),
    P("MPC_XY_CRUISE", 5.0, 0.5, 20.0, "m/s", "position",
      "Horizontal cruise speed in missions, goto and return", "float", 4),
    P("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", "position",
      "Maximum climb rate", "float", 5),
    P("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", "position",
      "Maximum descent rate", "float", 6),
    P("NAV_ACC_RAD", 2.0, 0.5, 50.0, "m", "mission",
      "Waypoint acceptance radius when the item gives none", "float", 7),
    P("COM_OF_LOSS_T", 1.0, 0.2, 30.0, "s", "commander",
      "Offboard setpoint loss timeout; then the vehicle holds", "float", 8),
    P("LND_SPEED", 0.7, 0.2, 3.0, "m/s", "land",
      "Descent speed of the final landing phase", "float", 9),
    P("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "commander",
      "Disarm this long after landing is detected; negative disables auto-disarm", "float",
      10),
    P("MPC_ACC_HOR", 2.0, 0.2, 10.0, "m/s^2", "position",
      "Horizontal acceleration of the reference shaper", "float", 11),
    P("MPC_ACC_VERT", 2.0, 0.2, 10.0, "m/s^2", "position",
      "Vertical acceleration of the reference shaper", "float", 12),
    P("MPC_JERK_MAX", 8.0, 0.5, 50.0, "m/s^3", "position",
      "Jerk of the reference shaper", "float", 13),
    P("MPC_YAWRAUTO_MAX", 45.0, 5.0, 360.0, "deg/s", "position",
      "Yaw rate of the reference shaper", "float", 14),
    P("H_RSC_RUNUP_TIME", 2.0, 0.0, 60.0, "s", "rotor",
      "Rotor run-up time after arming, open loop to 80 % of hover trim (0 = none)", "float",
      15),
    # failsafes (autopilot/failsafe.py): PX4's names and values where PX4 has one
    P("COM_DL_LOSS_T", 10.0, 1.0, 300.0, "s", "commander",
      "Ground station link loss: no GCS heartbeat for this long (wall time)", "float", 16),
    P("NAV_DLL_ACT", 0, 0, 3, "", "commander",
      "Ground station link loss action in the air: 0 none, 1 hold, 2 return, 3 land", "int",
      17),
    P("COM_HIL_LOSS_T", 1.0, 0.2, 30.0, "s", "commander",
      "Plant (HIL) link loss: no state for this long (wall time); reported", "float", 18),
    P("COM_HIL_HOLD_T", 3.0, 0.0, 60.0, "s", "commander",
      "After a plant link loss, hold the last command this long, then land", "float", 19),
    P("GF_ACTION", 2, 0, 5, "", "geofence",
      "Geofence breach action: 0 none, 1 warning, 2 hold, 3 return, 5 land (4 unsupported)",
      "int", 20),
    P("MAV_SIGN_REQ", 0, 0, 1, "", "mavlink",
      "1: GCS/API links accept only correctly signed messages (needs a signing key)", "int",
      21),
) + GAIN_TABLE
"""Sorted by stable index. Add new parameters at the end with the next index (the controllers'
gains, ``GAIN_TABLE``, follow from index 22: see ``params_gains.py``)."""

RETIRED: tuple[tuple[int, str], ...] = ()
"""(stable index, name) of retired parameters: their indices are never reused."""

_BY_NAME = {p.name: p for p in TABLE}


class ParamRejected(ValueError):
    """A value or name the table refuses. ``kind`` is one of ``UNKNOWN``, ``OUT_OF_RANGE``,
    ``WRONG_TYPE``, ``NOT_FINITE``, ``CONFLICT`` (an ``on_set`` rule of ``RULES``); the message
    says why, in words a user can act on."""

    UNKNOWN, OUT_OF_RANGE, WRONG_TYPE, NOT_FINITE, CONFLICT = (
        "unknown", "out_of_range", "wrong_type", "not_finite", "conflict")

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


class ParamNotPersisted(OSError):
    """The value was applied in memory but the file could not be rewritten."""


def _f32(x: float) -> float:
    import numpy as np  # here, not at the top: the autopilot's boot heartbeat (autopilot/boot.py)
    # goes out before numpy loads, and its option parser reads this module's CONTROLLERS

    return float(np.float32(x))


def validate(spec: P, value: float) -> float:
    """The value ``spec`` accepts for ``value`` (a float, as it travels as REAL32), or
    ``ParamRejected``. Bounds are compared after rounding to float32 on both sides, so a bound
    sent back by a client (e.g. 0.7 as float32 0.699999988) is still in range."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParamRejected(ParamRejected.WRONG_TYPE,
                            f"{spec.name}: {value!r} is not a number") from None
    if not math.isfinite(v):
        raise ParamRejected(ParamRejected.NOT_FINITE, f"{spec.name}: {v} is not finite")
    if spec.type == "int" and v != round(v):
        raise ParamRejected(ParamRejected.WRONG_TYPE,
                            f"{spec.name}: {v:g} is not an integer")
    if not _f32(spec.lo) <= _f32(v) <= _f32(spec.hi):
        raise ParamRejected(ParamRejected.OUT_OF_RANGE,
                            f"{spec.name}: {v:g} outside [{spec.lo:g}, {spec.hi:g}] {spec.unit}"
                            .rstrip())
    return float(round(v)) if spec.type == "int" else v


class ParamStore:
    """The parameter values, validated against ``table`` (ranges, and the ``on_set`` rules of
    ``RULES`` when ``model`` names the vehicle's model) and persisted to ``path`` (or kept in
    memory only when ``path`` is None).

    ``load_problems`` lists what the start-up load refused (one string per entry). ``version``
    counts accepted changes: the public way for a reader to learn that values changed (the
    typed views of ``param_views.py`` are rebuilt when it moves).
    """

    def __init__(self, table: tuple[P, ...] = TABLE, path: str | os.PathLike | None = None,
                 *, model: str | None = None):
        self.table = table
        self.model = model
        self._spec = {p.name: p for p in table}
        self._index = {p.name: i for i, p in enumerate(table)}
        self._values = {p.name: float(p.default) for p in table}
        self.path = None if path is None else Path(path)
        self.load_problems: list[str] = []
        self._version = 0
        if self.path is not None and self.path.exists():
            self._load()

    @property
    def version(self) -> int:
        """Accepted changes so far (0 at start)."""
        return self._version

    # -- lookup ------------------------------------------------------------------------------
    def __contains__(self, name: str) -> bool:
        return name in self._spec

    def __len__(self) -> int:
        return len(self.table)

    def __getitem__(self, name: str) -> float:
        """Mapping access (the vehicle core reads parameters this way); KeyError if unknown."""
        if name not in self._spec:
            raise KeyError(name)
        return self._values[name]

    def names(self) -> list[str]:
        return [p.name for p in self.table]

    def spec(self, name: str) -> P:
        try:
            return self._spec[name]
        except KeyError:
            raise ParamRejected(ParamRejected.UNKNOWN, f"no parameter {name!r}") from None

    def index_of(self, name: str) -> int:
        """The PARAM_VALUE ``param_index`` of ``name`` (0 .. len - 1)."""
        self.spec(name)
        return self._index[name]

    def name_at(self, index: int) -> str:
        if not 0 <= index < len(self.table):
            raise ParamRejected(ParamRejected.UNKNOWN,
                                f"no parameter at index {index} (0..{len(self.table) - 1})")
        return self.table[index].name

    def get(self, name: str) -> float:
        """The current value (an integral float for an ``"int"`` parameter)."""
        self.spec(name)
        return self._values[name]

    def get_int(self, name: str) -> int:
        return int(self.get(name))

    def values(self) -> dict[str, float]:
        return dict(self._values)

    # -- change ------------------------------------------------------------------------------
    def validate(self, name: str, value: float) -> float:
        """The value that ``set`` would store, or ``ParamRejected``; changes nothing."""
        v = validate(self.spec(name), value)
        values = dict(self._values, **{name: v})
        for rule in RULES:
            if rule.on_set and name in rule.names:
                problem = rule.problem(values.__getitem__, self.model)
                if problem:
                    raise ParamRejected(ParamRejected.CONFLICT, problem)
        return v

    def set(self, name: str, value: float) -> float:
        """Validate, apply and persist; returns the applied value. Raises ``ParamRejected``
        (nothing changed) or ``ParamNotPersisted`` (applied, but the file kept its old
        content)."""
        v = self.validate(name, value)
        old = self._values[name]
        self._values[name] = v
        if v != old:
            self._version += 1
        if self.path is not None and v != old:
            try:
                self.save()
            except OSError as e:
                raise ParamNotPersisted(f"{name} applied but not saved to {self.path}: {e}") from e
        return v

    # -- persistence -------------------------------------------------------------------------
    def save(self) -> None:
        """Rewrite the file atomically (temporary file, fsync, rename, fsync of the folder)."""
        if self.path is None:
            return
        lines = ["# heli-sitl parameters that differ from their defaults: NAME VALUE\n"]
        for p in self.table:
            v = self._values[p.name]
            if v != p.default:
                lines.append(f"{p.name} {int(v) if p.type == 'int' else repr(v)}\n")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(self.path, "".join(lines), durable=True)

    def _load(self) -> None:
        try:
            text = self.path.read_text(encoding="ascii", errors="replace")
        except OSError as e:
            self._problem(f"{self.path}: cannot read ({e}); defaults used")
            return
        for lineno, raw in enumerate(text.splitlines(), 1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            where = f"{self.path}:{lineno}"
            parts = line.split()
            if len(parts) != 2:
                self._problem(f"{where}: cannot parse {raw.strip()!r}; ignored")
                continue
            name, text_value = parts
            try:
                value = float(text_value)
            except ValueError:
                self._problem(f"{where}: {name} value {text_value!r} is not a number; ignored")
                continue
            try:
                self._values[name] = validate(self.spec(name), value)
            except ParamRejected as e:
                self._problem(f"{where}: {e}; ignored")
        for rule in RULES:  # after every entry: a rule's parameters may come in any order
            problem = rule.problem(self._values.__getitem__, self.model) if rule.on_set else None
            if problem:
                for name in rule.names:
                    self._values[name] = float(self._spec[name].default)
                self._problem(f"{self.path}: {problem}; {', '.join(rule.names)} back to "
                              f"the default")

    def _problem(self, text: str) -> None:
        self.load_problems.append(text)
        log.warning("parameter file: %s", text)


def table_markdown(table: tuple[P, ...] = TABLE) -> str:
    """The table as Markdown, for the docs (generated, so it never drifts from the code)."""
    rows = ["| index | name | type | default | range | unit | group | reboot | description |",
            "|---|---|---|---|---|---|---|---|---|"]
    rows += [f"| {p.index} | {p.name} | {p.type} | {p.default:g} | {p.lo:g} .. {p.hi:g} | "
             f"{p.unit} | {p.group} | {'yes' if p.reboot_required else ''} | "
             f"{p.description} |" for p in table]
    return "\n".join(rows) + "\n"


def metadata(table: tuple[P, ...] = TABLE) -> dict:
    """The table as parameter metadata in the JSON form of PX4's component information
    (``parameter`` schema version 1, as QGroundControl reads it): name, type, description,
    units, default, min, max, group, and ``rebootRequired`` where set. ``python -m autopilot
    --param-metadata FILE`` writes it."""
    rows = []
    for p in table:
        row = {"name": p.name, "type": "Int32" if p.type == "int" else "Float",
               "shortDesc": p.description, "units": p.unit, "group": p.group,
               "default": p.default, "min": p.lo, "max": p.hi}
        if p.reboot_required:
            row["rebootRequired"] = True
        rows.append(row)
    return {"version": 1, "parameters": rows}


# -- controllers and cross-field rules --------------------------------------------------------
def controller_index(model_name: str, controller: str) -> int:
    """CTL_CONTROLLER's value for a controller name (the ``--controller`` option)."""
    names = CONTROLLERS.get(model_name)
    if names is None:
        raise ValueError(f"no controller list for model {model_name!r}; models: "
                         f"{sorted(CONTROLLERS)}")
    if controller not in names:
        raise ValueError(f"controller {controller!r} is not available for {model_name!r}; "
                         f"available: {list(names)}")
    return names.index(controller)


def controller_name(store: ParamStore, model_name: str) -> str:
    """The controller CTL_CONTROLLER selects for ``model_name`` (ValueError if out of list)."""
    problem = _controller_in_list(store.get, model_name)
    if problem:
        raise ValueError(problem)
    return CONTROLLERS[model_name][store.get_int("CTL_CONTROLLER")]


def _landing_within_descent(g: Get, model: str | None) -> str | None:
    if g("LND_SPEED") > g("MPC_Z_VEL_MAX_DN"):
        return (f"LND_SPEED {g('LND_SPEED'):g} m/s exceeds MPC_Z_VEL_MAX_DN "
                f"{g('MPC_Z_VEL_MAX_DN'):g} m/s")
    return None


def _fence_action_supported(g: Get, model: str | None) -> str | None:
    if g("GF_ACTION") == 4:
        return "GF_ACTION 4 (flight termination) is not supported; use 0, 1, 2, 3 or 5"
    return None


def _controller_in_list(g: Get, model: str | None) -> str | None:
    if model is None:
        return None
    names = CONTROLLERS.get(model)
    if names is None:
        return f"no controller list for model {model!r}"
    i = int(g("CTL_CONTROLLER"))
    if not 0 <= i < len(names):
        return (f"CTL_CONTROLLER {i} has no controller for {model} (0..{len(names) - 1}: "
                f"{', '.join(names)})")
    return None


RULES: tuple[Rule, ...] = (
    Rule(("LND_SPEED", "MPC_Z_VEL_MAX_DN"), _landing_within_descent),
    Rule(("GF_ACTION",), _fence_action_supported),
    Rule(("CTL_CONTROLLER",), _controller_in_list, on_set=True),
) + GAIN_RULES
"""Every cross-field rule; ``check`` and ``ParamStore.validate`` read only this."""


def check(values: Mapping[str, float], model_name: str | None = None) -> list[str]:
    """Every rule of ``RULES`` over ``values`` (a ``ParamStore`` or any mapping; a name it
    lacks reads as the table's default): the problems, in words (empty = consistent). Arming
    is refused while this is non-empty."""
    def get(name: str) -> float:
        return float(values[name]) if name in values else float(_BY_NAME[name].default)
    return [text for rule in RULES if (text := rule.problem(get, model_name))]
