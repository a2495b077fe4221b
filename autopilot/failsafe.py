"""Failsafes, decided by one pure function of health flags, parameters and wall time.

``evaluate(prev, health, params, now_s)`` returns the failsafes active now, the mode the
vehicle must enter (on a failsafe's rising edge only: a pilot may take over afterwards, as in
PX4) and the STATUSTEXTs of every transition. The node gathers ``Health`` (link timers on its
wall clock, fence and bounds from the vehicle core), calls this once per loop pass, applies the
mode with ``Vehicle.failsafe_enter`` and publishes the flags (HEARTBEAT system_status CRITICAL,
SYS_STATUS health bits and ``errors_count1``). Tests drive it with a fake clock.

The failsafes and their parameters (PX4's names where PX4 has one):

* GCS data link loss: no HEARTBEAT from any ground station (GCS and API links) for
  COM_DL_LOSS_T seconds, armed and in the air -> NAV_DLL_ACT (0 none, 1 HOLD, 2 RTL, 3 LAND).
  Never before a ground station was heard, never on the ground; cleared when a heartbeat comes
  back (the mode stays: the ground station decides what next).
* Offboard setpoint loss: OFFBOARD without a fresh setpoint for COM_OF_LOSS_T (simulated
  seconds, the vehicle's own check) -> HOLD.
* HIL (plant) link loss: no state from the plant for COM_HIL_LOSS_T seconds -> reported; the
  last command is held (the node keeps resending its last answer); when armed and it lasts
  COM_HIL_HOLD_T seconds more -> LAND, the controlled descent the vehicle flies as soon as
  states come back.
* Geofence breach (a FENCE plan is loaded, armed) -> GF_ACTION (0 none, 1 warning only,
  2 HOLD, 3 RTL, 5 LAND; PX4's 4, flight termination, is refused by ``params.check``).
* Constraint breach: the measured state outside the scenario's bounds (the safety protection
  algorithm's box) -> a warning and a flag; the controller's own protection does the rest.
* Controller failure: the vehicle core already switched to LAND (``vehicle.py``); here it
  becomes a visible flag.

Clock policy (design.md, checklist item 20): the link timers are wall seconds, not scaled by a
speed factor. Why: the heartbeats and states they time are sent at wall-clock rates; in
lockstep a silent plant means simulated time stops, so nothing simulated runs unguarded while
the timers run; in real time at speed-up S the plant flies on the held command for
S x COM_HIL_HOLD_T simulated seconds (the plant reports it). A flag clears only after its
condition has been absent for ``CLEAR_AFTER_S`` so a boundary graze does not flood STATUSTEXT.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
import numpy as np

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.modes import Mode
from autopilot.param_views import TypedView, param

CLEAR_AFTER_S = 1.0


class Flag(enum.IntFlag):
    """Active failsafes; the value is SYS_STATUS ``errors_count1`` (documented bits)."""

    NONE = 0
    GCS_LOSS = 1
    OFFBOARD_LOSS = 2
    HIL_LOSS = 4
    HIL_DESCENT = 8
    GEOFENCE = 16
    CONSTRAINT = 32
    CONTROLLER = 64


DLL_ACTIONS = {1: Mode.HOLD, 2: Mode.RTL, 3: Mode.LAND}
GF_ACTIONS = {2: Mode.HOLD, 3: Mode.RTL, 5: Mode.LAND}


@dataclass(frozen=True)
class Health:
    """What the failsafes look at. Silences are wall seconds since the last message (None:
    never heard, so no loss can be declared); breaches are words (None: fine)."""

    armed: bool = False
    airborne: bool = False
    gcs_silence_s: float | None = None
    hil_silence_s: float | None = None
    offboard_lost: bool = False
    fence_breach: str | None = None
    constraint_breach: str | None = None
    controller_errors: int = 0


@dataclass(frozen=True)
class FailsafeParams(TypedView):
    """The failsafes' parameters (a view of the table: ``FailsafeParams.from_params(store)``;
    each default is the table's)."""

    dl_loss_t_s: float = param("COM_DL_LOSS_T")
    dll_act: int = param("NAV_DLL_ACT")
    hil_loss_t_s: float = param("COM_HIL_LOSS_T")
    hil_hold_t_s: float = param("COM_HIL_HOLD_T")
    gf_action: int = param("GF_ACTION")


@dataclass(frozen=True)
class FailsafeState:
    """What ``evaluate`` remembers between calls."""

    active: Flag = Flag.NONE
    absent_since_s: dict = field(default_factory=dict)  # Flag -> when its condition ended
    controller_errors: int = 0
    controller_error_s: float = -math.inf


@dataclass(frozen=True)
class Decision:
    state: FailsafeState
    enter: Mode | None = None  # the mode to enter now (None: leave the mode alone)
    reason: str = ""  # why, for the mode change's STATUSTEXT
    events: tuple[tuple[int, str], ...] = ()

    @property
    def active(self) -> Flag:
        return self.state.active


