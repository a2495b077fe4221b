"""The plant's side of the HIL link, sans-I/O: the state as MAVLink, actuator answers checked.

The message contract (frames, units, field use) is documented once, in
``autopilot/protocol/hil.py``; this module follows it:

* each state is one datagram of one ``HELI_HIL_STATE`` (float32: attitude quaternion w, x, y,
  z from the ZYX Euler angles, FRD body rates, NED position from home, NED velocity and
  acceleration, flapping, the applied actuators), stamped ``time_usec`` = plant time [us];
  optionally ``GPS_GLOBAL_ORIGIN`` (home) and ``STATUSTEXT`` (plant events) with it.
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
from autopilot.mavlink import framing
from autopilot.mavlink.codec import dialect
from autopilot.mavlink.frames import unit_quat_from_euler
from autopilot.protocol.hil import LOCKSTEP_FLAG, N_CONTROLS
from autopilot.snapshot import GeoOrigin

Msg = Any


def hil_state_message(codec, t_us: int, vs: VehicleState, u_applied: np.ndarray,
                      acc_ned_mps2: np.ndarray) -> Msg:
    """HELI_HIL_STATE of the true state, the applied actuators (model order and units; at
    most 4) and the NED acceleration over the last period. Plain floats: once per period."""
    e = vs.euler_rad.tolist()
    act = u_applied.tolist()[:4]
    flap = vs.flap_rad.tolist()
    return codec.heli_hil_state_encode(
        int(t_us), unit_quat_from_euler(e[0], e[1], e[2]), vs.omega_frd_radps.tolist(),
        vs.pos_ned_m.tolist(), vs.vel_ned_mps.tolist(), acc_ned_mps2.tolist(), flap[0], flap[1],
        act + [0.0] * (4 - len(act)))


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
    controls = msg.controls[:n_input]
    finite = all(map(math.isfinite, controls))
    return ActuatorAnswer(answers_t_us=int(msg.time_usec),
                          u=np.array(controls, dtype=float) if finite else None,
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
        msgs = [hil_state_message(c, t_us, vs, u_applied, acc_ned_mps2)]
        if with_origin:
            msgs.append(origin_message(c, self.home, t_us))
        msgs += [statustext_message(c, text, sev) for text, sev in texts]
        self.latest_sent_t_us = int(t_us)
        return b"".join(framing.pack_next(m, c) for m in msgs)

    def origin_datagram(self) -> bytes:
        return framing.pack_next(origin_message(self.codec, self.home), self.codec)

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
