"""Closed-loop flights of the Vehicle against the real plant in-process (no sockets).

The plants are the ground-start scenarios ``sitl_six_dof`` / ``sitl_flapping`` (at rest, zero
thrust, light gusts for the 6-DOF) with the plant process's ground contact; the safe SODO full
flight also runs in calm air with the test helper's simpler clamp (``sim.py``). The SODO
observers integrate the commanded input, so the scenario lets the cyclic slew freely (see
``sitl_six_dof.toml``); the take-off test below flies it in the scenario's gusts.

Tolerances: hold within 0.5 m of the commanded point, reposition within 1 m, each waypoint
reached (acceptance radius 2 m), mission end within 2 m of the last waypoint, the return
altitude reached within 0.5 m, landed within 0.5 m horizontally of home (RTL lands on home).
"""

import numpy as np
import pytest

from autopilot.guidance import mission as msn
from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.modes import Mode
from autopilot.mavlink.frames import geodetic_from_ned
from sitl_plant.scenario import load_scenario

from autopilot.vehicle import Vehicle

from .sim import ORIGIN, Sim, make_sim

PARAMS = {"MIS_TAKEOFF_ALT": 10.0, "RTL_RETURN_ALT": 15.0, "MPC_XY_CRUISE": 5.0,
          "NAV_ACC_RAD": 2.0, "COM_DISARM_LAND": 1.0, "LND_SPEED": 1.0}


def waypoint(seq, n_m, e_m, alt_m, hold_s=0.0):
    lat, lon, _ = geodetic_from_ned(np.array([n_m, e_m, 0.0]), ORIGIN.lat_deg, ORIGIN.lon_deg,
                                    ORIGIN.alt_amsl_m)
    return msn.MissionItem.at(d.MAV_CMD_NAV_WAYPOINT, d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                              float(lat), float(lon), seq=seq, param1=hold_s,
                              param4=float("nan"), z=alt_m)


def fly_takeoff_hold(sim):
    v = sim.vehicle
    assert v.arm() == (0, "")
    assert v.takeoff(10.0) == (0, "")
    sim.run_until(lambda s: s.vehicle.mode is Mode.HOLD, 40, "takeoff complete")
    assert "Takeoff complete" in sim.texts()
    sim.run_for(5.0)
    pos = sim.state().pos_ned_m
    assert abs(pos[2] + 10.0) < 0.5 and np.hypot(pos[0], pos[1]) < 0.5, pos


def fly_reposition(sim):
    assert sim.vehicle.reposition(np.array([20.0, 0.0, -10.0])) == (0, "")
    sim.run_for(14.0)
    pos = sim.state().pos_ned_m
    assert np.linalg.norm(pos - [20.0, 0.0, -10.0]) < 1.0, pos


def fly_land(sim, timeout_s=40.0):
    v = sim.vehicle
    sim.run_until(lambda s: not s.vehicle.armed, timeout_s, "landed and disarmed")
    assert "Landed" in sim.texts() and any(t.startswith("Disarmed") for t in sim.texts())
    assert abs(sim.state().pos_ned_m[2]) < 0.2
    assert v.controller_errors == 0


@pytest.mark.parametrize("controller, ground, calm", [("safe_sodo", "clamp", True),
                                                       ("hover", "scenario", False),
                                                       ("ppc_nn", "scenario", False)])
