"""The landed state of an armed vehicle (OURS, after PX4's land detector and ArduPilot's
``land_complete``): whether it is on the ground, so that the vehicle core keeps it there, at
ground idle with its controller held at reset, until a mode asks to climb. Pure: time, state,
the ground's height and the mode's target are arguments.

Rules:

* Arming on the ground starts landed; a forced arm in the air or an airborne start does not.
* Landed -> flying: the mode's target asks to climb (``climb_requested``): a target height more
  than ``CLIMB_REQUEST_M`` above the ground, or, on a velocity-controlled vertical axis, an
  upward velocity. TAKEOFF, MISSION (its takeoff or waypoints), a reposition or an offboard
  setpoint above the ground, ALT_ATT entered on the ground (the altitude/attitude model's
  takeoff) ask to climb; HOLD where it stands, LAND, RTL entered on the ground (PX4's "already
  landed") and horizontal-only offboard setpoints do not.
* Flying -> landed: the mode reports a touchdown (LAND's own detector, ``ModeOutput.landed``),
  or the vehicle rests on the ground (within ``GROUND_CONTACT_M`` of it, vertical speed below
  ``REST_VZ_MPS``, horizontal below ``REST_VH_MPS``) for ``REST_S`` while its target does not
  ask to climb (e.g. a HOLD or offboard target at ground level).
"""

from __future__ import annotations

import math

from autopilot.control.base import VehicleState
from autopilot.guidance.setpoint_filter import Target

GROUND_CONTACT_M = 0.05   # within this height of the ground: in contact with it
CLIMB_REQUEST_M = 0.25    # a target more than this above the ground asks to climb
REST_VZ_MPS = 0.1         # at rest on the ground: vertical speed below this ...
REST_VH_MPS = 0.2         # ... horizontal speed below this ...
REST_S = 1.0              # ... for this long


def climb_requested(target: Target, ground_d_m: float) -> bool:
    """Whether ``target`` asks the vehicle to leave the ground at down = ``ground_d_m``."""
    down = float(target.pos_ned_m[2])
    if math.isnan(down):
        vel = target.vel_ned_mps
        return vel is not None and float(vel[2]) < 0.0
    return down < ground_d_m - CLIMB_REQUEST_M


def in_contact(state: VehicleState, ground_d_m: float) -> bool:
    """Whether the measured vehicle is within ``GROUND_CONTACT_M`` of the ground."""
    return float(state.pos_ned_m[2]) > ground_d_m - GROUND_CONTACT_M


class LandDetector:
    """The landed flag of an armed vehicle (see the module docstring)."""

    def __init__(self) -> None:
        self.landed = False
        self._rest_since_s: float | None = None

    def reset(self, landed: bool) -> None:
        """At arming: ``landed`` when armed on the ground."""
        self.landed = bool(landed)
        self._rest_since_s = None

    def update(self, t_s: float, state: VehicleState, ground_d_m: float, target: Target,
               touchdown: bool = False) -> bool:
        """The landed flag after this tick; ``touchdown`` is the mode's own detection."""
        climb = climb_requested(target, ground_d_m)
        if self.landed:
            if climb:
                self.landed = False
                self._rest_since_s = None
            return self.landed
        if touchdown and not climb:
            self.landed = True
            return True
        vel = state.vel_ned_mps
        resting = (not climb and in_contact(state, ground_d_m)
                   and abs(float(vel[2])) < REST_VZ_MPS
                   and math.hypot(float(vel[0]), float(vel[1])) < REST_VH_MPS)
        if not resting:
            self._rest_since_s = None
        elif self._rest_since_s is None:
            self._rest_since_s = t_s
        elif t_s - self._rest_since_s >= REST_S:
            self.landed = True
            self._rest_since_s = None
        return self.landed
