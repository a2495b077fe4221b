"""LAND and the landed state, in-process on the real plant of the ground-start scenario
(``sim.py``: the plant process's ground contact, ``ground_events`` its liftoff/touchdown
reports), and the land detector's rules on their own.

* LAND sent while still moving brakes, comes back to the point where it was accepted and
  touches down within 0.5 m of it (still air), below 1 m/s.
* Armed in HOLD on the ground for 60 s of simulated time, in the scenario's gusts, with each
  controller of the 6-DOF model: no liftoff (the plant reports none and the vehicle never
  rises), the landed state is kept (MAV_LANDED_STATE_ON_GROUND), the disturbance observers
  hold no estimate (nothing wound up against the ground); then a normal takeoff.
* RTL commanded on the ground stays on the ground (PX4's "already landed").
"""

import numpy as np
import pytest

from autopilot.control.registry import controller_names
from autopilot.guidance.land_detector import (
    CLIMB_REQUEST_M,
    REST_S,
    LandDetector,
    climb_requested,
)
from autopilot.guidance.setpoint_filter import Target
from autopilot.mavlink.modes import Mode
from autopilot.guidance.arming import trim_command

from .sim import make_sim
from .test_modes import state

ON_GROUND = 1  # MAV_LANDED_STATE_ON_GROUND


def _touchdowns(sim):
    return [e for e in sim.ground_events if e.kind == "touchdown"]


def test_land_sent_while_moving_touches_down_where_it_was_accepted():
    # GIVEN the 6-DOF helicopter at 10 m in still air, flying to a point 20 m north
    sim = make_sim("six_dof", "safe_sodo", {"COM_DISARM_LAND": 1.0}, calm=True)
    v = sim.vehicle
    assert v.arm() == (0, "") and v.takeoff(10.0) == (0, "")
    sim.run_until(lambda s: s.vehicle.mode is Mode.HOLD, 40, "takeoff complete")
    assert v.reposition(np.array([20.0, 0.0, -10.0])) == (0, "")
    # WHEN LAND is sent within 1 m of the point, still moving at about 3.5 m/s
    sim.run_until(lambda s: s.state().pos_ned_m[0] >= 19.0, 30, "19 m north")
    s = sim.state()
    land_point = np.array(s.pos_ned_m[:2])
    assert np.hypot(*s.vel_ned_mps[:2]) > 2.5, s.vel_ned_mps
    assert v.land() == (0, "")
    # THEN it brakes, comes back, descends on the point and touches down there, gently
    sim.run_until(lambda s: _touchdowns(s), 60, "touchdown")
    touchdown = _touchdowns(sim)[0]
    miss_m = float(np.hypot(*(sim.state().pos_ned_m[:2] - land_point)))
    print(f"touchdown {miss_m:.3f} m from the LAND point, {touchdown.text}")
    assert miss_m < 0.5
    assert touchdown.down_speed_mps < 1.0 and touchdown.horizontal_speed_mps < 0.3
    sim.run_until(lambda s: not s.vehicle.armed, 10, "landed and disarmed")
    assert "Landed" in sim.texts() and len(_touchdowns(sim)) == 1  # no bounce
    assert float(np.hypot(*(sim.state().pos_ned_m[:2] - land_point))) < 0.5


