"""Fly a scenario's reference trajectory through the full MAVLink stack (``heli-gcs
fly-scenario NAME``): the scenario file's ``[reference]`` channels, evaluated with the signals
the autopilot publishes (``autopilot.mavlink.signals``), streamed as offboard setpoints on the
vehicle's simulated time.

* A reference with horizontal channels (the 2023 cave) flies as SET_POSITION_TARGET_LOCAL_NED
  (position, velocity and acceleration from the channels' exact derivatives, yaw) in OFFBOARD,
  after taking off to and hovering at the reference's start point.
* A reference of altitude and attitude only (the 2018 square waves) flies as
  SET_ATTITUDE_TARGET in ALT_ATT, the small model's mode, after it climbed to its altitude.

Two clocks for the reference (``clock``):

* ``"flight"``: reference time 0 is the first setpoint (a vehicle that took off from the
  ground and flies the shape of the reference);
* ``"scenario"``: reference time is the vehicle's simulated time since boot, the clock of the
  scenario's time-varying bounds and disturbances, so the cave's walls move when the paper says
  they do (the SITL started with ``--scenario ma2023_cave`` is already flying at t = 0, so
  start the flight with the SITL: joined more than ``MAX_JOIN_M`` from the reference, it is
  refused).

``"auto"`` picks ``"scenario"`` when the vehicle reports finite position bounds
(HELI_SAFETY_STATE), else ``"flight"``. The flight lasts the scenario's ``duration_s`` (the rest
of it on the scenario clock) or what the caller asks, in simulated time. The result says how
closely the vehicle followed and, where the vehicle reports them (HELI_SAFETY_STATE,
HELI_PPF_STATE), the smallest constraint margin seen.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.modes import Mode
from autopilot.mavlink.scenario_file import read_scenario_file
from autopilot.mavlink.signals import REF_CHANNELS, SignalSum

from .client import Vehicle

ProgressFn = Callable[[float, float], None]
MAV_LANDED_STATE_IN_AIR = d.MAV_LANDED_STATE_IN_AIR
# How far the scenario-clock reference may be from the vehicle when the flight joins it. The
# cave's tilt bounds leave the 600 kg helicopter ~0.2 m/s^2 to spare against its disturbances:
# joined 8 m behind the 2 m/s ramp it catches up; 15 m behind (12 s late) it overshoots by tens
# of metres and crosses the walls (measured in-process, swapping only the join time).
MAX_JOIN_M = 10.0


def scenario_path(name: str) -> Path:
    """A scenario file: ``name`` itself if it is a file, else ``<name>.toml`` among the
    scenarios the SITL ships (read as data; nothing of the simulator is imported)."""
    path = Path(name)
    if path.is_file():
        return path
    spec = importlib.util.find_spec("sitl_plant")  # finds the package without running it
    if spec is not None and spec.submodule_search_locations:
        shipped = Path(list(spec.submodule_search_locations)[0]) / "scenarios"
        candidate = shipped / f"{name.removesuffix('.toml')}.toml"
        if candidate.is_file():
            return candidate
        known = sorted(p.stem for p in shipped.glob("*.toml"))
        raise FileNotFoundError(f"no scenario {name!r}: not a file, and not one of {known}")
    raise FileNotFoundError(f"no scenario file {name!r}")


@dataclass(frozen=True)
class ScenarioReference:
    name: str
    channels: dict[str, SignalSum]
    duration_s: float

    @property
    def horizontal(self) -> bool:
        return "pos_n_m" in self.channels or "pos_e_m" in self.channels

    def at(self, t_s: float) -> dict[str, tuple[float, float, float]]:
        """Every channel's value, rate and acceleration at reference time ``t_s``."""
        zero = (0.0, 0.0, 0.0)
        return {n: (self.channels[n].eval(t_s) if n in self.channels else zero)
                for n in REF_CHANNELS}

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
    sf = read_scenario_file(scenario_path(name))
    if not sf.reference:
        raise ValueError(f"{sf.source}: the scenario has no [reference] table to fly")
    return ScenarioReference(Path(sf.source).stem, sf.reference, sf.duration_s)


