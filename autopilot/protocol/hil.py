"""The autopilot's side of the HIL link (plant <-> autopilot), sans-I/O.

What travels (the plant's side is ``sitl_plant/hil_server.py``; both follow this page). One
message each way per control period: the plant's floor is one UDP round trip, and every extra
message costs its encode and decode on both sides of every step.

* plant -> autopilot, one datagram per state:

  - ``HELI_HIL_STATE`` (project dialect; no standard message carries the rotor state, and
    ODOMETRY + HIL_STATE_QUATERNION + a rotor message cost three decodes per step): float32
    ``time_usec`` = the plant's simulated time since start [us], which *is* the autopilot's
    clock; ``q`` body(FRD)-to-NED attitude w, x, y, z (ZYX Euler angles converted by
    ``autopilot.mavlink.frames``); ``rates`` FRD body rates p, q, r [rad/s]; ``pos_ned`` north,
    east, down from home [m]; ``vel_ned`` [m/s]; ``acc_ned`` the kinematic acceleration over the
    last period [m/s^2] (for tools; not feedback); ``flap_a``, ``flap_b`` flapping [rad];
    ``actuator`` the *applied* inputs (after the plant's magnitude and slew limits) in the
    model's input order and units.
  - ``GPS_GLOBAL_ORIGIN`` (home: lat/lon 1e7 deg, alt mm AMSL) with the first state a peer
    gets and with every resend; ``STATUSTEXT`` for plant events (touchdown).

* autopilot -> plant: ``HIL_ACTUATOR_CONTROLS`` whose ``time_usec`` names the state it answers
  (not the time it was sent); ``controls[0..m-1]`` = the model's inputs in the model's units and
  input order (``ActuatorCmd.u``; six_dof: t_mr_n [N], t_tr_n [N], cyc_a, cyc_b [normalised];
  flapping_attitude: delta_lat, delta_lon, delta_col, delta_ped [rad]), the rest zero; ``flags``
  bit 0 = lockstep; ``mode`` = MAV_MODE_FLAG_HIL_ENABLED, plus SAFETY_ARMED when armed
  (informative: the plant applies the controls either way). A ``HEARTBEAT`` to the plant says
  "I am here" before the first state (the kick-off).

``HilClient`` tracks the state timestamps: a repeated ``time_usec`` is a duplicate (the plant
resent because our answer was lost, so the last answer is sent again), a gap of more than one
period counts lost frames, a state slightly older than the newest (reordered on the way) is
ignored and counted late, and time running back to zero or by more than REORDER_WINDOW_US
means the plant restarted: reported as an event, and the client resynchronises on the new
timeline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from autopilot.control.base import ActuatorCmd, VehicleState
from autopilot.mavlink.codec import dialect
from autopilot.mavlink.frames import euler_from_unit_quat

LOCKSTEP_FLAG = dialect.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
N_CONTROLS = 16
REORDER_WINDOW_US = 1_000_000
"""A state older than the newest by at most this (and not time zero, where a restarted plant
starts) was reordered on the way and is ignored; further back is a plant restart."""
PLANT_COMPID = dialect.MAV_COMP_ID_USER1
"""The plant's component id on the HIL link (its system id is the vehicle's, N+1)."""

Msg = Any  # a pymavlink message of the project dialect
FLOAT32_MAX = float(np.finfo(np.float32).max)  # HIL_ACTUATOR_CONTROLS.controls are float32


def command_problem(u) -> str | None:
    """Why the actuator command ``u`` cannot go out on the HIL link, or None: every value
    finite and within float32 (what ``controls`` carries; a float64 beyond it would not pack).
    The one rule for a command on its way out: the vehicle applies it to each controller
    output (``Vehicle._run_controller``, the place that can react: hold the last good command,
    LAND) and ``actuator_controls_message`` to what it is asked to send."""
    values = u if isinstance(u, list) else np.asarray(u, dtype=float).ravel().tolist()
    # plain floats: a handful of values, twice per tick (numpy's ufuncs cost more to call)
    for v in values:
        if not -FLOAT32_MAX < v < FLOAT32_MAX:  # (False for NaN too)
            return f"non-finite or beyond-float32 actuator command {values}"
    return None


class HilDecodeError(ValueError):
    """A HIL message that cannot become a state (wrong frame, non-finite value)."""


def vehicle_state_from(msg: Msg) -> VehicleState:
    """The ``VehicleState`` of a HELI_HIL_STATE.

    Raises ``HilDecodeError`` for a non-finite value or a quaternion far from unit length.
    Plain floats until the arrays are built: this runs once per control period.
    """
    q, w, p, v, flap = msg.q, msg.rates, msg.pos_ned, msg.vel_ned, (msg.flap_a, msg.flap_b)
    values = (*q, *w, *p, *v, *flap)
    if not all(map(math.isfinite, values)):
        raise HilDecodeError(f"non-finite HIL state at time_usec {msg.time_usec}")
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not 0.9 < norm < 1.1:
        raise HilDecodeError(f"HELI_HIL_STATE quaternion {list(q)} is not a unit quaternion")
    x = np.array([*p, *v, *euler_from_unit_quat(*(c / norm for c in q)), *w, *flap])
    return VehicleState(pos_ned_m=x[0:3], vel_ned_mps=x[3:6], euler_rad=x[6:9],
                        omega_frd_radps=x[9:12], flap_rad=x[12:14])  # (views of one array)


def actuator_controls_message(codec, answers_t_us: int, u: np.ndarray | ActuatorCmd,
                              lockstep: bool = True, armed: bool = False) -> Msg:
    """HIL_ACTUATOR_CONTROLS answering the state of ``answers_t_us`` with the inputs ``u``
    (model units and order, at most 16). Raises ValueError for a non-finite input
    (``command_problem``)."""
    controls = np.asarray(u.u if isinstance(u, ActuatorCmd) else u, dtype=float).ravel().tolist()
    if len(controls) > N_CONTROLS:
        raise ValueError(f"HIL_ACTUATOR_CONTROLS carries at most {N_CONTROLS} inputs, "
                         f"got {len(controls)}")
    problem = command_problem(controls)
    if problem:
        raise ValueError(problem)
    controls += [0.0] * (N_CONTROLS - len(controls))
    mode = dialect.MAV_MODE_FLAG_HIL_ENABLED | (dialect.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return codec.hil_actuator_controls_encode(int(answers_t_us), controls, mode,
                                              LOCKSTEP_FLAG if lockstep else 0)


@dataclass(frozen=True)
class HilFrame:
    """One state of the plant.

    ``t_us`` simulated time [us] (the autopilot's clock); ``actuators_applied`` the plant's
    applied inputs ``(4,)``; ``lost_before`` frames missed since the previous one;
    ``restarted`` True when time went backwards (a new plant timeline starts here).
    """

    t_us: int
    state: VehicleState
    actuators_applied: np.ndarray
    lost_before: int = 0
    restarted: bool = False


@dataclass
class HilCounters:
    frames: int = 0  # complete new states
    lost: int = 0  # states skipped (by timestamp)
    duplicated: int = 0  # a state seen again (the plant resent it)
    restarts: int = 0  # time went back to a new timeline (a plant restart)
    late: int = 0  # an older state arriving after a newer one (reordered): ignored
    bad: int = 0  # undecodable states (wrong frame, non-finite)
    answers: int = 0  # HIL_ACTUATOR_CONTROLS sent
    resent: int = 0  # answers or kick-off heartbeats sent again after a silence


@dataclass
class HilClient:
    """The autopilot's HIL link machine.

    Parameters
    ----------
    send : called with each message to send to the plant (the node packs and sends it)
    codec : the autopilot's codec (``make_codec``), used to build messages
    period_us : the expected state period [us]; None learns it (the smallest step seen)
    silence_s : wall time without a state after which ``on_tick`` resends the last answer (or
        the kick-off heartbeat) [s]
    lockstep : sets flags bit 0 of every answer
    """

    send: Callable[[Msg], None]
    codec: Any
    period_us: int | None = None
    silence_s: float = 0.1
    lockstep: bool = True
    counters: HilCounters = field(default_factory=HilCounters, init=False)
    last_t_us: int | None = field(default=None, init=False)  # the newest state's time [us]
    origin: tuple[float, float, float] | None = field(default=None, init=False)
    """Home from GPS_GLOBAL_ORIGIN: lat [deg], lon [deg], alt AMSL [m]; None until heard."""
    _last_answer: Msg = field(default=None, init=False, repr=False)
    _last_rx_s: float | None = field(default=None, init=False, repr=False)
    _last_tx_s: float | None = field(default=None, init=False, repr=False)
    _events: list[str] = field(default_factory=list, init=False, repr=False)
    _learning: bool = field(default=False, init=False, repr=False)

    # ---- incoming
    def on_message(self, now_s: float, msg: Msg) -> HilFrame | None:
        """Feed one message from the plant; returns a complete *new* state, else None."""
        kind = msg.get_type()
        if kind == "HELI_HIL_STATE":
            return self.handle_state(now_s, msg)
        if kind == "GPS_GLOBAL_ORIGIN":
            self.origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            self._events.append(f"plant: {text.rstrip(chr(0))}")
        return None

    def handle_state(self, now_s: float, msg: Msg) -> HilFrame | None:
        self._last_rx_s = now_s
        t_us = int(msg.time_usec)
        prev = self.last_t_us
        if prev is not None and t_us == prev:
            # the plant sent this state again: our answer was lost, so send it once more
            self.counters.duplicated += 1
            if self._last_answer is not None and self._last_answer.time_usec == t_us:
                self._send(now_s, self._last_answer)
                self.counters.resent += 1
            return None
        if prev is not None and 0 < t_us < prev and prev - t_us <= REORDER_WINDOW_US:
            self.counters.late += 1  # overtaken by a newer state on the way: stale
            return None
        try:
            state = vehicle_state_from(msg)
        except HilDecodeError as exc:
            self.counters.bad += 1
            self._events.append(f"HIL state refused: {exc}")
            return None
        lost, restarted = 0, False
        if prev is not None and t_us < prev:
            restarted = True
            self.counters.restarts += 1
            self._events.append(f"plant restarted: time went back from {prev * 1e-6:.3f} s to "
                                f"{t_us * 1e-6:.3f} s; resynchronised on the new timeline")
            self._last_answer = None
        elif prev is not None:
            step = t_us - prev
            if self.period_us is None:
                self._learning = True
            if self._learning and (self.period_us is None or step < self.period_us):
                self.period_us = step  # learnt: the smallest step seen
            lost = max(0, round(step / self.period_us) - 1)
            self.counters.lost += lost
        self.last_t_us = t_us
        self.counters.frames += 1
        return HilFrame(t_us=t_us, state=state, actuators_applied=np.array(msg.actuator),
                        lost_before=lost, restarted=restarted)

    # ---- outgoing
    def answer(self, now_s: float, t_us: int, u: np.ndarray | ActuatorCmd,
               armed: bool = False) -> None:
        """Send the actuator command answering the state of ``t_us``."""
        msg = actuator_controls_message(self.codec, t_us, u, self.lockstep, armed)
        self._last_answer = msg
        self.counters.answers += 1
        self._send(now_s, msg)

    def on_tick(self, now_s: float) -> None:
        """After ``silence_s`` without a state: resend the last answer (the plant may have lost
        it), or a kick-off HEARTBEAT when there is nothing to answer yet."""
        rx, tx = self._last_rx_s, self._last_tx_s  # (every loop pass: plain comparisons)
        if (rx is not None and now_s - rx < self.silence_s) or (
                tx is not None and now_s - tx < self.silence_s):
            return
        if self._last_answer is not None and self.last_t_us is not None \
                and self._last_answer.time_usec == self.last_t_us:
            self._send(now_s, self._last_answer)
        else:
            self._send(now_s, self.hello())
        self.counters.resent += 1

    def hello(self) -> Msg:
        """The kick-off HEARTBEAT: tells the plant where to send its states."""
        return self.codec.heartbeat_encode(dialect.MAV_TYPE_HELICOPTER,
                                           dialect.MAV_AUTOPILOT_GENERIC, 0, 0,
                                           dialect.MAV_STATE_STANDBY)

    def _send(self, now_s: float, msg: Msg) -> None:
        self._last_tx_s = now_s
        self.send(msg)

    # ---- status
    def take_events(self) -> list[str]:
        """Events since the last call (plant restarts, refused states, plant STATUSTEXTs)."""
        events, self._events = self._events, []
        return events

    def silent_for_s(self, now_s: float) -> float:
        """Wall time since the last message from the plant (inf before the first)."""
        return math.inf if self._last_rx_s is None else now_s - self._last_rx_s

    @property
    def waiting_for(self) -> str:
        """What the link waits for, in words (for stall reports)."""
        if self.last_t_us is None:
            return "the first state (HELI_HIL_STATE) from the plant"
        if self._last_answer is None or self._last_answer.time_usec != self.last_t_us:
            return (f"the autopilot's own HIL_ACTUATOR_CONTROLS answering time_usec "
                    f"{self.last_t_us}")
        return f"the next state after time_usec {self.last_t_us} (HELI_HIL_STATE) from the plant"
