"""Flight modes with a lifecycle (PX4 navigator style, without the pointer to the whole vehicle).

Each mode has ``on_enter(ctx)``, ``on_step(ctx) -> ModeOutput`` and ``on_exit(ctx)``; the context
is narrow: time, state, home, a parameter view, the mission sequencer, the offboard setpoints,
the shaper's current reference and an ``emit(severity, text)`` for STATUSTEXT; the parameters
a mode reads are the fields of ``ModeParams`` (a typed view of the table). A mode returns a
``Target`` for the shaper (the usual case) and may override the attitude references (ALT_ATT),
ask for another mode (``switch_to``), report a touchdown (``landed``) or ask to disarm (LAND
after touchdown). Whether a landed vehicle leaves the ground is the land detector's rule
(``land_detector.py``): a mode asks to climb by its target's height.

Behaviour (numbers are parameters, declared with defaults in ``autopilot/params.py``):

* HOLD: hold the position and heading where entered (the shaper's stopping point, so entering
  at speed brakes smoothly), or a commanded position (reposition).
* TAKEOFF: climb vertically to MIS_TAKEOFF_ALT above home (or the commanded altitude); within
  TAKEOFF_TOL_M of it: "Takeoff complete", then HOLD (ALT_ATT for a model without horizontal
  position).
* LAND (as ArduPilot's and PX4's): brake and hold the horizontal point where the landing
  began (the vehicle's position when LAND was accepted; RTL's home, a mission's NAV_LAND
  point) at the entry height until the vehicle is within LAND_ALIGN_M of it and slower than
  LAND_ALIGN_MPS horizontally (at most LAND_ALIGN_TIMEOUT_S), then descend on it at
  LND_SPEED; touchdown when the vertical speed stays below LAND_VZ_TOL_MPS, the vehicle
  descends no further than LAND_STILL_M, within LAND_NEAR_GROUND_M of the home height, for
  COM_DISARM_LAND seconds: "Landed", disarm (a negative COM_DISARM_LAND: "Landed" after 1 s,
  and it stays armed on the ground, landed).
* RTL: climb (never descend) to RTL_RETURN_ALT above home, fly home at cruise speed, then LAND
  on home. Entered on the ground (landed), it stays there (PX4's "already landed").
* MISSION: the sequencer (``mission.MissionSequencer``): acceptance radius NAV_ACC_RAD, hold
  and loiter times, speed changes; each item reached is reported; at the end HOLD, LAND or RTL
  as the last item says.
* OFFBOARD: tracks the latest SET_POSITION_TARGET_LOCAL_NED (position, velocity or both per
  axis, from the type_mask ignore bits); HOLD when setpoints stop for COM_OF_LOSS_T; entry is
  refused before any fresh setpoint. As ArduCopter's GUIDED (``Offboard(guided=True)``, the
  ArduPilot identity) it may be entered without setpoints and holds, staying in the mode, while
  none are fresh.
* Streamed reference (HELI_REFERENCE, ``reference_stream.py``): in OFFBOARD, and in ALT_ATT,
  a stream that covers the control instant comes first and is flown as it is, unshaped (the
  experiment a ground station runs on the vehicle's clock, ``heli-gcs fly-scenario``); it
  counts as a fresh setpoint for entering OFFBOARD. When it ends OFFBOARD falls back to HOLD
  as when setpoints stop, ALT_ATT holds the last sample's height.
* ALT_ATT: altitude hold (MIS_TAKEOFF_ALT when entered on the ground, else where entered; an
  attitude setpoint's thrust moves it like PX4's ALTCTL stick) plus roll/pitch/yaw references
  from a fresh SET_ATTITUDE_TARGET or else the scenario's attitude reference (time counted from
  lift-off, so the paper's signals start in the air), else level at the entry heading.

One file (about 530 lines): one class per mode of the one mode table, each small.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from autopilot.control.base import Reference, VehicleState
from autopilot.guidance.mission import MissionSequencer
from autopilot.mavlink.modes import Mode
from autopilot.guidance.reference import Trajectory
from autopilot.guidance.reference_stream import ReferenceStream
from autopilot.guidance.setpoint_filter import SetpointShaper, Target
from autopilot.mavlink.codec import dialect as _d
from autopilot.param_views import TypedView, param

# MAV_SEVERITY, short names for the events the modes emit (the values are the dialect's)
SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = (
    _d.MAV_SEVERITY_CRITICAL, _d.MAV_SEVERITY_ERROR, _d.MAV_SEVERITY_WARNING,
    _d.MAV_SEVERITY_NOTICE, _d.MAV_SEVERITY_INFO)

TAKEOFF_TOL_M = 0.5          # takeoff done within this height of the target
LAND_VZ_TOL_MPS = 0.25       # touchdown: vertical speed below this
LAND_STILL_M = 0.15          # ... and no further descent than this over the window
LAND_NEAR_GROUND_M = 1.0     # ... within this height of home
RTL_HOME_TOL_M = 1.0         # RTL: over home within this horizontal distance
LAND_ALIGN_M = 0.5           # LAND descends once within this of its point ...
LAND_ALIGN_MPS = 0.3         # ... and slower than this horizontally ...
LAND_ALIGN_TIMEOUT_S = 20.0  # ... or after this long braking (in strong wind)


@dataclass(frozen=True)
class ModeParams(TypedView):
    """Every parameter the modes read (a view of the table, defaults the table's)."""

    takeoff_alt_m: float = param("MIS_TAKEOFF_ALT")
    land_speed_mps: float = param("LND_SPEED")
    disarm_land_s: float = param("COM_DISARM_LAND")
    rtl_return_alt_m: float = param("RTL_RETURN_ALT")
    offboard_loss_s: float = param("COM_OF_LOSS_T")
    climb_max_mps: float = param("MPC_Z_VEL_MAX_UP")


@dataclass(frozen=True)
class PositionSetpoint:
    """A validated SET_POSITION_TARGET_LOCAL_NED: NaN marks an ignored component."""

    t_s: float
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    yaw_rad: float | None
    yaw_rate_radps: float | None


@dataclass(frozen=True)
class AttitudeSetpoint:
    """A validated SET_ATTITUDE_TARGET: ZYX Euler angles [rad], thrust 0..1 (None if ignored)."""

    t_s: float
    euler_rad: np.ndarray
    thrust: float | None


@dataclass
class SetpointSource:
    """The latest offboard setpoints (the vehicle fills it; modes read it)."""

    position: PositionSetpoint | None = None
    attitude: AttitudeSetpoint | None = None
    stream: ReferenceStream = field(default_factory=ReferenceStream)  # HELI_REFERENCE

    def fresh_position(self, t_s: float, timeout_s: float) -> PositionSetpoint | None:
        sp = self.position
        return sp if sp is not None and t_s - sp.t_s <= timeout_s else None

    def fresh_attitude(self, t_s: float, timeout_s: float) -> AttitudeSetpoint | None:
        sp = self.attitude
        return sp if sp is not None and t_s - sp.t_s <= timeout_s else None


@dataclass
class ModeContext:
    """What a mode may see and do (nothing else of the vehicle)."""

    t_s: float
    state: VehicleState
    home_ned_m: np.ndarray
    params: ModeParams
    mission: MissionSequencer | None
    setpoints: SetpointSource
    shaper: SetpointShaper               # read through the two properties below
    current: Reference | None            # the tick's last reference, None before the first
    has_position: bool                   # False for the altitude/attitude model
    emit: Callable[[int, str], None]
    reached: Callable[[int], None]       # report a mission item reached
    attitude_reference: Trajectory | None = None
    landed: bool = False                 # the land detector's flag (armed, on the ground)

    # (computed when a mode reads them: most modes' steps read neither)
    @property
    def reference(self) -> Reference:
        """The reference now: the tick's last, else the shaper's."""
        return self.current if self.current is not None else self.shaper.reference()

    @property
    def stopping_point_ned_m(self) -> np.ndarray:
        """Where the reference would brake to (``SetpointShaper.stopping_point_ned_m``)."""
        return self.shaper.stopping_point_ned_m()


@dataclass
class ModeOutput:
    target: Target
    attitude: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # euler, rate, acc
    switch_to: "Mode | FlightMode | None" = None  # a Mode, or a mode object to enter
    reference: Reference | None = None  # a streamed reference, flown as it is (no shaping)
    landed: bool = False  # the mode detected a touchdown (LAND)
    disarm: bool = False


class FlightMode:
    """Base of every mode: the lifecycle; ``kind`` is its row in the mode table."""

    kind: Mode

    def on_enter(self, ctx: ModeContext) -> None: ...

    def on_step(self, ctx: ModeContext) -> ModeOutput:
        raise NotImplementedError

    def on_exit(self, ctx: ModeContext) -> None: ...

    def entry_problem(self, ctx: ModeContext) -> str | None:
        """Why this mode cannot be entered now (None if it can)."""
        return None


def _yaw(ctx: ModeContext) -> float:
    return float(ctx.reference.euler_rad[2])


def _streamed(ctx: ModeContext) -> ModeOutput | None:
    """The streamed reference of this control instant (``reference_stream.py``) as a mode's
    output (its target, for the land detector and the shaper's stopping point, the reference
    itself), or None when no stream covers it."""
    ref = ctx.setpoints.stream.reference_at(round(ctx.t_s * 1e6))
    if ref is None:
        return None
    return ModeOutput(Target(ref.pos_ned_m, vel_ned_mps=ref.vel_ned_mps,
                             yaw_rad=float(ref.euler_rad[2])), reference=ref)


class Hold(FlightMode):
    """Hold where entered, or at a commanded position (reposition)."""

    kind = Mode.HOLD

    def __init__(self, pos_ned_m=None, yaw_rad: float | None = None,
                 speed_mps: float | None = None):
        self._cmd = None if pos_ned_m is None else np.array(pos_ned_m, dtype=float)
        self._cmd_yaw, self._speed = yaw_rad, speed_mps
        self.pos_ned_m = np.zeros(3)
        self.yaw_rad = 0.0

    def on_enter(self, ctx):
        here = ctx.stopping_point_ned_m
        self.pos_ned_m = here.copy() if self._cmd is None else np.where(
            np.isnan(self._cmd), here, self._cmd)
        self.yaw_rad = _yaw(ctx) if self._cmd_yaw is None else self._cmd_yaw

    def on_step(self, ctx):
        return ModeOutput(Target(self.pos_ned_m, yaw_rad=self.yaw_rad, speed_mps=self._speed))


class Takeoff(FlightMode):
    """Vertical climb to the takeoff altitude above home, then HOLD (or ALT_ATT)."""

    kind = Mode.TAKEOFF

    def __init__(self, alt_m: float | None = None):
        self.alt_m = alt_m
        self.pos_ned_m = np.zeros(3)

    def on_enter(self, ctx):
        alt = ctx.params.takeoff_alt_m if self.alt_m is None else self.alt_m
        self.alt_m = alt
        self.pos_ned_m = np.array([ctx.state.pos_ned_m[0], ctx.state.pos_ned_m[1],
                                   ctx.home_ned_m[2] - alt])
        self.yaw_rad = _yaw(ctx)
        ctx.emit(SEV_INFO, f"Takeoff to {alt:.1f} m")

    def on_step(self, ctx):
        out = ModeOutput(Target(self.pos_ned_m, yaw_rad=self.yaw_rad))
        if abs(ctx.state.pos_ned_m[2] - self.pos_ned_m[2]) < TAKEOFF_TOL_M:
            ctx.emit(SEV_INFO, "Takeoff complete")
            # hold the takeoff point itself (not the stopping point of a still-climbing reference)
            out.switch_to = (Hold(self.pos_ned_m, self.yaw_rad) if ctx.has_position
                             else AltAtt(alt_m=self.alt_m))
        return out


class Land(FlightMode):
    """Brake, hold the landing point, descend on it at LND_SPEED, detect touchdown, disarm.

    ``pos_ne_m``: the horizontal point to land on (default: where the vehicle is at entry)."""

    kind = Mode.LAND

    def __init__(self, pos_ne_m=None):
        self._point = None if pos_ne_m is None else np.array(pos_ne_m, dtype=float).reshape(2)

    def on_enter(self, ctx):
        here = ctx.state.pos_ned_m
        point = (np.array(here[:2], dtype=float) if self._point is None or not ctx.has_position
                 else self._point)
        # braking: hold the point at the height the reference can stop at
        self.hold_ned_m = np.array([point[0], point[1], ctx.stopping_point_ned_m[2]])
        self.pos_ned_m = np.array([point[0], point[1], math.nan])  # vertical: velocity-controlled
        self.yaw_rad = _yaw(ctx)
        self.descending = ctx.landed or not ctx.has_position
        self._t_enter_s = ctx.t_s
        self._still_since_s: float | None = None
        self._still_down_m = 0.0
        self.landed = False
        ctx.emit(SEV_INFO, f"Landing at N {point[0]:.2f} E {point[1]:.2f}" if ctx.has_position
                 else "Landing")

    def _aligned(self, ctx) -> bool:
        pos, vel = ctx.state.pos_ned_m, ctx.state.vel_ned_mps
        return (math.hypot(pos[0] - self.pos_ned_m[0], pos[1] - self.pos_ned_m[1]) < LAND_ALIGN_M
                and math.hypot(vel[0], vel[1]) < LAND_ALIGN_MPS)

    def on_step(self, ctx):
        if not self.descending:
            if self._aligned(ctx) or ctx.t_s - self._t_enter_s >= LAND_ALIGN_TIMEOUT_S:
                self.descending = True
            else:
                return ModeOutput(Target(self.hold_ned_m, yaw_rad=self.yaw_rad))
        speed = ctx.params.land_speed_mps
        out = ModeOutput(Target(self.pos_ned_m, vel_ned_mps=np.array([0.0, 0.0, speed]),
                                yaw_rad=self.yaw_rad, descent_mps=speed))
        down, vz = float(ctx.state.pos_ned_m[2]), float(ctx.state.vel_ned_mps[2])
        disarm_s = ctx.params.disarm_land_s
        near = down > ctx.home_ned_m[2] - LAND_NEAR_GROUND_M
        if near and abs(vz) < LAND_VZ_TOL_MPS:
            if self._still_since_s is None:
                self._still_since_s, self._still_down_m = ctx.t_s, down
            elif down - self._still_down_m > LAND_STILL_M:  # still descending: restart
                self._still_since_s, self._still_down_m = ctx.t_s, down
            elif ctx.t_s - self._still_since_s >= (disarm_s if disarm_s > 0 else 1.0):
                if not self.landed:
                    self.landed = True
                    ctx.emit(SEV_INFO, "Landed")
                out.landed = True
                out.disarm = disarm_s >= 0  # negative COM_DISARM_LAND: stay armed on the ground
        else:
            self._still_since_s = None
        return out


class ReturnToLaunch(FlightMode):
    """Climb to RTL_RETURN_ALT (never descend), fly home at cruise speed, then LAND on home;
    entered on the ground (landed), stay there."""

    kind = Mode.RTL

    def on_enter(self, ctx):
        sp = ctx.stopping_point_ned_m
        self.yaw_rad = _yaw(ctx)
        if ctx.landed:
            self.phase = "landed"
            here = ctx.state.pos_ned_m
            self.climb_pos_ned_m = np.array([here[0], here[1], ctx.home_ned_m[2]])
            self.down_m = float(ctx.home_ned_m[2])
            ctx.emit(SEV_INFO, "RTL: already landed, staying on the ground")
            return
        self.down_m = min(float(ctx.state.pos_ned_m[2]),
                          float(ctx.home_ned_m[2] - ctx.params.rtl_return_alt_m))
        self.climb_pos_ned_m = np.array([sp[0], sp[1], self.down_m])
        self.phase = "climb"
        ctx.emit(SEV_INFO, f"Returning to launch at {ctx.home_ned_m[2] - self.down_m:.1f} m")

    def on_step(self, ctx):
        pos = ctx.state.pos_ned_m
        if self.phase == "landed":
            return ModeOutput(Target(self.climb_pos_ned_m, yaw_rad=self.yaw_rad))
        if self.phase == "climb":
            if abs(pos[2] - self.down_m) < TAKEOFF_TOL_M:
                self.phase = "return"
            return ModeOutput(Target(self.climb_pos_ned_m, yaw_rad=self.yaw_rad))
        home = np.array([ctx.home_ned_m[0], ctx.home_ned_m[1], self.down_m])
        out = ModeOutput(Target(home, yaw_rad=self.yaw_rad))
        if (math.hypot(pos[0] - home[0], pos[1] - home[1]) < RTL_HOME_TOL_M
                and math.hypot(ctx.state.vel_ned_mps[0], ctx.state.vel_ned_mps[1]) < 0.5):
            ctx.emit(SEV_INFO, "Home reached, landing")
            out.switch_to = Land(home[:2])
        return out


class MissionMode(FlightMode):
    """Fly the mission through the sequencer."""

    kind = Mode.MISSION

    def entry_problem(self, ctx):
        if ctx.mission is None or not ctx.mission.items:
            return "no mission uploaded"
        if ctx.mission.done:
            return "mission already finished; set the current item or start it again"
        return None

    def on_enter(self, ctx):
        self._hold = ctx.stopping_point_ned_m.copy()
        self.yaw_rad = _yaw(ctx)
        ctx.emit(SEV_INFO, f"Mission started at item {ctx.mission.current}")

    def on_step(self, ctx):
        step = ctx.mission.step(ctx.t_s, ctx.state.pos_ned_m, ctx.state.vel_ned_mps)
        for seq in step.reached:
            ctx.reached(seq)
            ctx.emit(SEV_INFO, f"Mission item {seq} reached")
        if step.leg is not None:
            self._hold = step.leg.pos_ned_m
            if step.leg.yaw_rad is not None:
                self.yaw_rad = step.leg.yaw_rad
        out = ModeOutput(Target(self._hold, yaw_rad=self.yaw_rad,
                                speed_mps=None if step.leg is None else step.leg.speed_mps))
        if step.finished is not None:
            ctx.emit(SEV_INFO, f"Mission finished: {step.finished}")
            # a NAV_LAND item lands on its own point (the leg flown to it)
            out.switch_to = (Land(self._hold[:2]) if step.finished == "LAND"
                             else Mode[step.finished])
        return out


class Offboard(FlightMode):
    """Track external position/velocity setpoints; HOLD when they stop.

    ``guided=True`` is ArduCopter's GUIDED (the ArduPilot identity, where GUIDED decodes to
    OFFBOARD): entered without a setpoint it holds where it is, and when setpoints stop it holds
    there and stays in the mode, as ArduCopter does (MAVProxy's ``mode GUIDED``, and MAVSDK,
    which switches an ArduPilot vehicle to GUIDED before takeoff and goto)."""

    kind = Mode.OFFBOARD

    def __init__(self, guided: bool = False):
        self.guided = guided
        self.yaw_rad = 0.0
        self._hold_ned_m: np.ndarray | None = None  # guided, no fresh setpoint: hold here

    def entry_problem(self, ctx):
        if self.guided or ctx.setpoints.stream.reference_at(round(ctx.t_s * 1e6)) is not None:
            return None
        if ctx.setpoints.fresh_position(ctx.t_s, ctx.params.offboard_loss_s) is None:
            return "no offboard setpoint received in the last COM_OF_LOSS_T seconds"
        return None

    def on_enter(self, ctx):
        self.yaw_rad = _yaw(ctx)
        self._hold_ned_m = None

    def on_step(self, ctx):
        streamed = _streamed(ctx)  # a HELI_REFERENCE stream comes first
        if streamed is not None:
            self.yaw_rad = float(streamed.reference.euler_rad[2])
            return streamed
        sp = ctx.setpoints.fresh_position(ctx.t_s, ctx.params.offboard_loss_s)
        if sp is None and self.guided:
            if self._hold_ned_m is None:
                self._hold_ned_m = ctx.stopping_point_ned_m.copy()
            return ModeOutput(Target(self._hold_ned_m, yaw_rad=self.yaw_rad))
        self._hold_ned_m = None
        if sp is None:
            ctx.emit(SEV_WARNING, "Offboard setpoints lost: holding")
            return ModeOutput(Target(ctx.stopping_point_ned_m, yaw_rad=self.yaw_rad),
                              switch_to=Mode.HOLD)
        vel = np.nan_to_num(sp.vel_ned_mps, nan=0.0)
        pos = sp.pos_ned_m.copy()
        # an axis with neither position nor velocity holds where the reference is
        unset = np.isnan(pos) & np.isnan(sp.vel_ned_mps)
        pos[unset] = ctx.reference.pos_ned_m[unset]
        if sp.yaw_rad is not None:
            self.yaw_rad = sp.yaw_rad
            return ModeOutput(Target(pos, vel_ned_mps=vel, yaw_rad=self.yaw_rad))
        if sp.yaw_rate_radps is not None:
            return ModeOutput(Target(pos, vel_ned_mps=vel, yaw_rate_radps=sp.yaw_rate_radps))
        return ModeOutput(Target(pos, vel_ned_mps=vel, yaw_rad=self.yaw_rad))


class AltAtt(FlightMode):
    """Altitude hold plus roll/pitch/yaw references (the altitude/attitude model's mode)."""

    kind = Mode.ALT_ATT
    LIFTOFF_M = 1.0  # attitude references start this high above home

    def __init__(self, alt_m: float | None = None):
        self._alt_cmd = alt_m

    def set_down(self, down_m: float) -> None:
        """Change the held height (reposition with only an altitude)."""
        self.down_m = float(down_m)

    def on_enter(self, ctx):
        down = float(ctx.state.pos_ned_m[2])
        on_ground = down > ctx.home_ned_m[2] - self.LIFTOFF_M
        if self._alt_cmd is not None:
            self.down_m = ctx.home_ned_m[2] - self._alt_cmd
        elif on_ground:
            self.down_m = ctx.home_ned_m[2] - ctx.params.takeoff_alt_m
        else:
            self.down_m = float(ctx.stopping_point_ned_m[2])
        self.yaw_rad = _yaw(ctx)
        self.north_east = ctx.state.pos_ned_m[:2].copy()
        self._t_last_s = ctx.t_s
        self._airborne_since_s: float | None = None if on_ground else ctx.t_s
        self._rp = tuple(float(a) for a in ctx.reference.euler_rad[:2])  # roll, pitch
        self._rp_rate = self._rp_acc = (0.0, 0.0)

    PREFILTER_RADPS = 10.0

    def _prefilter(self, target_rad, dt_s: float) -> None:
        """One control period of the roll/pitch prefilter towards ``target_rad`` (2,), in
        plain floats (every tick of the 1 kHz case; numpy on 2-vectors cost more to call)."""
        w = self.PREFILTER_RADPS
        ww, w2 = w * w, 2.0 * w
        n = max(1, int(math.ceil(dt_s / 0.002)))  # sub-steps keep the explicit step stable
        h = dt_s / n
        t0, t1 = float(target_rad[0]), float(target_rad[1])
        (r0, r1), (v0, v1) = self._rp, self._rp_rate
        for _ in range(n):
            a0, a1 = ww * (t0 - r0) - w2 * v0, ww * (t1 - r1) - w2 * v1
            r0, r1 = r0 + h * v0, r1 + h * v1
            v0, v1 = v0 + h * a0, v1 + h * a1
        self._rp, self._rp_rate = (r0, r1), (v0, v1)
        self._rp_acc = (ww * (t0 - r0) - w2 * v0, ww * (t1 - r1) - w2 * v1)

    def on_step(self, ctx):
        dt = max(ctx.t_s - self._t_last_s, 0.0)
        self._t_last_s = ctx.t_s
        streamed = _streamed(ctx)  # a HELI_REFERENCE stream comes first; then hold its end
        if streamed is not None:
            self.down_m = float(streamed.reference.pos_ned_m[2])
            self.yaw_rad = float(streamed.reference.euler_rad[2])
            return streamed
        timeout = ctx.params.offboard_loss_s
        sp = ctx.setpoints.fresh_attitude(ctx.t_s, timeout)
        if sp is not None and sp.thrust is not None:
            # thrust 0.5 holds; 0 / 1 descend / climb at the shaper's limits (ALTCTL stick)
            rate = (sp.thrust - 0.5) * 2.0 * ctx.params.climb_max_mps
            self.down_m = min(self.down_m - rate * dt, float(ctx.home_ned_m[2]))
        if self._airborne_since_s is None and (
                ctx.state.pos_ned_m[2] < ctx.home_ned_m[2] - self.LIFTOFF_M):
            self._airborne_since_s = ctx.t_s
        pos = np.array([self.north_east[0], self.north_east[1], self.down_m])
        zero = np.zeros(3)
        if sp is not None:
            # a setpoint is a step: smooth roll/pitch through a critically damped 2nd-order
            # prefilter (the 2018 paper's omega_f), yaw through the shaper
            self.yaw_rad = float(sp.euler_rad[2])
            self._prefilter(sp.euler_rad[:2], dt)
            euler = np.array([self._rp[0], self._rp[1], ctx.reference.euler_rad[2]])
            rate = np.array([self._rp_rate[0], self._rp_rate[1], ctx.reference.euler_rate_radps[2]])
            acc = np.array([self._rp_acc[0], self._rp_acc[1], ctx.reference.euler_acc_radps2[2]])
            return ModeOutput(Target(pos, yaw_rad=self.yaw_rad), attitude=(euler, rate, acc))
        self._prefilter((0.0, 0.0), dt)
        traj = ctx.attitude_reference
        if traj is not None and self._airborne_since_s is not None:
            r = traj.at(ctx.t_s - self._airborne_since_s)
            return ModeOutput(Target(pos, yaw_rad=float(r.euler_rad[2])),
                              attitude=(r.euler_rad, r.euler_rate_radps, r.euler_acc_radps2))
        return ModeOutput(Target(pos, yaw_rad=self.yaw_rad),
                          attitude=(np.array([0.0, 0.0, self.yaw_rad]), zero, zero))


def make_mode(mode: Mode, **kwargs) -> FlightMode:
    """A fresh mode object for a mode-table entry (kwargs: Hold pos/yaw/speed, Takeoff and
    ALT_ATT alt_m, Offboard guided)."""
    cls = {Mode.HOLD: Hold, Mode.TAKEOFF: Takeoff, Mode.LAND: Land, Mode.RTL: ReturnToLaunch,
           Mode.MISSION: MissionMode, Mode.OFFBOARD: Offboard, Mode.ALT_ATT: AltAtt}[mode]
    return cls(**kwargs)
