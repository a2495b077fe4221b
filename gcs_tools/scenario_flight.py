"""Fly a scenario's reference through the full MAVLink stack (``heli-gcs fly-scenario NAME``):
the scenario file's ``[reference]`` channels, evaluated with the signals the autopilot
publishes (``autopilot.mavlink.signals``), read with the loader every process shares.

Two ways, chosen by the vehicle's clock when the flight connects:

* **The experiment** (``run_experiment``; a SITL started with ``--lockstep --wait-gcs``, whose
  clock is still at 0): the same experiment as the in-process loop. The link connects quietly
  (``gcs_tools.link``: PING, no HEARTBEAT, so the clock stays at 0) and, before the clock
  starts: asks for every recorded message at the control rate (``scenario_record``:
  LOCAL_POSITION_NED, ATTITUDE, HELI_ROTOR_STATE, HELI_PPF_STATE, HELI_SAFETY_STATE,
  HELI_DIST_ESTIMATE, one per control period), sends the reference of the first ``lead_s``
  of control instants (HELI_REFERENCE: position, velocity, acceleration, Euler angles and
  their two derivatives, exactly the in-process loop's ``Trajectory.at``), and on a model
  with horizontal position selects OFFBOARD, the mode the airborne start arms in (the
  altitude/attitude model's ALT_ATT flies the stream as it is). Its first HEARTBEAT then
  starts the clock: the scenario's initial state (the plant's, as the in-process loop's),
  reference and bounds (the autopilot's, from the same file) all start at t = 0, no takeoff,
  no join. The reference then goes on ``lead_s`` ahead of the newest instant the vehicle
  reported, the last sample flagged END; the vehicle waits for a sample it lacks (the stream
  is part of the lockstep), so nothing depends on how this process is scheduled. Every
  instant's messages are recorded (``Recorder``); the flight ends once the vehicle reported
  an instant past the scenario's (or ``duration_s``'s) last, then the stream rates go back to
  their defaults and the vehicle holds.
* **Joining** (``fly``; a vehicle whose clock runs already): the older way, for a running SITL.
  Setpoints stream at ``rate_hz`` of wall time through the vehicle's reference shaper: a
  reference with horizontal channels (the 2023 cave) as SET_POSITION_TARGET_LOCAL_NED in
  OFFBOARD, after taking off to its start point if on the ground; one of altitude and attitude
  only (the 2018 square waves) as SET_ATTITUDE_TARGET in ALT_ATT. The reference runs on the
  ``"scenario"`` clock (time since boot: the bounds' clock; refused when joined more than
  ``MAX_JOIN_M`` from it) or the ``"flight"`` clock (time from the first setpoint); ``"auto"``
  picks ``"scenario"`` when the vehicle reports position bounds. Telemetry is recorded at the
  rates the vehicle streams by default.

Both return a ``FlightResult`` whose ``report`` (``scenario_record.report``) gives, per channel
with its unit, the tracking error, the constraint margins, the error/bound ratios and the
flapping peaks the vehicle reported; an experiment's recording (``save_recording``) is what
``python -m sitl_plant.figures --via-sitl`` computes the papers' claim figures from.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.modes import Mode
from autopilot.mavlink.scenario_file import find_scenario, read_scenario_file
from autopilot.mavlink.signals import REF_CHANNELS, SignalSum

from .client import STALL_S, CommandRefused, Vehicle, VehicleTimeout
from .messages import text as field_text
from .scenario_record import (RECORDED_MESSAGES, REF_SERIES, FlightReport, Recorder, report)

ProgressFn = Callable[[float, float], None]
MAV_LANDED_STATE_IN_AIR = d.MAV_LANDED_STATE_IN_AIR
# How far the scenario-clock reference may be from the vehicle when the flight joins it. The
# cave's tilt bounds leave the 600 kg helicopter ~0.2 m/s^2 to spare against its disturbances:
# joined 8 m behind the 2 m/s ramp it catches up; 15 m behind (12 s late) it overshoots by tens
# of metres and crosses the walls (measured in-process, swapping only the join time).
MAX_JOIN_M = 10.0
SWITCH_INTERVAL_S = 0.0005  # the interpreter's thread switch interval during an experiment
LEAD_S = 0.1
"""How far ahead of the vehicle's newest reported instant the experiment streams its reference
(simulated time). Enough that the vehicle seldom waits; small enough that the telemetry behind
it (at most this much, at the control rate) fits the link's receive buffer."""


