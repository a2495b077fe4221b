"""Arming: the pre-arm checks, where home is set, the mode armed into, and the rotor run-up.

Pure functions of the state, the time and the parameters' verdicts: no clock, no socket, no
vehicle object (``Vehicle.arm`` / ``disarm`` / ``tick`` call them and apply the result). Here,
beside the other flight-state rules of ``guidance/`` (the land detector, the modes), because
arming is a rule about the vehicle's state and its outputs, not a MAVLink matter: the
COMPONENT_ARM_DISARM command and its force magic are decoded in ``protocol/vehicle_commands.py``.

Conventions and choices (OURS):

* Ground: the local frame's origin is on flat ground (down = 0 is the ground under home); "on
  the ground" for the pre-arm check means within ``GROUND_TOL_M`` of that height and slower
  than ``GROUND_SPEED_TOL_MPS``.
* Disarmed output (``idle_command``): all inputs zero for both models, which is zero main- and
  tail-rotor thrust and centred cyclic for ``six_dof`` and zero collective (no rotor lift in the
  model), centred cyclic and pedal for ``flapping_attitude``.
* Rotor run-up (as ArduPilot's heli RSC run-up): for H_RSC_RUNUP_TIME seconds after arming the
  output ramps open loop from idle to ``RUNUP_FRACTION`` of the nominal hover trim
  (``trim_command``, from the autopilot's own nominal model; ``runup_command``), then the
  vehicle resets the controller and starts the mode. Why: the controllers' disturbance
  observers see the commanded input as the applied one; a step from idle to hover thrust,
  which the actuators slew over ~0.2 s, winds them up (safe_sodo diverges from a zero-thrust
  start). The run-up's end point is also the landed output (``ground_idle_command``: thrust
  well below the weight, so no gust lifts it).
* Home is where the vehicle arms; armed in the air (forced, or an airborne scenario start),
  home is the ground below it and there is no run-up (the rotor is evidently turning).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from autopilot.control.base import ActuatorCmd, VehicleState
from autopilot.control.nominal import FlappingNominalModel, SixDofNominalModel
from autopilot.mavlink.modes import Mode, initial_mode

GROUND_TOL_M = 1.0  # pre-arm: within this height of the ground under home ...
GROUND_SPEED_TOL_MPS = 0.5  # ... and slower than this
RUNUP_FRACTION = 0.8  # run-up ends at this fraction of hover trim: firmly on the ground

INPUT_NAMES = {"six_dof": ("t_mr_n", "t_tr_n", "cyc_a", "cyc_b"),
               "flapping_attitude": ("delta_lat_rad", "delta_lon_rad", "delta_col_rad",
                                     "delta_ped_rad")}


def idle_command(model_name: str) -> ActuatorCmd:
    """The disarmed output (see the module docstring): all zero."""
    names = INPUT_NAMES[model_name]
    return ActuatorCmd(np.zeros(len(names)), names)


def trim_command(model_name: str) -> ActuatorCmd:
    """The nominal hover trim of the autopilot's own model copy (the run-up's end point):
    six_dof: T_mr = m g, T_tr = Q_mr(m g) / L_tr, cyclic centred; flapping_attitude:
    collective m g / Z_col, pedal cancelling its yaw coupling, cyclic centred."""
    names = INPUT_NAMES[model_name]
    if model_name == "six_dof":
        m = SixDofNominalModel()
        t_mr = m.mass_kg * m.g_mps2
        u = np.array([t_mr, float(m.rotor_torque_nm(t_mr)) / m.l_tr_m, 0.0, 0.0])
    else:
        f = FlappingNominalModel()
        col = f.mass_kg * f.g_mps2 / f.z_col_n_per_rad
        u = np.array([0.0, 0.0, col, -f.n_col_radps2_per_rad * col / f.n_ped_radps2_per_rad])
    return ActuatorCmd(u, names)


def ground_idle_command(model_name: str) -> ActuatorCmd:
    """The landed output (and the run-up's end point): the hover trim times
    ``RUNUP_FRACTION``, rotor turning, thrust below the weight, cyclic centred."""
    trim = trim_command(model_name)
    return ActuatorCmd(trim.u * RUNUP_FRACTION, trim.names)


def runup_command(model_name: str, t_s: float, start_s: float, end_s: float) -> ActuatorCmd:
    """The run-up's open-loop output at ``t_s`` [s]: a linear ramp from idle at ``start_s`` to
    the ground idle (``ground_idle_command``) at ``end_s``."""
    frac = (t_s - start_s) / max(end_s - start_s, 1e-9)
    u = trim_command(model_name).u * (RUNUP_FRACTION * min(max(frac, 0.0), 1.0))
    return ActuatorCmd(u, INPUT_NAMES[model_name])


def on_ground_problem(state: VehicleState) -> str | None:
    """Why ``state`` is not at rest on the ground under home, or None."""
    down = float(state.pos_ned_m[2])
    speed = float(np.linalg.norm(state.vel_ned_mps))
    if abs(down) > GROUND_TOL_M or speed > GROUND_SPEED_TOL_MPS:
        return f"not on the ground ({-down:.1f} m up, {speed:.1f} m/s)"
    return None


def prearm_problems(state: VehicleState | None, param_problems: list[str], mode: Mode,
                    mode_problem: Callable[[Mode], str | None], has_position: bool,
                    has_mission: bool) -> list[str]:
    """In words, what blocks arming now (empty = armable).

    ``param_problems``: the parameter table's verdict (values outside their ranges, failed
    cross-field rules); ``mode_problem(mode)``: why ``mode`` cannot be entered now, or None.
    OFFBOARD without setpoints may arm (ArduPilot users arm in GUIDED, then take off): it
    holds until setpoints come (``mode_after_arming``)."""
    if state is None:
        return ["no vehicle state received"]
    if not state.is_finite():
        return ["vehicle state not finite"]
    out = []
    ground = on_ground_problem(state)
    if ground:
        out.append(ground)
    out += param_problems
    if mode in (Mode.LAND, Mode.RTL, Mode.TAKEOFF):
        out.append(f"cannot arm in mode {mode.value}")
    else:
        problem = (None if mode is Mode.OFFBOARD and has_position else
                   mode_problem(mode) if mode is not Mode.MISSION else
                   None if has_mission else "no mission uploaded")
        if problem:
            out.append(f"cannot arm in mode {mode.value}: {problem}")
    return out


def home_at_arming(pos_ned_m, in_flight: bool) -> tuple[np.ndarray, bool]:
    """``(home_ned_m, in_air)`` for a vehicle arming at ``pos_ned_m``: home is where it arms;
    in the air (``in_flight``, or higher than ``GROUND_TOL_M``), the ground below it."""
    pos = np.array(pos_ned_m, dtype=float)
    in_air = in_flight or -pos[2] > GROUND_TOL_M
    return (np.array([pos[0], pos[1], 0.0]) if in_air else pos), in_air


def runup_end_s(t_s: float, runup_s: float, in_air: bool) -> float | None:
    """When the run-up that starts at arming (``t_s``) ends, or None for none: H_RSC_RUNUP_TIME
    ``runup_s`` <= 0, or armed in the air."""
    return t_s + runup_s if runup_s > 0 and not in_air else None


def mode_after_arming(mode: Mode, forced: bool, mode_problem: Callable[[Mode], str | None],
                      offboard_problem: str | None, has_position: bool) -> tuple[Mode, str]:
    """The mode armed into and a note for the ground ("" for none): the mode chosen while
    disarmed, unless a forced arm cannot enter it or it is LAND / RTL (then HOLD, or ALT_ATT
    without horizontal position); OFFBOARD without fresh setpoints (``offboard_problem``)
    holds."""
    if (forced and mode_problem(mode)) or mode in (Mode.LAND, Mode.RTL):
        return initial_mode(has_position), ""
    if mode is Mode.OFFBOARD and offboard_problem:
        return Mode.HOLD, "no offboard setpoints yet: holding"
    return mode, ""