def _conditions(h: Health, p: FailsafeParams, prev: FailsafeState, now_s: float
                ) -> dict[Flag, str]:
    """Each failsafe whose condition holds now, with its words."""
    out: dict[Flag, str] = {}
    if (h.armed and h.airborne and h.gcs_silence_s is not None
            and h.gcs_silence_s >= p.dl_loss_t_s):
        out[Flag.GCS_LOSS] = f"no GCS heartbeat for {h.gcs_silence_s:.1f} s"
    if h.offboard_lost:
        out[Flag.OFFBOARD_LOSS] = "offboard setpoints lost"
    if h.hil_silence_s is not None and h.hil_silence_s >= p.hil_loss_t_s:
        out[Flag.HIL_LOSS] = f"no state from the plant for {h.hil_silence_s:.1f} s"
        if h.armed and h.hil_silence_s >= p.hil_loss_t_s + p.hil_hold_t_s:
            out[Flag.HIL_DESCENT] = (f"plant silent {h.hil_silence_s:.1f} s, held "
                                     f"{p.hil_hold_t_s:g} s")
    if h.armed and h.fence_breach:
        out[Flag.GEOFENCE] = f"geofence breach: {h.fence_breach}"
    if h.armed and h.constraint_breach:
        out[Flag.CONSTRAINT] = f"constraint breach: {h.constraint_breach}"
    if h.controller_errors > prev.controller_errors or (
            now_s - prev.controller_error_s < CLEAR_AFTER_S):
        out[Flag.CONTROLLER] = f"controller failed ({h.controller_errors} errors)"
    return out


def _action(flag: Flag, p: FailsafeParams) -> tuple[Mode | None, str]:
    """The mode a failsafe's rising edge asks for, and the parameter that says so."""
    if flag is Flag.GCS_LOSS:
        return DLL_ACTIONS.get(p.dll_act), f"NAV_DLL_ACT {p.dll_act}"
    if flag is Flag.OFFBOARD_LOSS:
        return Mode.HOLD, "offboard loss"
    if flag is Flag.HIL_DESCENT:
        return Mode.LAND, "COM_HIL_HOLD_T"
    if flag is Flag.GEOFENCE:
        return GF_ACTIONS.get(p.gf_action), f"GF_ACTION {p.gf_action}"
    if flag is Flag.CONTROLLER:
        return Mode.LAND, "controller failure"
    return None, ""


# the most protective action wins when several failsafes rise at once
_SEVERITY = {None: 0, Mode.HOLD: 1, Mode.RTL: 2, Mode.LAND: 3}


def evaluate(prev: FailsafeState, h: Health, p: FailsafeParams, now_s: float) -> Decision:
    """The failsafes after ``prev`` given ``h`` at wall time ``now_s`` (see module docstring)."""
    cond = _conditions(h, p, prev, now_s)
    active = Flag.NONE
    absent = dict(prev.absent_since_s)
    events: list[tuple[int, str]] = []
    enter, reason = None, ""
    for flag in Flag:
        if flag is Flag.NONE:
            continue
        was = bool(prev.active & flag)
        if flag in cond:
            absent.pop(flag, None)
            active |= flag
            if not was:
                mode, why = _action(flag, p)
                tail = f": {mode.value}" if mode is not None else (
                    f" ({why}: no action)" if why.startswith(("NAV_DLL_ACT", "GF_ACTION"))
                    else "")
                sev = (d.MAV_SEVERITY_WARNING if flag is Flag.CONSTRAINT
                       else d.MAV_SEVERITY_CRITICAL)
                events.append((sev, f"Failsafe: {cond[flag]}{tail}"))
                if _SEVERITY[mode] > _SEVERITY[enter]:
                    enter, reason = mode, cond[flag]
        elif was:
            # links clear at once (the message is back); the rest after CLEAR_AFTER_S
            since = absent.setdefault(flag, now_s)
            if flag in (Flag.GCS_LOSS, Flag.HIL_LOSS, Flag.HIL_DESCENT) or \
                    now_s - since >= CLEAR_AFTER_S:
                absent.pop(flag, None)
                events.append((d.MAV_SEVERITY_NOTICE, f"Failsafe cleared: {_CLEARED[flag]}"))
            else:
                active |= flag
    errors_s = now_s if h.controller_errors > prev.controller_errors else prev.controller_error_s
    state = FailsafeState(active, absent, h.controller_errors, errors_s)
    return Decision(state, enter, reason, tuple(events))


_CLEARED = {Flag.GCS_LOSS: "ground station link regained",
            Flag.OFFBOARD_LOSS: "offboard setpoints back or mode changed",
            Flag.HIL_LOSS: "plant link regained", Flag.HIL_DESCENT: "plant link regained",
            Flag.GEOFENCE: "back inside the geofence",
            Flag.CONSTRAINT: "state back within its bounds",
            Flag.CONTROLLER: "controller running again"}


def constraint_breach(state, bounds) -> str | None:
    """The first channel of ``state`` (a ``VehicleState``) outside ``bounds`` (a
    ``control.base.Bounds`` at this instant), in words; None when within or unbounded."""
    if bounds is None or state is None:
        return None
    # plain floats: checked every control tick of a bounded scenario
    (n, e, dn), eul, flap = state.pos_ned_m.tolist(), state.euler_rad.tolist(), \
        state.flap_rad.tolist()
    values = {"pos_n_m": n, "pos_e_m": e, "pos_d_m": dn, "phi_rad": eul[0],
              "theta_rad": eul[1], "psi_rad": eul[2], "flap_a_rad": flap[0],
              "flap_b_rad": flap[1]}
    lo = np.asarray(bounds.lo, dtype=float).reshape(-1).tolist()
    hi = np.asarray(bounds.hi, dtype=float).reshape(-1).tolist()
    for j, name in enumerate(bounds.names):
        v = values.get(name)
        if v is None:
            continue
        if v < lo[j] or v > hi[j]:
            return f"{name} {v:.3g} outside [{lo[j]:.3g}, {hi[j]:.3g}]"
    return None
