"""Where the Rerun bridge puts each vehicle's telemetry, how it is coloured, and the blueprint.

One entity subtree per vehicle, ``vehicle<sysid>`` (``root``), on the ``sim_time`` timeline:

* ``world``: NED (``ViewCoordinates.RIGHT_HAND_Z_DOWN``); ``world/heli`` the pose (Transform3D)
  with ``world/heli/body`` a box; ``world/trail`` the recent path; ``world/setpoint``;
  ``world/home``; ``world/mission`` (waypoints and the legs between them) and
  ``world/mission_current``; ``world/corridor`` the position constraint box.
* ``position/{n,e,d}/{value,setpoint,safe_ref,lower,upper}`` [m],
  ``attitude/{roll,pitch,yaw}/{value,reference,safe_ref,lower,upper}`` [rad],
  ``flapping/{a,b}/{value,reference,safe_ref,lower,upper}`` [rad]: ``reference`` is what the
  vehicle was asked for (POSITION_TARGET_LOCAL_NED, ATTITUDE_TARGET, the 2018 controller's
  desired flapping), ``safe_ref`` the 2023 safe tracker's modified reference.
* ``inputs/u0..u3`` (applied actuators), ``errors/{z,roll,pitch,yaw}/{error,bound_lo,bound_hi}``
  (prescribed performance), ``margins/<channel>`` (constraint and barrier margins),
  ``controller/nn_norm/<loop>``, ``controller/spa_case/<channel>``,
  ``disturbance/<loop>/<component>`` and ``disturbance_rate/...``, ``loop/CTL_*`` (control-loop
  statistics), ``named/<name>`` (other NAMED_VALUE_FLOATs), ``log`` (text).

Every scalar entity holds one series, so its number of scalars never changes. Colours follow
``sitl_plant/recording.py``: value blue, reference/setpoint grey, bounds red.
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

BLUE, GREY, RED, GREEN, ORANGE = ([31, 119, 180], [120, 120, 120], [214, 39, 40],
                                  [44, 160, 44], [255, 127, 14])

POSITION_AXES = ("n", "e", "d")
ATTITUDE_AXES = ("roll", "pitch", "yaw")
FLAP_AXES = ("a", "b")
ERROR_CHANNELS = ("z", "roll", "pitch", "yaw")  # HELI_PPF_STATE order
# HELI_CONSTRAINED_STATE order: (entity group, axis, name under margins/ and spa_case/)
CONSTRAINED_CHANNELS = tuple(
    [("position", a, f"pos_{a}") for a in POSITION_AXES]
    + [("attitude", a, a) for a in ATTITUDE_AXES]
    + [("flapping", a, f"flap_{a}") for a in FLAP_AXES])
NN_LOOPS = ("vr", "pq", "ab")  # HELI_PPF_STATE.nn_norm order
# HELI_DIST_LOOP value -> (entity name, component names)
DIST_LOOPS = {1: ("translation", ("n", "e", "d")), 2: ("rotation", ("p", "q", "r")),
              3: ("flapping", ("a", "b", "c"))}

# leaf entity name -> (colour, legend name); other leaves get Rerun's automatic colours
_SERIES_STYLE = {
    "value": (BLUE, "value"), "error": (BLUE, "error"),
    "setpoint": (GREY, "setpoint"), "reference": (GREY, "reference"),
    "safe_ref": (GREEN, "safe reference"),
    "lower": (RED, "lower bound"), "upper": (RED, "upper bound"),
    "bound_lo": (RED, "-bound"), "bound_hi": (RED, "+bound"),
}


def root(sysid: int) -> str:
    """The entity subtree of vehicle ``sysid``."""
    return f"vehicle{int(sysid)}"


def series_style(path: str) -> rr.SeriesLines:
    """Static styling of the scalar entity ``path``, by its last path element."""
    leaf = path.rsplit("/", 1)[-1]
    if leaf in _SERIES_STYLE:
        color, name = _SERIES_STYLE[leaf]
        return rr.SeriesLines(colors=[color], names=[name])
    return rr.SeriesLines(names=[leaf])


def world_styles(sysid: int) -> dict[str, object]:
    """Static archetypes logged once per vehicle: entity path -> archetype (or list of them)."""
    w = f"{root(sysid)}/world"
    return {
        w: rr.ViewCoordinates.RIGHT_HAND_Z_DOWN,
        f"{w}/heli": rr.TransformAxes3D(1.0),
        f"{w}/heli/body": rr.Boxes3D(half_sizes=[[1.0, 0.3, 0.35]], colors=[BLUE]),
        f"{w}/trail": rr.LineStrips3D.from_fields(colors=[BLUE], radii=[0.03]),
        f"{w}/setpoint": rr.Points3D.from_fields(colors=[GREY], radii=[0.25]),
        f"{w}/home": rr.Points3D.from_fields(colors=[GREEN], radii=[0.3], labels=["home"]),
        f"{w}/mission": [rr.Points3D.from_fields(colors=[ORANGE], radii=[0.25]),
                         rr.LineStrips3D.from_fields(colors=[ORANGE], radii=[0.02])],
        f"{w}/mission_current": rr.Points3D.from_fields(colors=[ORANGE], radii=[0.5]),
        f"{w}/corridor": rr.Boxes3D.from_fields(colors=[RED + [160]],
                                                fill_mode=rr.components.FillMode.MajorWireframe),
    }


def _vehicle(sysid: int) -> rrb.Horizontal:
    r = f"/{root(sysid)}"

    def ts(name: str, path: str, contents=None) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin=f"{r}/{path}",
                                  **({} if contents is None else {"contents": contents}))

    tracking = rrb.Grid(
        *[ts(f"position {a} [m]", f"position/{a}") for a in POSITION_AXES],
        *[ts(f"{a} [rad]", f"attitude/{a}") for a in ATTITUDE_AXES],
        *[ts(f"flapping {a} [rad]", f"flapping/{a}") for a in FLAP_AXES],
        name="tracking")
    controller = rrb.Grid(
        *[ts(f"error {c} (prescribed bounds)", f"errors/{c}") for c in ERROR_CHANNELS],
        ts("constraint margins", "margins"),
        ts("RBF weight norms", "controller/nn_norm"),
        ts("SPA case (1 upper, 2 lower, 3 normal)", "controller/spa_case"),
        name="controller")
    inputs = rrb.Grid(
        ts("inputs (applied)", "inputs"),
        *[ts(f"disturbance estimate: {name}", f"disturbance/{name}")
          for name, _ in DIST_LOOPS.values()],
        ts("control loop rate [Hz]", "loop", contents=["$origin/CTL_HZ"]),
        ts("control loop statistics", "loop", contents=["+ $origin/**", "- $origin/CTL_HZ"]),
        name="inputs, disturbances, loop")
    left = rrb.Vertical(rrb.Spatial3DView(name="world (NED)", origin=f"{r}/world"),
                        rrb.TextLogView(name="log", origin=f"{r}/log"), row_shares=[3, 1])
    return rrb.Horizontal(left, rrb.Tabs(tracking, controller, inputs), column_shares=[2, 3],
                          name=f"vehicle {int(sysid)}")


def blueprint(sysids: list[int]) -> rrb.Blueprint:
    """Per vehicle (a tab each when there are several): the 3D view and the text log on the
    left, tabs of time-series panels on the right."""
    sysids = sorted(set(int(s) for s in sysids))
    if not sysids:
        raise ValueError("blueprint() needs at least one system id")
    views = [_vehicle(s) for s in sysids]
    return rrb.Blueprint(views[0] if len(views) == 1 else rrb.Tabs(*views), collapse_panels=True)