def test_six_dof_full_flight(controller, ground, calm):
    # GIVEN the 6-DOF helicopter cold on the ground (zero thrust; the vehicle runs the rotor up)
    sim = make_sim("six_dof", controller, PARAMS, ground=ground, calm=calm)
    v = sim.vehicle
    # WHEN it arms, takes off to 10 m and holds; THEN it holds the point
    fly_takeoff_hold(sim)
    # WHEN repositioned 20 m north; THEN it holds there
    fly_reposition(sim)
    # WHEN a 4-waypoint mission is uploaded and started; THEN each item is reached in order
    pts = [(20.0, 20.0, 12.0), (0.0, 20.0, 12.0), (0.0, 0.0, 10.0), (10.0, 0.0, 10.0)]
    items = [waypoint(i, *p) for i, p in enumerate(pts)]
    assert v.set_mission(items) == (0, "")
    assert v.mission_start(0, -1) == (0, "")
    sim.run_until(lambda s: s.vehicle.mode is not Mode.MISSION, 80, "mission finished")
    assert sim.reached == [0, 1, 2, 3]
    assert v.mode is Mode.HOLD and v.snapshot().mission_state == 5  # MISSION_STATE_COMPLETE
    assert np.linalg.norm(sim.state().pos_ned_m - [10.0, 0.0, -10.0]) < 2.0
    # WHEN returning to launch; THEN it climbs to 15 m, flies home, lands and disarms
    assert v.return_to_launch() == (0, "")
    sim.run_until(lambda s: s.vehicle.mode is Mode.LAND, 60, "RTL over home")
    assert min(p[2] for p in sim.log_pos[-2000:]) < -14.5  # the return altitude was reached
    fly_land(sim)
    assert np.hypot(*sim.state().pos_ned_m[:2]) < 0.5  # RTL lands on home


def test_flapping_ppc_nn_alt_att_paper_references():
    # GIVEN the small altitude/attitude model with the prescribed-performance controller and
    # its paper scenario's attitude references and flapping bounds
    traj = load_scenario("cja2018_flapping").trajectory
    sim = make_sim("flapping_attitude", "ppc_nn", PARAMS, bounds=traj, attitude_reference=traj)
    v = sim.vehicle
    assert v.mode is Mode.ALT_ATT
    # modes that need a horizontal position are refused with a reason
    result, reason = v.set_mode(Mode.HOLD)
    assert result == 2 and "horizontal position" in reason
    # WHEN it arms in ALT_ATT on the ground and flies 12 s
    assert v.arm() == (0, "")
    sim.run_for(12.0)
    # THEN it holds 10 m, tracks the filtered square waves, flapping inside +-0.3 rad
    assert abs(sim.state().pos_ned_m[2] + 10.0) < 0.3
    euler = np.array(sim.log_euler[-2000:])
    ref = np.array(sim.log_euler_ref[-2000:])
    assert np.ptp(ref[:, 0]) > 0.3  # the +-0.2 rad square wave is active
    assert np.max(np.abs(euler - ref)) < 0.1
    assert np.max(np.abs(np.array(sim.log_flap))) < 0.3
    assert v.reference.bounds is not None and "flap_a_rad" in v.reference.bounds.names
    assert v.controller_errors == 0


def test_six_dof_safe_sodo_takeoff_from_the_plant_ground():
    sim = make_sim("six_dof", "safe_sodo", PARAMS)
    fly_takeoff_hold(sim)


@pytest.mark.parametrize("controller, held", [("safe_sodo", True), ("safe_sodo_nospa", False)])
def test_cave_bounds_shape_the_hold_reference(controller, held):
    # GIVEN the cave scenario's plant (disturbances included) hovering at 10 m at t = 40 s, and
    # a vehicle given the scenario's bounds, force-armed in the air, in HOLD at 10 m
    sc = load_scenario("ma2023_cave")
    plant = sc.make_plant()
    x0, u0 = sc.model.hover_trim(sc.params, pos_ned_m=(0.0, 0.0, -10.0))
    plant.reset(x0, u0, t0_us=40_000_000)
    sim = Sim(Vehicle("six_dof", controller, {}, ORIGIN, bounds=sc.trajectory), plant,
              sc.control_period_us)
    sim.tick()
    assert sim.vehicle.arm(force=True) == (0, "")
    assert sim.vehicle.mode is Mode.HOLD
    # WHEN the floor rises to 11 m around t = 55 s (above the held 10 m)
    sim.run_for(25.0)
    ts = np.array(sim.log_t_s)
    down = np.array(sim.log_pos)[:, 2]
    floor_d = np.array([sc.trajectory.bounds_at(t).hi[2] for t in ts])
    margin = np.min(floor_d - down)
    # THEN with the SPA the helicopter rises over it; without, it is violated (the control case)
    assert (margin > 0.2) if held else (margin < -0.5), margin
    assert sim.vehicle.controller_errors == 0
