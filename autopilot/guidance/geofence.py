"""The geofence, pure: FENCE-type plan items (MAV_CMD_NAV_FENCE_*) turned into shapes in the
local NED frame, and the breach test of a position.

Semantics (MAVLink's mission protocol, as PX4 applies them):

* the vehicle must be inside *every* inclusion shape (polygon or circle) and outside every
  exclusion shape; a fence with no inclusion shape only forbids its exclusion zones;
* a polygon is ``param1`` consecutive vertex items of the same command; a circle is one item
  whose ``param1`` is its radius [m]; the return point (5000) is stored, not a shape;
* shapes are horizontal (altitude is ignored, as MAVLink's fence items carry none that bound).

Coordinates are converted once, when the fence is built (``Fence.from_items``), so the test run
at each control tick is a few multiplications per vertex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.guidance.mission import local_ned_m
from autopilot.mavlink.mission_plan import (FENCE, FENCE_CIRCLES, FENCE_INCLUSIONS,
                                            FENCE_POLYGONS, MissionItem, plan_problem)
from autopilot.snapshot import GeoOrigin


@dataclass(frozen=True)
class Shape:
    """One fence shape: ``vertices_ne_m`` (k, 2) for a polygon, or a circle's
    ``centre_ne_m`` (2,) and ``radius_m``; ``inclusion`` True to stay inside."""

    inclusion: bool
    seq: int  # the first plan item of the shape, for messages
    vertices_ne_m: np.ndarray | None = None
    centre_ne_m: np.ndarray | None = None
    radius_m: float = 0.0

    def contains(self, ne_m: np.ndarray) -> bool:
        if self.vertices_ne_m is None:
            return float(np.hypot(*(ne_m - self.centre_ne_m))) <= self.radius_m
        return _inside_polygon(ne_m, self.vertices_ne_m)

    @property
    def name(self) -> str:
        kind = "polygon" if self.vertices_ne_m is not None else "circle"
        return f"{'inclusion' if self.inclusion else 'exclusion'} {kind} (item {self.seq})"


def _inside_polygon(p: np.ndarray, v: np.ndarray) -> bool:
    """Even-odd ray casting; a point on an edge counts as inside."""
    x, y = float(p[0]), float(p[1])
    inside = False
    n = len(v)
    for i in range(n):
        x1, y1 = v[i]
        x2, y2 = v[(i + 1) % n]
        if (y1 > y) != (y2 > y):
            x_cross = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x_cross == x:
                return True
            if x_cross > x:
                inside = not inside
    return inside


class FenceError(ValueError):
    """Fence items that are no valid fence plan (e.g. a polygon with too few vertices)."""


@dataclass(frozen=True)
class Fence:
    shapes: tuple[Shape, ...]

    @classmethod
    def from_items(cls, items: list[MissionItem], origin: GeoOrigin) -> "Fence":
        """Shapes from fence items; FenceError if they are no valid fence plan (the rule they
        break, ``mission_plan.plan_problem``)."""
        problem = plan_problem(items, FENCE)
        if problem is not None:
            raise FenceError(problem.reason)
        shapes, i = [], 0
        zero = np.zeros(3)
        while i < len(items):
            it = items[i]
            if it.command in FENCE_POLYGONS:
                n = int(it.param1)
                run = items[i:i + n]
                ne = np.array([local_ned_m(r, origin, zero)[:2] for r in run])
                shapes.append(Shape(it.command in FENCE_INCLUSIONS, i, vertices_ne_m=ne))
                i += n
                continue
            if it.command in FENCE_CIRCLES:
                shapes.append(Shape(it.command in FENCE_INCLUSIONS, i,
                                    centre_ne_m=local_ned_m(it, origin, zero)[:2],
                                    radius_m=it.param1))
            i += 1
        return cls(tuple(shapes))

    def breach(self, pos_ned_m) -> str | None:
        """None inside the fence, else which shape is violated, in words."""
        ne = np.asarray(pos_ned_m, dtype=float)[:2]
        if not np.all(np.isfinite(ne)):
            return None
        for s in self.shapes:
            if s.contains(ne) != s.inclusion:
                where = "outside" if s.inclusion else "inside"
                return f"{where} the {s.name} at N {ne[0]:.1f} E {ne[1]:.1f}"
        return None

    def __bool__(self) -> bool:
        return bool(self.shapes)