@dataclass(frozen=True)
class ScenarioReference:
    name: str
    channels: dict[str, SignalSum]
    duration_s: float
    control_period_us: int = 0  # the file's (the vehicle's CTL_RATE_HZ decides in flight)

    @property
    def horizontal(self) -> bool:
        return "pos_n_m" in self.channels or "pos_e_m" in self.channels

    def at(self, t_s: float) -> dict[str, tuple[float, float, float]]:
        """Every channel's value, rate and acceleration at reference time ``t_s``."""
        zero = (0.0, 0.0, 0.0)
        return {n: (self.channels[n].eval(t_s) if n in self.channels else zero)
                for n in REF_CHANNELS}

    def sample(self, t_s: float) -> dict[str, tuple]:
        """The whole reference at ``t_s`` as ``REF_SERIES`` vectors (what HELI_REFERENCE
        carries; the in-process loop's ``Trajectory.at``)."""
        r = self.at(t_s)
        pos, eul = REF_CHANNELS[:3], REF_CHANNELS[3:]
        return {name: tuple(r[c][order] for c in chans) for name, (chans, order) in zip(
            REF_SERIES, ((pos, 0), (pos, 1), (pos, 2), (eul, 0), (eul, 1), (eul, 2)))}

    def position_target(self, t_s: float) -> dict:
        r = self.at(t_s)
        axes = ("pos_n_m", "pos_e_m", "pos_d_m")
        return dict(pos_ned_m=[r[a][0] for a in axes], vel_ned_mps=[r[a][1] for a in axes],
                    acc_ned_mps2=[r[a][2] for a in axes], yaw_rad=r["psi_rad"][0])

    def attitude_target(self, t_s: float) -> dict:
        r = self.at(t_s)
        return dict(euler_rad=[r["phi_rad"][0], r["theta_rad"][0], r["psi_rad"][0]])


def load_reference(name: str) -> ScenarioReference:
    """The reference to fly of scenario ``name`` (a path or a shipped scenario's name), read
    with the loader the SITL's processes use (``autopilot.mavlink.scenario_file``): a bad file
    is the same ScenarioError, naming the file and the key, as the SITL would give."""
    sf = read_scenario_file(find_scenario(name))
    if not sf.reference:
        raise ValueError(f"{sf.source}: the scenario has no [reference] table to fly")
    return ScenarioReference(Path(sf.source).stem, sf.reference, sf.duration_s,
                             sf.control_period_us)


def reference_message(mav, sysid: int, compid: int, t_us: int, sample: dict[str, tuple],
                      end: bool = False):
    """The HELI_REFERENCE of ``sample`` (``ScenarioReference.sample``) for instant ``t_us``."""
    return mav.heli_reference_encode(
        int(t_us), sysid, compid, d.HELI_REFERENCE_FLAGS_END if end else 0,
        *(list(sample[name]) for name in REF_SERIES))


@dataclass
class FlightResult:
    clock: str  # "experiment" (from t = 0), "flight" or "scenario" (joined)
    flown_s: float
    t0_s: float  # simulated time of the first recorded instant
    period_us: int
    instants: int  # control instants recorded
    missing: dict[str, int]  # per series, instants without it (experiment: should be none)
    report: FlightReport
    arrays: dict[str, np.ndarray] = field(repr=False)
    wall_s: float = 0.0  # wall time of the flight (clock start to last instant)

    @property
    def realtime_factor(self) -> float:
        return self.flown_s / self.wall_s if self.wall_s > 0 else math.nan


