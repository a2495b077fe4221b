"""The plant's side of the HIL link, sans-I/O: the state as MAVLink, actuator answers checked.

The message contract (frames, units, field use) is documented once, in
``autopilot/protocol/hil.py``; this module follows it:

* each state is one datagram: ``ODOMETRY`` (float32; ``frame_id`` and ``child_frame_id``
  MAV_FRAME_LOCAL_NED: NED position from home and NED velocity; quaternion w, x, y, z from the
  ZYX Euler angles; FRD body rates in ``rollspeed/pitchspeed/yawspeed``), ``HELI_ROTOR_STATE``
  (flapping and the applied actuators) and ``HIL_STATE_QUATERNION`` (for tools only), all
  stamped ``time_usec`` = plant time [us]; optionally ``GPS_GLOBAL_ORIGIN`` (home) and
  ``STATUSTEXT`` (plant events).
* ``HIL_ACTUATOR_CONTROLS`` answers the state its ``time_usec`` names; ``controls[0..m-1]``
  are the model's inputs in its units and input order.

``HilServer`` classifies each answer by that timestamp: the one awaited is ACCEPTED, the same
one again is a DUPLICATE, one for an older state is LATE, one for a state never sent is UNKNOWN
(an autopilot still answering a previous plant run), and one with non-finite controls is BAD
(its timestamp counts, its controls do not). Everything but ACCEPTED and BAD is ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Iterable

import numpy as np

from autopilot.control.base import VehicleState
from autopilot.mavlink.codec import dialect
from autopilot.mavlink.frames import geodetic_from_ned, quat_wxyz_from_euler
from autopilot.protocol.hil import LOCKSTEP_FLAG, N_CONTROLS, STATE_FRAME, VELOCITY_FRAME
from autopilot.snapshot import GeoOrigin

Msg = Any
G_MPS2 = 9.80665  # standard gravity, for the tools' accelerometer fields (mG)
_NAN_COV = [math.nan] * 21
_I16 = 32767


def _clip_i16(x: float) -> int:
    return max(-_I16, min(_I16, int(round(x))))


def _body_from_ned(euler_rad, v) -> tuple[float, float, float]:
    """``R(euler)^T v``: an NED vector in the FRD body frame (ZYX Euler angles)."""
    phi, th, psi = (float(a) for a in euler_rad)
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(th), math.sin(th),
                              math.cos(psi), math.sin(psi))
    n, e, d = v
    return (ct * cp * n + ct * sp * e - st * d,
            (sf * st * cp - cf * sp) * n + (sf * st * sp + cf * cp) * e + sf * ct * d,
            (cf * st * cp + sf * sp) * n + (cf * st * sp - sf * cp) * e + cf * ct * d)


def odometry_message(codec, t_us: int, vs: VehicleState, q_wxyz=None) -> Msg:
    """ODOMETRY of the true state (see the module docstring for frames); ``q_wxyz`` the
    attitude quaternion if already computed."""
    q = quat_wxyz_from_euler(vs.euler_rad) if q_wxyz is None else q_wxyz
    p, v, w = vs.pos_ned_m.tolist(), vs.vel_ned_mps.tolist(), vs.omega_frd_radps.tolist()
    return codec.odometry_encode(
        int(t_us), STATE_FRAME, VELOCITY_FRAME, p[0], p[1], p[2], q.tolist(), v[0], v[1], v[2],
        w[0], w[1], w[2], _NAN_COV, _NAN_COV, 0, dialect.MAV_ESTIMATOR_TYPE_NAIVE, 100)


def rotor_state_message(codec, t_us: int, vs: VehicleState, u_applied: np.ndarray) -> Msg:
    """HELI_ROTOR_STATE: flapping [rad] and the applied actuators (model order and units)."""
    act = [float(a) for a in u_applied][:4]
    act += [0.0] * (4 - len(act))
    flap = vs.flap_rad.tolist()
    return codec.heli_rotor_state_encode(int(t_us), flap[0], flap[1], act)


def hil_state_quaternion_message(codec, t_us: int, vs: VehicleState, home: GeoOrigin,
                                 acc_ned_mps2, q_wxyz=None) -> Msg:
    """HIL_STATE_QUATERNION for tools: geodetic position from ``home``, int16 cm/s velocity,
    body specific force in mG from the NED acceleration (``-1000`` mG on z at rest)."""
    lat, lon, alt = geodetic_from_ned(vs.pos_ned_m, home.lat_deg, home.lon_deg, home.alt_amsl_m)
    q = quat_wxyz_from_euler(vs.euler_rad) if q_wxyz is None else q_wxyz
    a = [float(c) for c in acc_ned_mps2]
    f_body = _body_from_ned(vs.euler_rad, (a[0], a[1], a[2] - G_MPS2))
    vel = vs.vel_ned_mps.tolist()
    v_cms = [_clip_i16(c * 100.0) for c in vel]
    acc_mg = [_clip_i16(c / G_MPS2 * 1000.0) for c in f_body]
    speed_cms = min(int(round(math.sqrt(sum(c * c for c in vel)) * 100.0)), 65535)
    w = vs.omega_frd_radps.tolist()
    return codec.hil_state_quaternion_encode(
        int(t_us), q.tolist(), w[0], w[1], w[2],
        int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), int(round(float(alt) * 1e3)),
        *v_cms, speed_cms, speed_cms, *acc_mg)


def origin_message(codec, home: GeoOrigin, t_us: int = 0) -> Msg:
    """GPS_GLOBAL_ORIGIN: the geodetic point the local NED frame (and home) is anchored at."""
    return codec.gps_global_origin_encode(int(round(home.lat_deg * 1e7)),
                                          int(round(home.lon_deg * 1e7)),
                                          int(round(home.alt_amsl_m * 1e3)), int(t_us))


def statustext_message(codec, text: str, severity: int = dialect.MAV_SEVERITY_INFO) -> Msg:
    return codec.statustext_encode(severity, text[:50].encode())


class Verdict(Enum):
    ACCEPTED = "accepted"
    DUPLICATE = "duplicate"
    LATE = "late"
    UNKNOWN = "unknown"
    BAD = "bad"


@dataclass(frozen=True)
class ActuatorAnswer:
    """A decoded HIL_ACTUATOR_CONTROLS: the state it answers, the inputs (model units and
    order, ``(m,)``; None when BAD), and its lockstep and armed flags."""

    answers_t_us: int
    u: np.ndarray | None
    lockstep: bool
    armed: bool


def decode_actuator_controls(msg: Msg, n_input: int) -> ActuatorAnswer:
    """The first ``n_input`` controls as the model's inputs; ``u`` is None when any is not
    finite."""
    if not 0 < n_input <= N_CONTROLS:
        raise ValueError(f"a model with {n_input} inputs does not fit HIL_ACTUATOR_CONTROLS")
    u = np.array(msg.controls[:n_input], dtype=float)
    return ActuatorAnswer(answers_t_us=int(msg.time_usec),
                          u=u if np.all(np.isfinite(u)) else None,
                          lockstep=bool(msg.flags & LOCKSTEP_FLAG),
                          armed=bool(msg.mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED))


@dataclass
class ServerCounters:
    accepted: int = 0
    duplicated: int = 0
    late: int = 0
    unknown: int = 0
    bad: int = 0
    lost: int = 0  # states that never got an answer (real-time mode skips them)


@dataclass
class HilServer:
    """The plant's HIL machine: builds state datagrams, classifies actuator answers.

    Parameters
    ----------
    codec : the plant's codec (``make_codec(sysid, PLANT_COMPID)``)
    n_input : the model's number of inputs
    home : the geodetic anchor of the local NED frame
    period_us : the control period [us] (states are ``period_us`` apart)
    lockstep : in lockstep only an answer to the latest state is accepted; in real time any
        answer newer than the last accepted one and not newer than the latest state
    """

    codec: Any
    n_input: int
    home: GeoOrigin
    period_us: int
    lockstep: bool = True
    counters: ServerCounters = field(default_factory=ServerCounters)
    latest_sent_t_us: int | None = None
    last_accepted_t_us: int | None = None

    def state_datagram(self, t_us: int, vs: VehicleState, u_applied: np.ndarray,
                       acc_ned_mps2: np.ndarray, with_origin: bool = False,
                       texts: Iterable[tuple[str, int]] = ()) -> bytes:
        """One datagram with the whole state at ``t_us`` (plus home and event texts, each
        ``(text, MAV_SEVERITY)``); marks ``t_us`` as the latest state sent."""
        c = self.codec
        q = quat_wxyz_from_euler(vs.euler_rad)
        msgs = [odometry_message(c, t_us, vs, q), rotor_state_message(c, t_us, vs, u_applied),
                hil_state_quaternion_message(c, t_us, vs, self.home, acc_ned_mps2, q)]
        if with_origin:
            msgs.append(origin_message(c, self.home, t_us))
        msgs += [statustext_message(c, text, sev) for text, sev in texts]
        self.latest_sent_t_us = int(t_us)
        return b"".join(m.pack(c) for m in msgs)

    def origin_datagram(self) -> bytes:
        return origin_message(self.codec, self.home).pack(self.codec)

    def on_actuator_controls(self, msg: Msg) -> tuple[Verdict, ActuatorAnswer]:
        """Classify an answer by the state it names (see the module docstring)."""
        ans = decode_actuator_controls(msg, self.n_input)
        t, sent, acc = ans.answers_t_us, self.latest_sent_t_us, self.last_accepted_t_us
        if sent is None or t > sent:
            verdict = Verdict.UNKNOWN
        elif acc is not None and t == acc:
            verdict = Verdict.DUPLICATE
        elif (acc is not None and t < acc) or (self.lockstep and t != sent):
            verdict = Verdict.LATE
        else:
            verdict = Verdict.ACCEPTED if ans.u is not None else Verdict.BAD
            if acc is not None:
                self.counters.lost += max(0, (t - acc) // self.period_us - 1)
            self.last_accepted_t_us = t
        name = {Verdict.ACCEPTED: "accepted", Verdict.DUPLICATE: "duplicated",
                Verdict.LATE: "late", Verdict.UNKNOWN: "unknown", Verdict.BAD: "bad"}[verdict]
        setattr(self.counters, name, getattr(self.counters, name) + 1)
        return verdict, ans