@pytest.mark.parametrize("controller", controller_names("six_dof"))
def test_armed_in_hold_on_the_ground_stays_landed_then_takes_off(controller):
    # GIVEN the 6-DOF helicopter on the ground in the scenario's gusts, armed in HOLD
    sim = make_sim("six_dof", controller, {"MIS_TAKEOFF_ALT": 5.0})
    v = sim.vehicle
    assert v.mode is Mode.HOLD and v.arm() == (0, "")
    # WHEN it waits 60 s of simulated time with no command
    sim.run_for(60.0)
    # THEN it never left the ground: no liftoff, no height, landed all along, nothing wound up
    pos = np.array(sim.log_pos)
    assert sim.ground_events == [], [e.text for e in sim.ground_events]
    assert pos[:, 2].min() > -0.01 and np.abs(pos[:, :2]).max() < 0.01
    assert v.armed and v.mode is Mode.HOLD and v.land_detector.landed
    assert v.snapshot().landed_state == ON_GROUND
    # at ground idle: the rotor turns, its thrust well below the weight (no gust lifts it)
    assert sim.plant.u_applied[0] < 0.85 * trim_command("six_dof").u[0]
    dhat = {k: val for k, val in v.diag.items() if k.startswith("dhat")}
    assert all(np.all(val == 0.0) for val in dhat.values()), dhat
    # AND THEN a normal takeoff: to 5 m, held, without an overshoot
    assert v.takeoff() == (0, "")
    sim.run_until(lambda s: s.vehicle.mode is Mode.HOLD, 30, "takeoff complete")
    sim.run_for(3.0)
    pos = np.array(sim.log_pos[-750:])
    assert np.abs(pos[:, 2] + 5.0).max() < 0.5 and np.abs(pos[:, :2]).max() < 0.5
    assert [e.kind for e in sim.ground_events] == ["liftoff"]
    assert v.snapshot().landed_state == 2 and v.controller_errors == 0  # IN_AIR


def test_rtl_on_the_ground_stays_landed():
    sim = make_sim("six_dof", "hover", {"H_RSC_RUNUP_TIME": 0.0}, calm=True)
    v = sim.vehicle
    assert v.arm() == (0, "")
    sim.run_for(0.5)
    assert v.return_to_launch() == (0, "")
    sim.run_for(5.0)
    assert any("already landed" in t for t in sim.texts())
    assert sim.ground_events == [] and v.land_detector.landed and v.mode is Mode.RTL


# ---- the detector's rules (pure) -------------------------------------------------------------
def test_climb_requested_by_height_or_upward_velocity():
    nan = float("nan")
    assert climb_requested(Target(np.array([0.0, 0.0, -5.0])), 0.0)
    assert not climb_requested(Target(np.array([0.0, 0.0, -CLIMB_REQUEST_M / 2])), 0.0)
    assert not climb_requested(Target(np.array([3.0, 0.0, 0.0])), 0.0)  # horizontal only
    down = Target(np.array([0.0, 0.0, nan]), vel_ned_mps=np.array([0.0, 0.0, 0.7]))
    up = Target(np.array([0.0, 0.0, nan]), vel_ned_mps=np.array([0.0, 0.0, -0.5]))
    assert not climb_requested(down, 0.0) and climb_requested(up, 0.0)
    assert not climb_requested(Target(np.array([nan, nan, nan])), 0.0)


def test_detector_landed_until_a_climb_then_lands_again_at_rest():
    d = LandDetector()
    d.reset(landed=True)
    hold_ground = Target(np.zeros(3))
    assert d.update(0.0, state(), 0.0, hold_ground)
    assert not d.update(0.1, state(), 0.0, Target(np.array([0.0, 0.0, -3.0])))
    # back on the ground at rest, the target at ground level: landed after REST_S
    t = 1.0
    assert not d.update(t, state(), 0.0, hold_ground)
    assert not d.update(t + REST_S / 2, state(), 0.0, hold_ground)
    # moving resets the rest timer
    assert not d.update(t + REST_S * 0.9, state(vel=(0.5, 0, 0)), 0.0, hold_ground)
    assert not d.update(t + REST_S * 1.5, state(), 0.0, hold_ground)
    assert d.update(t + REST_S * 2.6, state(), 0.0, hold_ground)
    # in the air, never landed by rest; a mode's touchdown report lands it at once
    d.reset(landed=False)
    assert not d.update(5.0, state(pos=(0, 0, -2.0)), 0.0, hold_ground)
    assert d.update(5.1, state(), 0.0, Target(np.array([0.0, 0.0, float("nan")])),
                    touchdown=True)