# ---------------------------------------------------------------------- the experiment
def clock_started(vehicle: Vehicle) -> bool:
    """Whether the vehicle has reported a time stamp (its clock runs)."""
    return vehicle.sim_time_s > 0.0 or vehicle.latest("SYSTEM_TIME") is not None


def run_experiment(vehicle: Vehicle, ref: ScenarioReference, *, duration_s: float | None = None,
                   lead_s: float = LEAD_S, messages=RECORDED_MESSAGES,
                   progress: ProgressFn | None = None) -> FlightResult:
    """The scenario from t = 0, recorded at the control rate (see the module docstring). The
    vehicle's link must be quiet (``Vehicle.connect(..., quiet=True)``) and its clock not
    started (``heli-sitl --lockstep --wait-gcs``). ``messages``: what to stream at the control
    rate and record (a subset of RECORDED_MESSAGES; ATTITUDE always). Over 80 lines: the
    experiment is one timeline (streams on, clock joined, reference stream and recording in
    step, streams off), read top to bottom as a user would run it by hand."""
    messages = tuple(dict.fromkeys(("ATTITUDE", *messages)))
    unknown = set(messages) - set(RECORDED_MESSAGES)
    if unknown:
        raise ValueError(f"cannot record {sorted(unknown)}: one of {list(RECORDED_MESSAGES)}")
    if clock_started(vehicle):
        raise ValueError(f"the vehicle's clock is running (t = {vehicle.sim_time_s:.2f} s): "
                         f"an experiment starts at t = 0; start the SITL with --lockstep "
                         f"--wait-gcs")
    link = vehicle.link
    if not link.quiet:
        raise ValueError("run_experiment needs a quiet link (Vehicle.connect(url, quiet=True)): "
                         "a heartbeat would start the vehicle's clock before the set-up")
    period_us = int(round(1e6 / vehicle.get_param("CTL_RATE_HZ")))
    duration_s = ref.duration_s if duration_s is None else float(duration_s)
    n = int(round(duration_s * 1e6 / period_us))
    if n < 1:
        raise ValueError(f"duration {duration_s} s is shorter than one control period")
    last_us = (n - 1) * period_us
    rate_hz = 1e6 / period_us
    raised = []
    rec = Recorder(period_us)
    mav, sysid, compid = vehicle.mav, vehicle.sysid, vehicle.compid
    lead_n = max(1, int(round(lead_s * 1e6 / period_us)))
    sent = 0

    def send_until(k_last: int) -> None:
        nonlocal sent
        while sent <= min(k_last, n - 1):
            t_us = sent * period_us
            sample = ref.sample(t_us * 1e-6)
            vehicle.send(reference_message(mav, sysid, compid, t_us, sample, end=sent == n - 1))
            rec.add_reference(t_us, sample)
            sent += 1

    switch_s = sys.getswitchinterval()
    with vehicle.subscribe(list(messages) + ["STATUSTEXT"]) as sub, vehicle.untracked(messages):
        # this thread, the link's reader and the vehicle's tracker hand the interpreter over
        # every message: at the default 5 ms a waiting thread idles the lockstep
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        try:
            for name in messages:
                vehicle.set_message_interval(getattr(d, f"MAVLINK_MSG_ID_{name}"), rate_hz)
                raised.append(name)
            send_until(lead_n)
            if ref.horizontal:  # the mode the airborne start arms in
                try:
                    vehicle.set_mode(Mode.OFFBOARD, wait=False)
                except CommandRefused as exc:
                    raise ValueError(f"{ref.name}: the vehicle does not start in flight "
                                     f"(OFFBOARD refused before its first state: "
                                     f"{exc.reason or exc.result_name}); an experiment from "
                                     f"t = 0 needs a scenario that does ([scenario] start = "
                                     f'"in_flight")') from None
            if clock_started(vehicle):
                raise ValueError(f"the vehicle's clock started on its own during the set-up "
                                 f"(t = {vehicle.sim_time_s:.2f} s): start the SITL with "
                                 f"--wait-gcs")
            link.start_heartbeat()  # the clock starts: t = 0
            wall0 = time.monotonic()
            last_rx = wall0
            texts = []
            while rec.latest_t_us <= last_us:
                msg = sub.get(0.5)
                now = time.monotonic()
                if msg is None:
                    if now - last_rx > STALL_S:
                        raise VehicleTimeout(
                            f"the {ref.name} experiment: no telemetry for {STALL_S:g} s at t = "
                            f"{max(rec.latest_t_us, 0) * 1e-6:.3f} s"
                            + (f" (the vehicle said: {'; '.join(texts[-3:])})" if texts else ""))
                    continue
                last_rx = now
                if msg.get_type() == "STATUSTEXT":
                    texts.append(field_text(msg.text))
                    continue
                t_us = rec.add(msg)
                if t_us is None:
                    continue
                send_until(t_us // period_us + lead_n)
                if progress is not None and t_us % 1_000_000 < period_us:
                    progress(min(t_us * 1e-6, duration_s), duration_s)
            wall_s = time.monotonic() - wall0
        finally:
            sys.setswitchinterval(switch_s)
            for name in raised:  # back to the default rates
                try:
                    vehicle.set_message_interval(getattr(d, f"MAVLINK_MSG_ID_{name}"), -1)
                except Exception:  # noqa: BLE001 - a vehicle gone away is not worth a second error
                    break
    if progress is not None:
        progress(duration_s, duration_s)
    try:  # armed at its first state (its heartbeat says so within 50 ms of wall time)
        vehicle.wait_armed(sim_timeout_s=None, timeout_s=3.0)
    except VehicleTimeout:
        raise ValueError(f"{ref.name}: the vehicle never armed (a ground start): an "
                         f"experiment from t = 0 needs a scenario that starts in "
                         f"flight") from None
    t_us = np.arange(n, dtype=np.int64) * period_us
    first = rec.instants_us()
    if len(first) == 0 or first[0] != 0:
        raise ValueError(f"the {ref.name} experiment did not start at t = 0 (first instant "
                         f"{first[0] * 1e-6 if len(first) else math.nan:.3f} s): the "
                         f"vehicle's clock started before the reference")
    arrays = rec.arrays(t_us)
    missing = {k: v for k, v in rec.missing(t_us).items() if v}
    return FlightResult("experiment", n * period_us * 1e-6, 0.0, period_us, n, missing,
                        report(arrays, ref.channels, period_us), arrays, wall_s)


# ---------------------------------------------------------------------- joining
def fly(vehicle: Vehicle, ref: ScenarioReference, *, duration_s: float | None = None,
        rate_hz: float = 50.0, clock: str = "auto", takeoff_timeout_s: float = 120.0,
        progress: ProgressFn | None = None) -> FlightResult:
    """Join a running vehicle: take off if needed, stream the reference as setpoints for
    ``duration_s`` of simulated time, then hold; what it reported (see the module
    docstring)."""
    if clock not in ("auto", "flight", "scenario"):
        raise ValueError(f"clock must be auto, flight or scenario, got {clock!r}")
    if vehicle.link.quiet:
        vehicle.link.start_heartbeat()
    if clock == "auto":
        clock = "scenario" if _reports_position_bounds(vehicle) else "flight"
    airborne = vehicle.armed and vehicle.landed_state == MAV_LANDED_STATE_IN_AIR
    if not (clock == "scenario" and airborne):
        if ref.horizontal:
            _climb_to(vehicle, ref.position_target(0.0)["pos_ned_m"], takeoff_timeout_s)
        else:
            _climb_alt_att(vehicle, takeoff_timeout_s)
    t_start = vehicle.sim_time_s
    t0 = 0.0 if clock == "scenario" else t_start  # reference time = sim time - t0
    if clock == "scenario" and ref.horizontal:
        gap = float(np.linalg.norm(vehicle.position_ned_m()
                                   - ref.position_target(t_start)["pos_ned_m"]))
        if gap > MAX_JOIN_M:
            raise ValueError(f"at t = {t_start:.1f} s the {ref.name} reference is {gap:.1f} m "
                             f"from the vehicle (more than {MAX_JOIN_M:g} m): the scenario "
                             f"clock started at boot. Start the SITL with --lockstep "
                             f"--wait-gcs (fly-scenario then starts it at t = 0), or use "
                             f"--clock flight")
    if duration_s is None:
        duration_s = ref.duration_s - (t_start - t0)
        if duration_s <= 0:
            raise ValueError(f"the scenario's {ref.duration_s:g} s are over on the vehicle's "
                             f"clock (t = {t_start:.1f} s): restart the SITL, or use "
                             f"--clock flight")
    period_us = int(round(1e6 / vehicle.get_param("CTL_RATE_HZ")))
    rec = Recorder(period_us)
    wall0 = time.monotonic()
    with vehicle.offboard(rate_hz) as stream, vehicle.subscribe(RECORDED_MESSAGES) as sub:
        build = ref.position_target if ref.horizontal else ref.attitude_target
        stream.follow(lambda t_sim: build(max(0.0, t_sim - t0)))
        if ref.horizontal:
            stream.start_mode()
        while vehicle.sim_time_s - t_start < duration_s:
            msg = vehicle.wait_message(None, sub=sub, what=f"the {ref.name} flight",
                                       timeout_s=None)
            if stream.errors:
                raise RuntimeError(f"setpoint stream stopped: {stream.errors[0]}")
            rec.add(msg)
            if progress is not None:
                progress(min(vehicle.sim_time_s - t_start, duration_s), duration_s)
        flown = vehicle.sim_time_s - t_start
    wall_s = time.monotonic() - wall0
    if ref.horizontal:
        vehicle.hold()
    t_us = rec.instants_us()
    t_us = t_us[t_us >= int(t_start * 1e6)]
    for t in t_us.tolist():  # the reference each recorded instant was flown against
        rec.add_reference(t, ref.sample(max(0.0, t * 1e-6 - t0)))
    arrays = rec.arrays(t_us)
    return FlightResult(clock, flown, t_start, period_us, len(t_us), {},
                        report(arrays, ref.channels, period_us), arrays, wall_s)


def _reports_position_bounds(vehicle: Vehicle, timeout_s: float = 3.0) -> bool:
    """Whether the vehicle flies with the scenario's position bounds (HELI_SAFETY_STATE with a
    finite bound on N, E or D, within ``timeout_s``)."""
    try:
        vehicle.wait_message("HELI_SAFETY_STATE", lambda m: any(
            math.isfinite(v) for v in list(m.lower[:3]) + list(m.upper[:3])),
            timeout_s=timeout_s)
        return True
    except TimeoutError:
        return False


def _climb_to(vehicle: Vehicle, start_ned_m, timeout_s: float) -> None:
    """Airborne and holding at the reference's start point."""
    home_d = vehicle.home().pos_ned_m[2]
    if not vehicle.armed:
        vehicle.arm()
    alt = home_d - start_ned_m[2]
    if vehicle.landed_state != MAV_LANDED_STATE_IN_AIR:
        vehicle.takeoff(alt)
        vehicle.wait_altitude(alt, tol_m=1.0, sim_timeout_s=timeout_s)
    vehicle.goto_local(*start_ned_m)
    vehicle.wait_position(start_ned_m, tol_m=0.5, sim_timeout_s=timeout_s)


def _climb_alt_att(vehicle: Vehicle, timeout_s: float) -> None:
    """The small model: ALT_ATT, armed, climbed to its takeoff altitude."""
    if vehicle.mode is not Mode.ALT_ATT:
        vehicle.set_mode(Mode.ALT_ATT)
    if not vehicle.armed:
        vehicle.arm()
    alt = vehicle.get_param("MIS_TAKEOFF_ALT")
    vehicle.wait_altitude(alt, tol_m=1.0, sim_timeout_s=timeout_s)