@dataclass
class FlightResult:
    clock: str  # "flight" or "scenario" (see the module docstring)
    flown_s: float
    samples: int
    max_error: float  # position [m] (horizontal references) or attitude [rad]
    rms_error: float
    min_margin: float | None  # smallest constraint margin reported (negative: violated)


def fly(vehicle: Vehicle, ref: ScenarioReference, *, duration_s: float | None = None,
        rate_hz: float = 50.0, clock: str = "auto", takeoff_timeout_s: float = 120.0,
        progress: ProgressFn | None = None) -> FlightResult:
    """Take off if needed, stream the reference for ``duration_s`` of simulated time, then
    hold; return how well it was followed."""
    if clock not in ("auto", "flight", "scenario"):
        raise ValueError(f"clock must be auto, flight or scenario, got {clock!r}")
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
                             f"clock started at boot. Start fly-scenario together with the "
                             f"SITL (it waits for the vehicle), or use --clock flight")
    if duration_s is None:
        duration_s = ref.duration_s - (t_start - t0)
        if duration_s <= 0:
            raise ValueError(f"the scenario's {ref.duration_s:g} s are over on the vehicle's "
                             f"clock (t = {t_start:.1f} s): restart the SITL, or use "
                             f"--clock flight")
    errors: list[float] = []
    margins: list[float] = []
    with vehicle.offboard(rate_hz) as stream, vehicle.subscribe(
            ["LOCAL_POSITION_NED", "ATTITUDE", "HELI_SAFETY_STATE", "HELI_PPF_STATE"]) as sub:
        build = ref.position_target if ref.horizontal else ref.attitude_target
        stream.follow(lambda t_sim: build(max(0.0, t_sim - t0)))
        if ref.horizontal:
            stream.start_mode()
        while vehicle.sim_time_s - t_start < duration_s:
            msg = vehicle.wait_message(None, sub=sub, what=f"the {ref.name} flight",
                                       timeout_s=None)
            if stream.errors:
                raise RuntimeError(f"setpoint stream stopped: {stream.errors[0]}")
            t = max(0.0, vehicle.sim_time_s - t0)
            kind = msg.get_type()
            if kind == "LOCAL_POSITION_NED" and ref.horizontal:
                target = np.array(ref.position_target(t)["pos_ned_m"])
                errors.append(float(np.linalg.norm(np.array([msg.x, msg.y, msg.z]) - target)))
            elif kind == "ATTITUDE" and not ref.horizontal:
                target = np.array(ref.attitude_target(t)["euler_rad"])
                err = np.array([msg.roll, msg.pitch, msg.yaw]) - target
                errors.append(float(np.max(np.abs((err + math.pi) % (2 * math.pi) - math.pi))))
            elif kind == "HELI_SAFETY_STATE":
                finite = [m for m in msg.margin if math.isfinite(m)]
                if finite:
                    margins.append(min(finite))
            elif kind == "HELI_PPF_STATE":
                finite = [b - abs(e) for e, b in zip(msg.error, msg.bound)
                          if math.isfinite(e) and math.isfinite(b)]
                finite += [m for m in msg.blf_margin if math.isfinite(m)]
                if finite:
                    margins.append(min(finite))
            if progress is not None:
                progress(min(vehicle.sim_time_s - t_start, duration_s), duration_s)
        flown = vehicle.sim_time_s - t_start
    if ref.horizontal:
        vehicle.hold()
    e = np.array(errors) if errors else np.array([math.nan])
    return FlightResult(clock, flown, len(errors), float(np.max(e)),
                        float(np.sqrt(np.mean(e * e))), min(margins) if margins else None)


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
