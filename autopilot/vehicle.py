"""The pure vehicle core: modes, reference shaping and the controller, ticked at the control rate.

``Vehicle.tick(t_us, state)`` is the whole flight software minus I/O: the node calls it with each
HIL state (the plant's clock is the autopilot's clock) and sends the returned command. The
command-side methods (arm, set_mode, takeoff, ...) are what the protocol layer calls; each
returns ``(MAV_RESULT, reason)`` and never raises for bad input. Events (mode changes, takeoff
complete, landed, mission items reached, refusals) queue as ``(MAV_SEVERITY, text)`` for
STATUSTEXT (``drain_events``); mission items reached also queue as sequence numbers for
MISSION_ITEM_REACHED (``drain_reached``).

Conventions and choices (OURS):

* Time: controller time is ``t_us * 1e-6``; the shaper steps by the difference of successive
  ticks (clipped to [0, ``DT_MAX_S``]). The controller is built once (``make_controller``)
  and reset at each arming; its gain parameters follow the store at each tick, without a
  reset (``control/gain_params.LiveGains``).
* Arming (``guidance/arming.py``: the pre-arm checks, home, the mode armed into, the idle,
  trim and ground-idle outputs, the rotor run-up's ramp): ``arm`` applies its rules. Commands
  during the run-up are accepted and take effect after it.
* Landed (as ArduPilot's land_complete and PX4's land detector): an armed vehicle on the
  ground stays there in every mode that does not ask to climb (the rules are
  ``guidance/land_detector.py``: armed on the ground, or touched down, until a target above
  the ground). While landed it sends the ground idle command (``ground_idle_command``: the
  run-up's end point, thrust well below the weight, so no gust lifts it), its reference is the
  vehicle's own position at rest and the controller is reset every tick (its observers and
  integrators do not wind up against the ground; the update still runs, for its internals
  and its failure check). A climb request starts the controller and the shaper from the
  vehicle at rest, as the end of the run-up does. MAVLink's landed state reads ON_GROUND.
* Ground contact (as PX4 freezes its integrators while "maybe landed"): while armed and not
  yet landed, the vehicle within ``GROUND_CONTACT_M`` of the home height and not climbing, and
  the reference also at the ground (the first instants of a takeoff; touchdown, where LAND's
  reference keeps going down until it detects the landing), the controller is reset at every
  tick. ``ground_resets`` counts these resets and the landed ones. Known limit: safe_sodo
  still loses attitude at lift-off in gusts (see the report / the xfail test).
* Controller failure: an exception, or a non-finite, beyond-float32 or mis-shaped command,
  never escapes ``tick``. The rule is the HIL link's (``hil.command_problem``: finite float32)
  and is applied here, to each controller output, because only the vehicle can act on a bad
  command; every other command ``tick`` returns is built from the nominal model (idle, run-up,
  ground idle). The node sends what ``tick`` returns unchecked. A failure is counted and
  reported; the last good command is sent for this tick, the controller is reset at the
  current state, and the vehicle switches to LAND if airborne (or disarms if on the ground).
  Repeated failures in LAND keep the last good command (LAND is the safest thing the guidance
  can do; the GCS sees the ERROR texts and the failure count).
* Non-finite state: not passed to the controller; the last good command is held (idle when
  disarmed) and the count ``bad_states`` grows.
* Bounds: when the scenario gives a ``Trajectory`` with bounds, every reference, whatever mode
  made it, carries ``bounds.bounds_at(t_s)`` so the safety protection shapes it.
* Streamed reference (HELI_REFERENCE, ``offboard_reference``; ``guidance/reference_stream.py``):
  OFFBOARD and ALT_ATT fly a sample of the tick's instant as it is, past the shaper (which
  takes its state, so leaving the stream is smooth); ``awaits_reference`` tells the node to
  hold a tick whose sample has not come. An airborne start arms in flight whatever its height
  and in the mode set before its first state (how ``heli-gcs fly-scenario`` starts a scenario
  in OFFBOARD at t = 0).
* The altitude/attitude model (``flapping_attitude``) has no horizontal position: the modes
  that need one (the mode table's ``needs_position``) are refused with DENIED and a reason.
* Offboard setpoints (SET_POSITION_TARGET_LOCAL_NED, SET_ATTITUDE_TARGET, HELI_REFERENCE) are
  checked and converted by ``protocol/setpoints.py``; the vehicle stores what it returns. The
  MAVLink commands are decoded by ``protocol/vehicle_commands.py`` into the command methods.
* The mission and the fence (their items, the sequencer, whether the mission finished, the
  fence's shapes) are ``plans``, a ``guidance/mission_commands.MissionPlans`` with the rules
  of the mission commands; ``set_mission`` / ``set_fence`` / ``set_mission_current`` /
  ``mission_start`` here apply them and make the mode change a command implies. The mission
  server's calls into the vehicle and ArduPilot's home at seq 0 are
  ``protocol/vehicle_commands.plan_callbacks``.
* What other modules read or change goes through public methods and properties (``airborne``,
  ``set_failsafe_flags``, ``runup_active``, ``flight_mode``, ``plans``); no module outside
  this one touches a ``_`` attribute (tests/contract/test_vehicle_privacy.py).

Size (about 720 lines, over the ~500 of style.md, on purpose): what is left here is the tick
with its failure handling (about 170 lines), the snapshot, and the command methods the node
calls (arm, disarm, set_mode, takeoff, reposition, the offboard setpoints and the four
mission ones), each a state transition of the one flight state (mode object, run-up, home,
shaper, setpoints) that enters modes through ``_enter``; the rules they apply live beside it
(``guidance/arming.py``, ``guidance/modes.py``, ``guidance/land_detector.py``,
``guidance/mission_commands.py``, ``protocol/setpoints.py``, ``failsafe.py``), and the
mission's state is its own object. Moving the transitions out too would hand the mode object
and the run-up to another class, which the split removed.

Parameters are read through ``param_views.ParamReader`` (names, defaults, ranges and rules
are the table's, ``autopilot/params.py``); ``params`` may be any mapping (the node's parameter
store); missing names take the table's default.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import Any, Mapping

import numpy as np

from autopilot.control.base import ActuatorCmd, Bounds, Diag, Reference, VehicleState
from autopilot.control.gain_params import LiveGains
from autopilot.control.registry import make_controller
from autopilot.crossing_warning import CrossingWarner
from autopilot.failsafe import constraint_breach
from autopilot.guidance import mission as msn
from autopilot.guidance import arming
from autopilot.guidance.arming import INPUT_NAMES, ground_idle_command, idle_command
from autopilot.guidance.compiled_reference import CompiledTrajectory
from autopilot.guidance.land_detector import GROUND_CONTACT_M, LandDetector
from autopilot.guidance.mission_commands import MissionPlans
from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.modes import ROW, Mode, initial_mode, model_has_position
from autopilot.guidance.modes import (
    SEV_ERROR,
    SEV_INFO,
    SEV_WARNING,
    FlightMode,
    Hold,
    ModeContext,
    ModeParams,
    SetpointSource,
    make_mode,
)
from autopilot.guidance.reference import Trajectory
from autopilot.guidance.setpoint_filter import SetpointShaper, ShaperLimits
from autopilot.param_views import ParamReader
from autopilot.protocol import setpoints
from autopilot.protocol.hil import command_problem
from autopilot.snapshot import GeoOrigin, Snapshot

# MAV_RESULT, short names for the command methods' answers (the values are the dialect's)
ACCEPTED, DENIED, FAILED = d.MAV_RESULT_ACCEPTED, d.MAV_RESULT_DENIED, d.MAV_RESULT_FAILED

AIRBORNE_M = 0.5  # above home height: in the air (landed-state report)
DT_MAX_S = 0.05  # the shaper's step at most this (a pause in the states is not a jump)
CLIMBING_MPS = 0.1  # ground contact: not climbing faster than this (NED vz > -this)
TAKEOFF_ALT_MAX_M = 1000.0  # a takeoff altitude above home at most this
BAD_STATE_REPORTS = (1, 10, 100, 1000)  # the non-finite state counts that are reported
EVENTS_KEPT = 64  # STATUSTEXT events queued between drains (the oldest dropped beyond)
REACHED_KEPT = 256  # mission items reached queued between drains


class Vehicle:
    """The vehicle core (see the module docstring).

    Parameters
    ----------
    model_name : "six_dof" or "flapping_attitude"
    controller_name : a name of ``controller_names(model_name)``
    params : mapping name -> value (read at each use, so parameter changes take effect)
    origin : geodetic anchor of the local NED frame
    bounds : the scenario's trajectory whose bounds every reference carries, or None
    attitude_reference : a trajectory whose roll/pitch/yaw channels ALT_ATT tracks (the
        paper's attitude references), or None
    airborne_start : the scenario starts in flight (the papers' set-ups): arm, forced and in
        flight whatever the height, at the first valid state and hold there (or fly the mode
        set before that state: OFFBOARD on a streamed reference), as if the flight had been
        going on
    """

    def __init__(self, model_name: str, controller_name: str, params: Mapping[str, Any] | None,
                 origin: GeoOrigin, bounds: Trajectory | None = None,
                 attitude_reference: Trajectory | None = None, airborne_start: bool = False):
        if model_name not in INPUT_NAMES:
            raise ValueError(f"unknown model {model_name!r}; known: {sorted(INPUT_NAMES)}")
        self.model_name = model_name
        self.controller_name = controller_name
        self.params = ParamReader(params)
        self.controller = make_controller(controller_name, model_name)
        self.live_gains = LiveGains(self.controller, self.params)  # follows the gain params
        self.origin = origin
        # evaluated every tick: through the compiled reference (bit for bit the trajectory's)
        self.bounds = (CompiledTrajectory(bounds) if bounds is not None and bounds.bounds
                       else None)
        self.attitude_reference = (None if attitude_reference is None
                                   else CompiledTrajectory(attitude_reference))
        self.has_position = model_has_position(model_name)
        self.armed = False
        self.state: VehicleState | None = None
        self.t_us = 0
        self.home_ned_m = np.zeros(3)
        self.mode: Mode = initial_mode(self.has_position)
        self._mode_obj: FlightMode | None = None
        self.shaper = SetpointShaper()
        self.reference: Reference | None = None
        self._diag = Diag()  # the last controller update's internals (read at telemetry rates)
        self.setpoints = SetpointSource()
        self.plans = MissionPlans(origin, model_name, self.has_position)  # mission and fence
        self.fence_breach: str | None = None  # words, while outside the fence
        self.constraint_breach: str | None = None  # words, while outside the bounds
        self.offboard_lost = False  # OFFBOARD fell back to HOLD for lack of setpoints
        self.failsafe_flags = 0  # failsafe.Flag bits (set_failsafe_flags), reported in telemetry
        self._events: deque[tuple[int, str]] = deque(maxlen=EVENTS_KEPT)
        self._limits_warned = False
        self._refresh_limits()
        self._reached: deque[int] = deque(maxlen=REACHED_KEPT)
        self._last_cmd = idle_command(model_name)
        self._t_prev_s: float | None = None
        self.controller_errors = 0
        self.bad_states = 0
        self._runup_end_s: float | None = None  # set while the rotor runs up
        self.ground_resets = 0
        self.land_detector = LandDetector()
        self._armed_at_s = 0.0
        self._airborne_start = airborne_start
        self._crossing = CrossingWarner()  # one STATUSTEXT per predicted bound crossing

    # ----- helpers -------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6

    def _emit(self, severity: int, text: str) -> None:
        self._events.append((severity, text))

    def _refuse(self, result: int, reason: str) -> tuple[int, str]:
        self._emit(SEV_WARNING, reason)
        return result, reason

    def drain_events(self) -> list[tuple[int, str]]:
        """Queued (MAV_SEVERITY, text) events, oldest first; the queue is emptied."""
        out = list(self._events)
        self._events.clear()
        return out

    def drain_reached(self) -> list[int]:
        """Mission items reached since the last call (for MISSION_ITEM_REACHED)."""
        out = list(self._reached)
        self._reached.clear()
        return out

    def airborne(self) -> bool:
        """Higher than ``AIRBORNE_M`` above home (the failsafes and the landed state read it)."""
        return (self.state is not None
                and float(self.state.pos_ned_m[2]) < self.home_ned_m[2] - AIRBORNE_M)

    def alt_above_home_from_amsl(self, alt_amsl_m: float) -> float:
        """For commands that carry AMSL altitudes (NAV_TAKEOFF param7, DO_REPOSITION)."""
        return alt_amsl_m - (self.origin.alt_amsl_m - self.home_ned_m[2])

    def _context(self) -> ModeContext:
        return ModeContext(t_s=self.t_s, state=self.state, home_ned_m=self.home_ned_m,
                           params=self.params.view(ModeParams), mission=self.plans.sequencer,
                           setpoints=self.setpoints, shaper=self.shaper, current=self.reference,
                           has_position=self.has_position, emit=self._emit,
                           reached=self._reached.append,
                           attitude_reference=self.attitude_reference,
                           landed=self.armed and self.land_detector.landed)

    def _enter(self, mode: Mode, obj: FlightMode | None = None, announce: bool = True) -> None:
        """Switch modes (on_exit / on_enter when armed; just record when disarmed)."""
        running = self.armed and self._runup_end_s is None
        if running and self._mode_obj is not None:
            self._mode_obj.on_exit(self._context())
        changed = mode is not self.mode
        self.mode = mode
        self._mode_obj = obj or make_mode(mode)
        if running:  # during run-up the mode is entered when the run-up ends
            self._mode_obj.on_enter(self._context())
        if announce and changed:
            self._emit(SEV_INFO, f"Mode {mode.value}")

    def _mode_problem(self, mode: Mode, obj: FlightMode | None = None) -> str | None:
        if ROW[mode].needs_position and not self.has_position:
            return (f"mode {mode.value} needs horizontal position; the {self.model_name} model "
                    f"has none (use ALT_ATT, TAKEOFF or LAND)")
        if self.state is None:
            return f"mode {mode.value}: no vehicle state received yet"
        return (obj or make_mode(mode)).entry_problem(self._context())

    # ----- the tick ------------------------------------------------------------------------
    def tick(self, t_us: int, state: VehicleState) -> ActuatorCmd:
        """Advance to ``t_us`` with the measured ``state``; the command to hold until the next
        tick (the idle command while disarmed; see the module docstring)."""
        t_s = int(t_us) * 1e-6
        dt_s = 0.0 if self._t_prev_s is None else min(max(t_s - self._t_prev_s, 0.0), DT_MAX_S)
        self._t_prev_s = t_s
        self.t_us = int(t_us)
        if not state.is_finite():
            self.bad_states += 1
            if self.bad_states in BAD_STATE_REPORTS:
                self._emit(SEV_ERROR, f"non-finite vehicle state ({self.bad_states} so far)")
            return self._last_cmd if self.armed else idle_command(self.model_name)
        self.state = state
        self._refresh_gains(t_s)
        if self._airborne_start:
            self._airborne_start = False
            self._emit(SEV_INFO, "Airborne scenario start: arming in flight")
            self.arm(force=True, in_flight=True)
        if not self.armed:
            self.reference = None
            return idle_command(self.model_name)
        if self._runup_end_s is not None:
            if t_s < self._runup_end_s:
                self._last_cmd = arming.runup_command(self.model_name, t_s, self._armed_at_s,
                                                      self._runup_end_s)
                return self._last_cmd
            self._start_flight(t_s, state)
        self._refresh_limits()
        bounds = self.bounds.bounds_at(t_s) if self.bounds is not None else None
        self._check_limits(state, bounds)
        offboard_before = self.mode is Mode.OFFBOARD and not getattr(self._mode_obj, "guided",
                                                                      False)
        try:
            out = self._mode_obj.on_step(self._context())
        except Exception as exc:  # noqa: BLE001 - a guidance bug must not stop the loop
            self._emit(SEV_ERROR, f"mode {self.mode.value} failed ({type(exc).__name__}: "
                                  f"{exc})")
            fallback = (Mode.LAND if self.mode is not Mode.LAND
                        else initial_mode(self.has_position))
            self._enter(fallback)
            try:
                out = self._mode_obj.on_step(self._context())
            except Exception:  # noqa: BLE001
                return self._last_cmd
        landed = self.land_detector.update(t_s, state, float(self.home_ned_m[2]), out.target,
                                           touchdown=out.landed)
        ref = self.reference = self._reference(dt_s, state, out, bounds, landed)
        if landed or self._ground_contact(state, ref):
            try:
                self.controller.reset(t_s, state)
                self.ground_resets += 1
            except Exception:  # noqa: BLE001 - reported by the update below if it persists
                pass
        cmd = self._run_controller(t_s, state, ref)
        if landed and self.armed:
            cmd = self._last_cmd = ground_idle_command(self.model_name)
        if out.disarm:
            self._do_disarm("landed")
            return idle_command(self.model_name)
        if out.switch_to is not None and self.armed:
            if offboard_before and out.switch_to is Mode.HOLD:
                self.offboard_lost = True  # the offboard failsafe (failsafe.py) reports it
            if self.mode is Mode.MISSION:
                self.plans.left_mission()
            if isinstance(out.switch_to, FlightMode):
                self._enter(out.switch_to.kind, out.switch_to)
            else:
                self._enter(out.switch_to)
        return cmd

    def _reference(self, dt_s: float, state: VehicleState, out, bounds: Bounds | None,
                   landed: bool) -> Reference:
        """The tick's reference from the mode's output: at rest where it stands when landed
        (and no climb from it), a streamed sample as it is, else the shaper's step; a mode's
        attitude references replace the shaper's."""
        if landed:
            self.shaper.reset(state.pos_ned_m, float(state.euler_rad[2]))
            ref = self.shaper.reference(bounds)
        elif out.reference is not None:  # streamed (HELI_REFERENCE): flown as it is
            ref = replace(out.reference, bounds=bounds)
            self.shaper.sync(ref)  # leaving the stream continues from it
        else:
            ref = self.shaper.step(dt_s, out.target, bounds, state.pos_ned_m)
        if out.attitude is not None and not landed:
            euler, rate, acc = (np.asarray(a, dtype=float) for a in out.attitude)
            ref = Reference(ref.pos_ned_m, ref.vel_ned_mps, ref.acc_ned_mps2, euler, rate, acc,
                            bounds)
        return ref

    def _check_limits(self, state: VehicleState, bounds: Bounds | None) -> None:
        """Geofence and constraint breaches of the measured state (failsafe.py acts on them)."""
        fence = self.plans.fence
        self.fence_breach = fence.breach(state.pos_ned_m) if fence else None
        self.constraint_breach = constraint_breach(state, bounds)

    def failsafe_enter(self, mode: Mode, reason: str) -> None:
        """A failsafe's mode (``failsafe.evaluate``): entered whatever the mode's entry rules
        say, when armed; a model without horizontal position lands instead of HOLD/RTL."""
        if not self.armed or self.state is None:
            return
        if ROW[mode].needs_position and not self.has_position:
            mode = Mode.LAND
        if mode is self.mode and mode is not Mode.HOLD:
            return  # (HOLD is entered afresh: a reposition is a HOLD with a far target)
        self._emit(SEV_ERROR, f"Failsafe ({reason}): {mode.value}")
        self._enter(mode)

    def _refresh_gains(self, t_s: float) -> None:
        """The controller's gains from the parameters at the tick boundary, its states kept
        (``gain_params.LiveGains``: ramped); refused gains keep the old ones and say why."""
        problem = self.live_gains.refresh(self.params, t_s)
        if problem:
            self._emit(SEV_WARNING, problem)

    def _refresh_limits(self) -> None:
        """Shaper limits from the parameters at each tick (a PARAM_SET takes effect at once;
        the view is rebuilt only after a change); an invalid combination keeps the previous
        limits and says so once."""
        try:
            self.shaper.limits = self.params.view(ShaperLimits)
            self._limits_warned = False
        except ValueError as exc:
            if not self._limits_warned:
                self._emit(SEV_WARNING, f"reference limits unchanged: {exc}")
                self._limits_warned = True

    def _ground_contact(self, state: VehicleState, ref: Reference) -> bool:
        ground_d = self.home_ned_m[2]
        return bool(state.pos_ned_m[2] > ground_d - GROUND_CONTACT_M
                    and state.vel_ned_mps[2] > -CLIMBING_MPS
                    and ref.pos_ned_m[2] > ground_d - GROUND_CONTACT_M)

    def _run_controller(self, t_s: float, state: VehicleState, ref: Reference) -> ActuatorCmd:
        try:
            cmd, diag = self.controller.update(t_s, state, ref)
            u = np.asarray(cmd.u, dtype=float)
            # the rule of a command on its way out (hil.command_problem; module docstring)
            problem = command_problem(u)
            if u.shape != (len(INPUT_NAMES[self.model_name]),) or problem:
                raise ValueError(problem or f"bad command {u!r}: not the model's inputs")
        except Exception as exc:  # noqa: BLE001 - a controller failure must not stop the loop
            self.controller_errors += 1
            self._emit(SEV_ERROR, f"controller {self.controller_name} failed "
                                  f"({type(exc).__name__}: {exc}); count {self.controller_errors}")
            try:
                self.controller.reset(t_s, state)
            except Exception:  # noqa: BLE001
                pass
            if self.mode is not Mode.LAND:
                if self.airborne():
                    self._emit(SEV_ERROR, "controller failure: LAND")
                    self._enter(Mode.LAND)
                else:
                    self._do_disarm("controller failure on the ground")
                    return idle_command(self.model_name)
            return self._last_cmd
        self._diag = diag
        self._last_cmd = cmd
        predict = getattr(self.controller, "bound_warning", None)  # safe_sodo_sat predicts
        if predict is not None:
            text = self._crossing.update(t_s, predict())
            if text is not None:
                self._emit(SEV_WARNING, text)
        return cmd

    # ----- snapshot ------------------------------------------------------------------------
    def landed_state(self) -> int:
        if self.state is None:
            return d.MAV_LANDED_STATE_UNDEFINED
        if not self.armed:
            return d.MAV_LANDED_STATE_ON_GROUND
        if self.mode is Mode.TAKEOFF:
            return d.MAV_LANDED_STATE_TAKEOFF
        if self.land_detector.landed:
            return d.MAV_LANDED_STATE_ON_GROUND
        if self.mode is Mode.LAND:
            return (d.MAV_LANDED_STATE_LANDING if self.airborne() else
                    d.MAV_LANDED_STATE_ON_GROUND)
        return d.MAV_LANDED_STATE_IN_AIR if self.airborne() else d.MAV_LANDED_STATE_ON_GROUND

    @property
    def diag(self) -> dict[str, np.ndarray]:
        """The last controller update's internals (made now if the controller defers them)."""
        return self._diag.values

    def snapshot(self) -> Snapshot:
        return Snapshot(t_us=self.t_us, state=self.state, armed=self.armed, mode=self.mode,
                        landed_state=self.landed_state(), origin=self.origin,
                        home_ned_m=self.home_ned_m.copy(),
                        reference=self.reference if self.armed else None,
                        mission_seq=self.plans.current_seq(),
                        mission_total=len(self.plans.mission_items),
                        mission_state=self.plans.state(self.mode is Mode.MISSION and self.armed),
                        controller=self.controller_name,
                        diag=dict(self.diag),
                        # armed, nothing blocks arming; the checks cost ~0.1 ms, every tick
                        prearm_problems=() if self.armed else tuple(self.prearm_problems()),
                        failsafe_flags=int(self.failsafe_flags),
                        fence_loaded=self.plans.fence is not None)

    # ----- commands ------------------------------------------------------------------------
    def prearm_problems(self) -> list[str]:
        """In words, what blocks arming now (empty = armable; ``arming.prearm_problems``)."""
        # values outside the table's ranges and its cross-field rules (params.RULES: arming
        # is refused while one fails)
        return arming.prearm_problems(self.state, self.params.problems(self.model_name)
                                      if self.state is not None else [], self.mode,
                                      self._mode_problem, self.has_position,
                                      bool(self.plans.mission_items))

    def arm(self, force: bool = False, in_flight: bool = False) -> tuple[int, str]:
        """Arm (``force``: despite the pre-arm checks); ``in_flight``: the vehicle is flying
        whatever its height (an airborne scenario start, e.g. the 2018 paper's at z = 0):
        no run-up, not landed, home on the ground below (``guidance/arming.py``)."""
        if self.armed:
            return ACCEPTED, "already armed"
        if self.state is None or not self.state.is_finite():
            return self._refuse(DENIED, "Arming denied: no valid vehicle state")
        problems = self.prearm_problems()
        if problems and not force:
            return self._refuse(DENIED, "Arming denied: " + "; ".join(problems))
        try:
            self.controller.reset(self.t_s, self.state)
        except Exception as exc:  # noqa: BLE001
            return self._refuse(FAILED, f"Arming failed: controller reset: {exc}")
        self.home_ned_m, in_air = arming.home_at_arming(self.state.pos_ned_m, in_flight)
        self.armed = True
        self._armed_at_s = self.t_s
        self.land_detector.reset(landed=not in_air)
        runup_s = self.params["H_RSC_RUNUP_TIME"]
        self._runup_end_s = arming.runup_end_s(self.t_s, runup_s, in_air)
        self._emit(SEV_INFO, "Armed" + (" (forced)" if problems else ""))
        # the mode chosen while disarmed keeps its object (ArduCopter's GUIDED stays GUIDED)
        keep = self._mode_obj if getattr(self._mode_obj, "kind", None) is self.mode else None
        mode, note = arming.mode_after_arming(
            self.mode, bool(problems), self._mode_problem,
            self._mode_problem(self.mode, keep) if self.mode is Mode.OFFBOARD else None,
            self.has_position)
        if note:
            self._emit(SEV_INFO, note)
        keep = keep if mode is self.mode else None
        self._mode_obj = None
        self._enter(mode, keep, announce=mode is not self.mode)
        if self._runup_end_s is None:
            self._start_flight(self.t_s, self.state, reset_controller=False)
        else:
            self._emit(SEV_INFO, f"Rotor run-up {runup_s:.1f} s")
        return ACCEPTED, ""

    def _start_flight(self, t_s: float, state: VehicleState,
                      reset_controller: bool = True) -> None:
        """End of the run-up (or arming without one): controller, shaper and mode start here."""
        self._runup_end_s = None
        if reset_controller:
            self.controller.reset(t_s, state)
        self._refresh_limits()
        self.shaper.reset(state.pos_ned_m, float(state.euler_rad[2]))
        self.reference = self.shaper.reference()
        self._t_prev_s = t_s
        if self.mode is Mode.MISSION:
            self.plans.resume(self.home_ned_m, state.pos_ned_m)
        self._mode_obj.on_enter(self._context())

    def _do_disarm(self, why: str) -> None:
        if self._mode_obj is not None and self._runup_end_s is None:
            self._mode_obj.on_exit(self._context())
        self._runup_end_s = None
        self.armed = False
        self.reference = None
        self._emit(SEV_INFO, f"Disarmed ({why})")
        self.mode = initial_mode(self.has_position)
        self._mode_obj = None

    def disarm(self, force: bool = False) -> tuple[int, str]:
        if not self.armed:
            return ACCEPTED, "already disarmed"
        if self.airborne() and not force:
            return self._refuse(DENIED, "Disarming denied: in the air (land first, or force)")
        self._do_disarm("forced" if force else "command")
        return ACCEPTED, ""

    def set_mode(self, mode: Mode, obj: FlightMode | None = None) -> tuple[int, str]:
        """Enter ``mode`` (``obj``: a prepared mode object, e.g. ArduCopter's GUIDED flavour of
        OFFBOARD; default a fresh one)."""
        if self.armed and mode is self.mode:
            return ACCEPTED, ""
        obj = obj or make_mode(mode)
        if self.state is None and self._airborne_start:
            # an airborne start arms at its first state, in the mode chosen before it (checked
            # then, as a forced arm checks it: HOLD / ALT_ATT if it cannot be entered)
            self.mode, self._mode_obj = mode, obj
            self._emit(SEV_INFO, f"Mode {mode.value} at the airborne start")
            return ACCEPTED, ""
        problem = self._mode_problem(mode, obj)
        if problem is None and mode in (Mode.TAKEOFF, Mode.LAND, Mode.RTL) and not self.armed:
            problem = "not armed"
        if problem:
            return self._refuse(DENIED, f"mode {mode.value} denied: {problem}")
        if mode is Mode.MISSION and self.armed:
            self.plans.resume(self.home_ned_m, self.state.pos_ned_m)
        self._enter(mode, obj)
        self.offboard_lost = False
        return ACCEPTED, ""

    def takeoff(self, alt_m: float | None = None) -> tuple[int, str]:
        """Climb to ``alt_m`` above home; None or NaN (MAVSDK's "unset") = MIS_TAKEOFF_ALT."""
        if alt_m is not None and math.isnan(alt_m):
            alt_m = None
        if alt_m is not None and not (math.isfinite(alt_m) and 0.0 < alt_m <= TAKEOFF_ALT_MAX_M):
            return self._refuse(DENIED, f"takeoff denied: altitude {alt_m} m must be in "
                                        f"(0, {TAKEOFF_ALT_MAX_M:g}] above home")
        if not self.armed:
            return self._refuse(DENIED, "takeoff denied: not armed")
        self._enter(Mode.TAKEOFF, make_mode(Mode.TAKEOFF, alt_m=alt_m))
        return ACCEPTED, ""

    def land(self) -> tuple[int, str]:
        return self.set_mode(Mode.LAND)

    def return_to_launch(self) -> tuple[int, str]:
        return self.set_mode(Mode.RTL)

    def reposition(self, pos_ned_m, yaw_rad: float | None = None,
                   speed_mps: float | None = None) -> tuple[int, str]:
        """Fly to ``pos_ned_m`` (NaN components keep the current value) and hold there, facing
        ``yaw_rad`` [rad] (None or NaN: keep the heading; DO_REPOSITION's param4, radians as
        PX4 and MAVSDK send it: ``protocol/vehicle_commands.py``).
        ``speed_mps`` None or <= 0 means the cruise speed. The altitude/attitude model accepts
        an altitude-only reposition (north/east NaN) in ALT_ATT."""
        pos = np.asarray(pos_ned_m, dtype=float).reshape(3)
        if yaw_rad is not None and math.isnan(yaw_rad):
            yaw_rad = None  # MAVLink's NaN: keep the current heading
        if np.any(np.isinf(pos)) or (yaw_rad is not None and not math.isfinite(yaw_rad)) or (
                speed_mps is not None and not math.isfinite(speed_mps)):
            return self._refuse(DENIED, "reposition denied: non-finite position, yaw or speed")
        if np.nanmax(np.abs(pos), initial=0.0) > msn.MAX_RANGE_M:
            return self._refuse(DENIED, f"reposition denied: a coordinate beyond "
                                        f"{msn.MAX_RANGE_M / 1000:g} km of the origin")
        if not self.armed:
            return self._refuse(DENIED, "reposition denied: not armed")
        speed = speed_mps if speed_mps is not None and speed_mps > 0 else None
        if not self.has_position:
            if not np.all(np.isnan(pos[:2])) or np.isnan(pos[2]):
                return self._refuse(DENIED, f"reposition denied: the {self.model_name} model "
                                            f"has no horizontal position (altitude only)")
            if self.mode is not Mode.ALT_ATT:
                return self._refuse(DENIED, "reposition denied: altitude changes need ALT_ATT")
            self._mode_obj.set_down(pos[2])
            return ACCEPTED, ""
        self._enter(Mode.HOLD, Hold(pos, yaw_rad, speed), announce=self.mode is not Mode.HOLD)
        self._emit(SEV_INFO, "Reposition to N {:.1f} E {:.1f} D {:.1f}".format(
            *np.where(np.isnan(pos), self.shaper.stopping_point_ned_m(), pos)))
        return ACCEPTED, ""

    # ----- the mission and the fence (their state and rules: guidance/mission_commands.py) ---
    def set_mission(self, items: list[msn.MissionItem]) -> tuple[int, str]:
        """Replace the mission (from a completed upload); refused, old mission kept, if any
        item is invalid. The protocol layer may call ``mission.validate_items`` first for the
        MAV_MISSION_RESULT code."""
        problem = self.plans.mission_problem(items)
        if problem is not None:
            return self._refuse(DENIED, f"mission rejected: {problem}")
        if self.mode is Mode.MISSION and self.armed:
            self._enter(Mode.HOLD)
            self._emit(SEV_WARNING, "mission replaced in flight: holding")
        self.plans.replace_mission(items, self.params["NAV_ACC_RAD"])
        return ACCEPTED, ""

    def set_fence(self, items: list[msn.MissionItem]) -> tuple[int, str]:
        """Store fence items (validated) and enforce them from the next tick (GF_ACTION)."""
        problem = self.plans.replace_fence(items)
        if problem is not None:
            return self._refuse(DENIED, f"fence rejected: {problem}")
        return ACCEPTED, ""

    def set_mission_current(self, seq: int) -> tuple[int, str]:
        pos = self.state.pos_ned_m if self.state is not None else np.zeros(3)
        problem = self.plans.set_current(seq, self.home_ned_m, pos)
        if problem is not None:
            return self._refuse(DENIED, f"set current item denied: {problem}")
        if self.mode is Mode.MISSION and self.armed:
            self._enter(Mode.MISSION, announce=False)
        return ACCEPTED, ""

    def mission_start(self, first: int = 0, last: int = -1) -> tuple[int, str]:
        pos = self.state.pos_ned_m if self.state is not None else np.zeros(3)
        problem = self.plans.start(first, last, self.home_ned_m, pos)
        if problem is not None:
            return self._refuse(DENIED, f"mission start denied: {problem}")
        if self.armed:
            self._enter(Mode.MISSION)
        else:
            self.mode = Mode.MISSION
        return ACCEPTED, ""

    def offboard_position_target(self, t_s: float, type_mask: int, pos_ned_m, vel_ned_mps,
                                 acc_ned_mps2=None, yaw_rad: float = math.nan,
                                 yaw_rate_radps: float = math.nan) -> tuple[int, str]:
        """A SET_POSITION_TARGET_LOCAL_NED (already in the local NED frame; checked by
        ``setpoints.position_setpoint``). ``t_s`` is the time of receipt on the vehicle's
        clock (the simulated ``t_us * 1e-6``); COM_OF_LOSS_T counts from it. Refusals return
        DENIED without a STATUSTEXT (setpoints stream at tens of Hz)."""
        try:
            self.setpoints.position = setpoints.position_setpoint(
                t_s, type_mask, pos_ned_m, vel_ned_mps, yaw_rad, yaw_rate_radps,
                self.has_position, self.model_name)
        except setpoints.SetpointRefused as exc:
            return DENIED, str(exc)
        self.offboard_lost = False
        return ACCEPTED, ""

    def offboard_reference(self, t_us: int, pos_ned_m, vel_ned_mps, acc_ned_mps2, euler_rad,
                           euler_rate_radps, euler_acc_radps2, end: bool = False
                           ) -> tuple[int, str]:
        """A HELI_REFERENCE sample for control instant ``t_us`` (``reference_stream.py``):
        flown as it is in OFFBOARD and ALT_ATT. Refused (DENIED, no STATUSTEXT: samples stream
        at the control rate) when not finite or out of range; a repeated one is ignored."""
        try:
            sample = setpoints.reference_sample(
                t_us, pos_ned_m, vel_ned_mps, acc_ned_mps2, euler_rad, euler_rate_radps,
                euler_acc_radps2, end, self.has_position, self.model_name)
        except setpoints.SetpointRefused as exc:
            return DENIED, str(exc)
        self.setpoints.stream.push(sample)
        return ACCEPTED, ""

    def awaits_reference(self, t_us: int) -> bool:
        """Whether the tick of ``t_us`` waits for the reference stream: armed (or arming at an
        airborne start), in a mode that flies it, and the stream running without a sample for
        ``t_us`` yet (the node holds its answer to the plant meanwhile)."""
        return ((self.armed or self._airborne_start) and self.mode in (Mode.OFFBOARD, Mode.ALT_ATT)
                and self.setpoints.stream.waiting_for(t_us))

    def reference_stream_lost(self, t_us: int, waited_s: float) -> None:
        """The node waited ``waited_s`` of wall time for the sample of ``t_us`` in vain: the
        stream is lost (the modes fall back as when setpoints stop)."""
        self.setpoints.stream.lose()
        self._emit(SEV_WARNING, f"reference stream lost: no sample for t = {t_us * 1e-6:.3f} s "
                                f"within {waited_s:.1f} s of wall time")

    def offboard_attitude_target(self, t_s: float, type_mask: int, q_wxyz,
                                 body_rate_frd_radps=None, thrust: float = math.nan
                                 ) -> tuple[int, str]:
        """A SET_ATTITUDE_TARGET (checked by ``setpoints.attitude_setpoint``). Only the
        attitude-reference controllers use it (ALT_ATT of the altitude/attitude model);
        thrust 0..1 moves the held altitude (0.5 holds). Refusals: DENIED, no STATUSTEXT."""
        try:
            self.setpoints.attitude = setpoints.attitude_setpoint(
                t_s, type_mask, q_wxyz, thrust, self.has_position, self.controller_name,
                self.model_name)
        except setpoints.SetpointRefused as exc:
            return DENIED, str(exc)
        return ACCEPTED, ""

    # ----- what the node and the tests read or set ------------------------------------------
    def set_failsafe_flags(self, flags: int) -> None:
        """The active failsafes (``failsafe.Flag`` bits, decided by ``failsafe.evaluate`` in
        the node), reported in telemetry."""
        self.failsafe_flags = int(flags)

    @property
    def runup_active(self) -> bool:
        """Whether the rotor is running up (armed, the mode not started yet)."""
        return self._runup_end_s is not None

    @property
    def flight_mode(self) -> FlightMode | None:
        """The running mode's object (None while disarmed)."""
        return self._mode_obj
