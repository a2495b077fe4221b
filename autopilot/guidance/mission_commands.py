"""The vehicle's plans: the mission and the fence it holds, and the commands that change them.

``MissionPlans`` keeps the flown mission's items, its sequencer and whether it finished, and the
fence's items and shapes; its methods are the rules of the mission commands (replace the
mission or the fence, set the current item, start the mission) and return the refusal in
words (None = done). Pure: no clock, no socket, no mode change. ``Vehicle.set_mission`` /
``set_fence`` / ``set_mission_current`` / ``mission_start`` call them, turn a refusal into
``(DENIED, reason)`` with its STATUSTEXT, and make the mode transition a command implies
(HOLD when the mission is replaced in flight, MISSION at a start): those belong to the flight
core. The MAVLink side (MISSION_START's parameters, the mission server's callbacks and
ArduPilot's home at seq 0) is ``protocol/vehicle_commands.py``; the sequencer and the plan's
flyability are ``guidance/mission.py``; the fence's shapes ``guidance/geofence.py``.

Conventions (OURS):

* A replaced mission starts at item 0, not finished; a refused one leaves the old one in place
  (validated with ``mission.validate_items``: the plan rules and the flyability).
* A fence of no shape (only a return point, or none) is no fence (``fence`` None).
* MISSION_STATE (``state``): NO_MISSION without items, COMPLETE once the sequencer finished it,
  ACTIVE while flown, PAUSED after its first item, else NOT_STARTED.
"""

from __future__ import annotations

from autopilot.guidance import mission as msn
from autopilot.guidance.geofence import Fence, FenceError
from autopilot.mavlink.codec import dialect as d
from autopilot.snapshot import GeoOrigin


def plan_problem(mission_type: int, items, origin: GeoOrigin, has_position: bool,
                 model_name: str) -> str:
    """What a plan that passed the plan rules may still not be flown for on this vehicle
    (``mission.flight_problem``; a mission without horizontal position), "" when none."""
    problem = msn.flight_problem(items, origin)
    if problem is not None:
        return problem.reason
    if mission_type == msn.MISSION and items and not has_position:
        return f"the {model_name} model has no horizontal position: missions cannot be flown"
    return ""


class MissionPlans:
    """The mission and the fence of one vehicle (see the module docstring).

    Parameters
    ----------
    origin : geodetic anchor of the local NED frame (the items' positions are converted with it)
    model_name : the vehicle's model (named in refusals)
    has_position : whether the model has a horizontal position (missions need one)
    """

    def __init__(self, origin: GeoOrigin, model_name: str, has_position: bool):
        self.origin = origin
        self.model_name = model_name
        self.has_position = has_position
        self.mission_items: list[msn.MissionItem] = []
        self.fence_items: list[msn.MissionItem] = []
        self.fence: Fence | None = None
        self.sequencer: msn.MissionSequencer | None = None
        self.finished = False  # the sequencer flew the mission to its end

    def mission_problem(self, items) -> str | None:
        """Why ``items`` cannot replace the mission (``mission.validate_items``), or None."""
        problem = msn.validate_items(items, msn.MISSION, self.origin)
        return None if problem is None else problem.reason

    def replace_mission(self, items, acc_rad_m: float) -> None:
        """Replace the mission by ``items`` (checked with ``mission_problem`` first); the
        sequencer's default acceptance radius is ``acc_rad_m`` (NAV_ACC_RAD)."""
        self.mission_items = list(items)
        self.sequencer = (msn.MissionSequencer(self.mission_items, self.origin, acc_rad_m)
                          if items else None)
        self.finished = False

    def replace_fence(self, items) -> str | None:
        """Store fence items (validated) and their shapes; the refusal in words, or None."""
        problem = msn.validate_items(items, msn.FENCE, self.origin)
        if problem is not None:
            return problem.reason
        try:
            fence = Fence.from_items(list(items), self.origin)
        except FenceError as exc:
            return str(exc)
        self.fence_items = list(items)
        self.fence = fence if fence else None
        return None

    def set_current(self, seq: int, home_ned_m, pos_ned_m) -> str | None:
        """Fly on from item ``seq`` (the vehicle at ``pos_ned_m``); the refusal, or None."""
        if not self.mission_items:
            return "no mission"
        if not (0 <= int(seq) < len(self.mission_items)):
            return f"{seq} not in 0..{len(self.mission_items) - 1}"
        self.finished = False
        self.sequencer.start(int(seq), home_ned_m, pos_ned_m)
        return None

    def start(self, first: int, last: int, home_ned_m, pos_ned_m) -> str | None:
        """MISSION_START's rule: fly items ``first``..``last`` (-1: to the end); the
        refusal, or None."""
        if not self.mission_items:
            return "no mission uploaded"
        if not self.has_position:
            return f"the {self.model_name} model has no horizontal position"
        n = len(self.mission_items)
        if not (0 <= int(first) < n) or (int(last) >= 0 and int(last) < int(first)):
            return f"items {first}..{last} not in 0..{n - 1}"
        self.finished = False
        self.sequencer.start(int(first), home_ned_m, pos_ned_m, last=int(last))
        return None

    def resume(self, home_ned_m, pos_ned_m) -> None:
        """Entering MISSION: the sequencer starts again at its current item from here."""
        if self.sequencer is not None:
            self.sequencer.start(self.sequencer.current, home_ned_m, pos_ned_m)

    def left_mission(self) -> None:
        """MISSION handed over to another mode: finished if the sequencer is done."""
        self.finished = self.sequencer is not None and self.sequencer.done

    def state(self, flying: bool) -> int:
        """MISSION_STATE (module docstring); ``flying``: armed in MISSION."""
        if not self.mission_items:
            return d.MISSION_STATE_NO_MISSION
        if self.finished:
            return d.MISSION_STATE_COMPLETE
        if flying:
            return d.MISSION_STATE_ACTIVE
        if self.sequencer is not None and self.sequencer.current > 0:
            return d.MISSION_STATE_PAUSED
        return d.MISSION_STATE_NOT_STARTED

    def current_seq(self) -> int:
        """The item flown now for MISSION_CURRENT (0 without a mission)."""
        if self.sequencer is None or not self.mission_items:
            return 0
        return min(self.sequencer.current, len(self.mission_items) - 1)

