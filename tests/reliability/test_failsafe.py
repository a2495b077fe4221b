"""Each failsafe of ``autopilot.failsafe.evaluate``, driven by a fake clock (pure: no sockets,
no processes), and the geofence and constraint checks of the vehicle core in-process (a real
plant ticked by ``tests/guidance/sim.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot import failsafe as fs
from autopilot.clock import FakeClock
from autopilot.control.base import Bounds
from autopilot.guidance import mission as msn
from autopilot.guidance.geofence import Fence
from autopilot.mavlink.codec import dialect
from autopilot.mavlink.frames import geodetic_from_ned
from autopilot.mavlink.modes import Mode
from autopilot.params import ParamStore, check
from tests.guidance.sim import ORIGIN, make_sim

Flag = fs.Flag
FLYING = dict(armed=True, airborne=True)


class Runner:
    """Feeds ``evaluate`` a health record per 0.1 s of fake wall time; records what comes out."""

    def __init__(self, params: fs.FailsafeParams):
        self.p, self.clock, self.state = params, FakeClock(), fs.FailsafeState()
        self.modes: list[tuple[float, Mode]] = []
        self.texts: list[str] = []

    def step(self, health: fs.Health, for_s: float = 0.1) -> fs.Decision:
        decision = None
        for _ in range(max(1, round(for_s / 0.1))):
            self.clock.advance(0.1)
            decision = fs.evaluate(self.state, health, self.p, self.clock.now_s())
            self.state = decision.state
            if decision.enter is not None:
                self.modes.append((self.clock.now_s(), decision.enter))
            self.texts += [t for _, t in decision.events]
        return decision


@pytest.mark.parametrize("act, mode", [(1, Mode.HOLD), (2, Mode.RTL), (3, Mode.LAND)])
def test_gcs_link_loss_takes_the_parameters_action_once_and_clears_when_the_link_returns(
        act, mode):
    r = Runner(fs.FailsafeParams(dl_loss_t_s=5.0, dll_act=act))
    for k in range(1, 50):  # up to 4.9 s of silence: nothing yet
        assert r.step(fs.Health(gcs_silence_s=k / 10, **FLYING)).active == Flag.NONE
    for k in range(50, 80):  # from 5 s: the action, once
        d = r.step(fs.Health(gcs_silence_s=k / 10, **FLYING))
        assert d.active & Flag.GCS_LOSS
    assert [m for _, m in r.modes] == [mode]
    assert any(t.startswith("Failsafe: no GCS heartbeat") and mode.value in t
               for t in r.texts)
    d = r.step(fs.Health(gcs_silence_s=0.2, **FLYING))  # a heartbeat again
    assert d.active == Flag.NONE and "Failsafe cleared: ground station link regained" in r.texts
    assert len(r.modes) == 1  # the mode is left to the ground station


def test_gcs_link_loss_is_not_triggered_on_the_ground_nor_before_a_gcs_was_heard_nor_when_off():
    r = Runner(fs.FailsafeParams(dl_loss_t_s=2.0, dll_act=2))
    assert r.step(fs.Health(armed=True, airborne=False, gcs_silence_s=100.0), 3).active == 0
    assert r.step(fs.Health(armed=False, airborne=False, gcs_silence_s=100.0), 3).active == 0
    assert r.step(fs.Health(gcs_silence_s=None, **FLYING), 3).active == 0
    off = Runner(fs.FailsafeParams(dl_loss_t_s=2.0, dll_act=0))
    d = off.step(fs.Health(gcs_silence_s=10.0, **FLYING))
    assert d.active & Flag.GCS_LOSS and off.modes == []  # reported, no action
    assert any("NAV_DLL_ACT 0: no action" in t for t in off.texts)


def test_offboard_setpoint_loss_holds():
    r = Runner(fs.FailsafeParams())
    d = r.step(fs.Health(offboard_lost=True, **FLYING))
    assert d.active == Flag.OFFBOARD_LOSS and r.modes[0][1] is Mode.HOLD
    assert r.step(fs.Health(**FLYING), 0.5).active == Flag.OFFBOARD_LOSS  # clears after 1 s
    assert r.step(fs.Health(**FLYING), 1.0).active == Flag.NONE


def test_plant_link_loss_is_reported_then_the_last_command_is_held_for_the_bound_then_land():
    r = Runner(fs.FailsafeParams(hil_loss_t_s=1.0, hil_hold_t_s=3.0))
    flags = []
    for k in range(1, 51):
        flags.append((k / 10, r.step(fs.Health(hil_silence_s=k / 10, **FLYING)).active))
    first_loss = next(s for s, f in flags if f & Flag.HIL_LOSS)
    first_descent = next(s for s, f in flags if f & Flag.HIL_DESCENT)
    assert first_loss == pytest.approx(1.0) and first_descent == pytest.approx(4.0)
    assert [m for _, m in r.modes] == [Mode.LAND]  # only at the end of the hold
    assert any("no state from the plant" in t for t in r.texts)
    d = r.step(fs.Health(hil_silence_s=0.0, **FLYING))
    assert d.active == Flag.NONE and "Failsafe cleared: plant link regained" in r.texts


def test_plant_link_loss_on_the_ground_disarmed_is_reported_without_an_action():
    r = Runner(fs.FailsafeParams(hil_loss_t_s=1.0, hil_hold_t_s=0.0))
    d = r.step(fs.Health(hil_silence_s=30.0))
    assert d.active == Flag.HIL_LOSS and r.modes == []


@pytest.mark.parametrize("action, mode", [(0, None), (1, None), (2, Mode.HOLD), (3, Mode.RTL),
                                          (5, Mode.LAND)])
def test_geofence_breach_takes_gf_action(action, mode):
    r = Runner(fs.FailsafeParams(gf_action=action))
    d = r.step(fs.Health(fence_breach="outside the inclusion circle (item 0)", **FLYING))
    assert d.active == Flag.GEOFENCE
    assert [m for _, m in r.modes] == ([mode] if mode else [])
    assert any("geofence breach" in t for t in r.texts)


def test_constraint_breach_is_a_warning_and_a_flag_and_two_failsafes_take_the_safest_action():
    r = Runner(fs.FailsafeParams(gf_action=2))
    d = r.step(fs.Health(constraint_breach="pos_d_m -3 outside [-2, 0]", **FLYING))
    assert d.active == Flag.CONSTRAINT and r.modes == []
    d = r.step(fs.Health(fence_breach="x", controller_errors=1, **FLYING))
    assert d.active & Flag.GEOFENCE and d.active & Flag.CONTROLLER
    assert r.modes[-1][1] is Mode.LAND  # LAND beats the fence's HOLD


def test_gf_action_4_termination_is_refused_by_the_parameter_rules():
    store = ParamStore()
    store.set("GF_ACTION", 4)
    assert any("GF_ACTION 4" in p for p in check(store))


# ---------------------------------------------------------------- geofence shapes
def _fence_item(seq, cmd, north_m, east_m, p1):
    """A fence item at north/east of the origin (fence items are lat/lon, MAVLink's frames)."""
    lat, lon, _ = geodetic_from_ned(np.array([north_m, east_m, 0.0]), ORIGIN.lat_deg,
                                    ORIGIN.lon_deg, ORIGIN.alt_amsl_m)
    return msn.MissionItem.at(cmd, dialect.MAV_FRAME_GLOBAL, float(lat), float(lon), seq=seq,
                              param1=p1, mission_type=msn.FENCE)


def test_fence_inclusion_polygon_and_exclusion_circle():
    square = [(-50, -50), (-50, 50), (50, 50), (50, -50)]
    items = [_fence_item(i, dialect.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, n, e, 4)
             for i, (n, e) in enumerate(square)]
    items.append(_fence_item(4, dialect.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 20.0, 0.0, 5.0))
    fence = Fence.from_items(items, ORIGIN)
    assert fence.breach([0.0, 0.0, -10.0]) is None
    assert "outside the inclusion polygon" in fence.breach([60.0, 0.0, -10.0])
    assert "inside the exclusion circle" in fence.breach([22.0, 1.0, -10.0])


def test_a_vehicle_flying_out_of_its_fence_reports_the_breach_and_its_action_holds_it():
    """In-process: real plant, the vehicle core, the failsafe decision applied as the node
    does; an inclusion circle of 8 m, a reposition to 20 m north."""
    sim = make_sim("six_dof", "safe_sodo", {"H_RSC_RUNUP_TIME": 0.0}, calm=True)
    v = sim.vehicle
    circle = _fence_item(0, dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0.0, 0.0, 8.0)
    assert v.set_fence([circle])[0] == 0
    assert v.snapshot().fence_loaded
    assert v.arm()[0] == 0 and v.takeoff(5.0)[0] == 0
    sim.run_until(lambda s: v.mode is Mode.HOLD, 30, "takeoff")
    assert v.reposition(np.array([20.0, 0.0, -5.0]))[0] == 0
    state, p = fs.FailsafeState(), fs.FailsafeParams(gf_action=2)
    breached_at = None
    for _ in range(250 * 20):
        sim.tick()
        d = fs.evaluate(state, fs.Health(armed=v.armed, airborne=v.airborne(),
                                         fence_breach=v.fence_breach), p, sim.plant.t_s)
        state = d.state
        if d.enter is not None:
            v.failsafe_enter(d.enter, d.reason)
            breached_at = np.array(sim.state().pos_ned_m)
            break
    assert breached_at is not None and 8.0 <= np.hypot(*breached_at[:2]) < 9.0
    assert v.mode is Mode.HOLD and state.active & fs.Flag.GEOFENCE
    sim.run_for(8.0)
    stop = np.array(sim.state().pos_ned_m)
    assert stop[0] < 19.0  # braked (5 m/s, 2 m/s^2) short of the 20 m target, and stays
    sim.run_for(3.0)
    assert np.linalg.norm(np.array(sim.state().pos_ned_m) - stop) < 0.5
    assert any("Failsafe" in t for t in sim.texts())


def test_constraint_breach_of_the_scenarios_bounds_names_the_channel():
    bounds = Bounds(("pos_d_m",), np.array([-2.0]), np.array([0.0]), np.zeros(1), np.zeros(1))
    sim = make_sim("six_dof", "safe_sodo", calm=True)
    assert fs.constraint_breach(sim.state(), bounds) is None
    s = sim.state()
    high = type(s)(pos_ned_m=np.array([0.0, 0.0, -3.0]), vel_ned_mps=s.vel_ned_mps,
                   euler_rad=s.euler_rad, omega_frd_radps=s.omega_frd_radps, flap_rad=s.flap_rad)
    assert fs.constraint_breach(high, bounds).startswith("pos_d_m -3 outside")
