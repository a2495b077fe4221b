"""Modes and the vehicle's command side on fake time and fake states (no plant)."""

import math

import numpy as np

from autopilot.control.base import ActuatorCmd, Diag, VehicleState
from autopilot.mavlink.modes import Mode
from autopilot.snapshot import GeoOrigin
from autopilot.vehicle import ACCEPTED, DENIED, Vehicle

ORIGIN = GeoOrigin(47.0, 8.0, 500.0)
DT_US = 4000


def state(pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), yaw=0.0):
    return VehicleState(np.array(pos, float), np.array(vel, float), np.array([0, 0, yaw], float),
                        np.zeros(3), np.zeros(2))


class FakeController:
    """Records references; ``fail`` makes it raise."""

    input_names = ("t_mr_n", "t_tr_n", "cyc_a", "cyc_b")

    def __init__(self):
        self.refs, self.fail, self.resets = [], False, 0

    def reset(self, t_s, x):
        self.resets += 1

    def update(self, t_s, x, ref):
        if self.fail:
            raise RuntimeError("boom")
        self.refs.append(ref)
        return ActuatorCmd(np.array([5886.0, 250.0, 0.0, 0.0]), self.input_names), Diag({})


class Rig:
    """A vehicle whose 'plant' is the reference itself (perfect tracking) on fake time."""

    def __init__(self, params=None, model="six_dof", controller="hover"):
        self.v = Vehicle(model, controller, {"H_RSC_RUNUP_TIME": 0.0, **(params or {})}, ORIGIN)
        if model == "six_dof":
            self.v.controller = self.fake = FakeController()
        self.t_us = 0
        self.s = state()
        self.follow = True

    def tick(self, n=1, s=None):
        for _ in range(n):
            self.t_us += DT_US
            cmd = self.v.tick(self.t_us, s or self.s)
            ref = self.v.reference
            if self.follow and ref is not None and s is None:
                self.s = state(ref.pos_ned_m, ref.vel_ned_mps, ref.euler_rad[2])
        return cmd

    def texts(self):
        return [t for _, t in self.v.drain_events()]


def test_arming_needs_a_state_and_the_ground():
    rig = Rig()
    assert rig.v.arm()[0] == DENIED  # no state yet
    rig.tick(1, state(pos=(0, 0, -20.0)))
    result, reason = rig.v.arm()
    assert result == DENIED and "not on the ground" in reason
    assert any("Arming denied" in t for t in rig.texts())
    assert rig.v.arm(force=True)[0] == ACCEPTED  # forced in the air: accepted


def test_disarmed_output_is_idle_and_disarm_in_air_refused():
    rig = Rig()
    cmd = rig.tick(1)
    assert np.all(cmd.u == 0.0)
    assert rig.v.arm() == (ACCEPTED, "")
    assert rig.fake.resets == 1
    rig.v.takeoff(5.0)
    rig.tick(1000)
    assert rig.v.mode is Mode.HOLD
    assert rig.v.disarm()[0] == DENIED
    assert rig.v.disarm(force=True)[0] == ACCEPTED and not rig.v.armed


def test_takeoff_then_hold_reports_done():
    rig = Rig({"MIS_TAKEOFF_ALT": 4.0})
    rig.tick()
    rig.v.arm()
    assert rig.v.snapshot().landed_state == 1
    assert rig.v.takeoff(None) == (ACCEPTED, "")
    assert rig.v.snapshot().landed_state == 3  # MAV_LANDED_STATE_TAKEOFF
    rig.tick(2500)
    texts = rig.texts()
    assert "Takeoff complete" in texts and "Mode HOLD" in texts
    assert abs(rig.s.pos_ned_m[2] + 4.0) < 0.05
    assert rig.v.snapshot().landed_state == 2


def test_land_detects_touchdown_and_disarms():
    rig = Rig({"COM_DISARM_LAND": 1.0, "LND_SPEED": 1.0})
    rig.tick()
    rig.v.arm()
    rig.v.takeoff(3.0)
    rig.tick(1500)
    rig.texts()
    assert rig.v.land() == (ACCEPTED, "")
    # the fake plant follows the reference down to the ground, then the ground stops it
    for _ in range(3000):
        ref = rig.v.reference
        if ref is not None:
            d = min(ref.pos_ned_m[2], 0.0)
            rig.s = state((ref.pos_ned_m[0], ref.pos_ned_m[1], d),
                          (0, 0, ref.vel_ned_mps[2] if d < 0 else 0.0))
        rig.follow = False
        rig.tick()
        if not rig.v.armed:
            break
    texts = rig.texts()
    assert "Landed" in texts and "Disarmed (landed)" in texts
    # descent speed was LND_SPEED
    vz = [r.vel_ned_mps[2] for r in rig.fake.refs[-1500:]]
    assert max(vz) <= 1.0 * 1.03


def test_position_modes_refused_for_the_attitude_model():
    v = Vehicle("flapping_attitude", "hover", {}, ORIGIN)
    v.tick(1000, state())
    for mode in (Mode.HOLD, Mode.RTL, Mode.MISSION, Mode.OFFBOARD):
        result, reason = v.set_mode(mode)
        assert result == DENIED and "horizontal position" in reason
    assert v.reposition(np.array([1.0, 0.0, -2.0]))[0] == DENIED


def test_offboard_refused_before_setpoints_then_falls_back_to_hold():
    rig = Rig({"COM_OF_LOSS_T": 0.5})
    rig.tick()
    rig.v.arm()
    result, reason = rig.v.set_mode(Mode.OFFBOARD)
    assert result == DENIED and "no offboard setpoint" in reason
    # velocity-only setpoint north at 2 m/s (position ignored: bits 0-2; yaw ignored)
    mask = 1 | 2 | 4 | 64 | 128 | 256 | 1024 | 2048
    for _ in range(10):
        rig.v.offboard_position_target(rig.t_us * 1e-6, mask, [0, 0, 0], [2.0, 0, 0])
        rig.tick()
    assert rig.v.set_mode(Mode.OFFBOARD) == (ACCEPTED, "")
    # on the ground a horizontal-only setpoint does not ask to climb: it stays landed
    for _ in range(100):
        rig.v.offboard_position_target(rig.t_us * 1e-6, mask, [0, 0, 0], [2.0, 0, 0])
        rig.tick()
    assert rig.v.land_detector.landed and np.allclose(rig.s.pos_ned_m, 0.0)
    # in the air it flies the setpoint
    rig.v.takeoff(3.0)
    rig.tick(2500)
    assert rig.v.mode is Mode.HOLD and not rig.v.land_detector.landed
    for _ in range(10):
        rig.v.offboard_position_target(rig.t_us * 1e-6, mask, [0, 0, 0], [2.0, 0, 0])
        rig.tick()
    assert rig.v.set_mode(Mode.OFFBOARD) == (ACCEPTED, "")
    for _ in range(1000):
        rig.v.offboard_position_target(rig.t_us * 1e-6, mask, [0, 0, 0], [2.0, 0, 0])
        rig.tick()
    assert abs(rig.v.reference.vel_ned_mps[0] - 2.0) < 0.01
    # a NaN in a used field is refused and changes nothing
    assert rig.v.offboard_position_target(0.0, 0, [math.nan, 0, 0], [0, 0, 0])[0] == DENIED
    # WHEN the setpoints stop; THEN HOLD after COM_OF_LOSS_T, and it brakes to a stop
    rig.tick(200)
    assert rig.v.mode is Mode.HOLD
    assert any("setpoints lost" in t for t in rig.texts())
    rig.tick(2500)
    assert abs(rig.v.reference.vel_ned_mps[0]) < 0.01


def test_controller_exception_never_escapes_and_lands():
    rig = Rig()
    rig.tick()
    rig.v.arm()
    rig.v.takeoff(5.0)
    rig.tick(1500)
    last = rig.tick()
    rig.fake.fail = True
    cmd = rig.tick()
    assert np.array_equal(cmd.u, last.u)  # the last good command is held
    assert rig.v.controller_errors == 1 and rig.v.mode is Mode.LAND
    rig.fake.fail = False
    rig.tick(10)
    assert any("failed" in t for t in rig.texts())


def test_references_carry_the_scenario_bounds():
    from sitl_plant.scenario import load_scenario
    traj = load_scenario("ma2023_cave").trajectory
    v = Vehicle("six_dof", "hover", {"H_RSC_RUNUP_TIME": 0.0}, ORIGIN, bounds=traj)
    v.controller = fake = FakeController()
    v.tick(1_000_000, state())
    v.arm()
    v.takeoff(5.0)
    v.tick(1_004_000, state())
    b = fake.refs[-1].bounds
    assert b is not None and b.names == traj.bounds_at(1.004).names
    assert np.allclose(b.hi, traj.bounds_at(1.004).hi)


def test_mission_upload_refused_keeps_the_old_mission():
    from autopilot.guidance import mission as msn
    rig = Rig()
    good = [msn.MissionItem(frame=1, command=16, x=100000, z=-5.0)]
    assert rig.v.set_mission(good) == (ACCEPTED, "")
    bad = [msn.MissionItem(frame=1, command=31000, z=-5.0)]
    result, reason = rig.v.set_mission(bad)
    assert result == DENIED and "not supported" in reason
    assert rig.v.plans.mission_items == good


def test_mission_with_takeoff_speed_loiter_and_rtl_items():
    from autopilot.guidance import mission as msn
    # GIVEN takeoff to 5 m, a speed change, a waypoint 10 m north with a 2 s hold, then RTL
    from autopilot.mavlink.codec import dialect as d
    items = [msn.MissionItem(seq=0, frame=6, command=d.MAV_CMD_NAV_TAKEOFF, param4=math.nan,
                             z=5.0),
             msn.MissionItem(seq=1, frame=2, command=d.MAV_CMD_DO_CHANGE_SPEED, param1=1,
                             param2=2.0, param3=-1),
             msn.MissionItem(seq=2, frame=1, command=d.MAV_CMD_NAV_WAYPOINT, param1=2.0,
                             param4=math.nan, x=10 * 10000, z=-5.0),
             msn.MissionItem(seq=3, frame=2, command=d.MAV_CMD_NAV_RETURN_TO_LAUNCH)]
    rig = Rig({"RTL_RETURN_ALT": 8.0})
    rig.tick()
    assert rig.v.set_mission(items) == (ACCEPTED, "")
    assert rig.v.set_mode(Mode.MISSION) == (ACCEPTED, "")  # chosen while disarmed
    assert rig.v.arm() == (ACCEPTED, "")
    assert rig.v.snapshot().mission_state == 3  # MISSION_STATE_ACTIVE
    reached, speeds = [], []
    for _ in range(6000):
        rig.tick()
        reached += rig.v.drain_reached()
        speeds.append(abs(rig.v.reference.vel_ned_mps[0]))
        if rig.v.mode is not Mode.MISSION:
            break
    # THEN every item is reached in order, the leg flew at 2 m/s, and RTL takes over
    assert reached == [0, 1, 2, 3]
    assert max(speeds) <= 2.0 * 1.03 and max(speeds) > 1.9
    assert rig.v.mode is Mode.RTL
    rig.tick(10)
    assert rig.v.reference.vel_ned_mps[2] < 0.0  # climbing to the return altitude


def test_set_mission_current_and_start_ranges():
    from autopilot.guidance import mission as msn
    rig = Rig()
    rig.tick()
    assert rig.v.set_mission_current(0)[0] == DENIED  # no mission
    items = [msn.MissionItem(seq=i, frame=1, command=16, x=i * 10000, z=-5.0)
             for i in range(3)]
    rig.v.set_mission(items)
    assert rig.v.set_mission_current(5)[0] == DENIED
    assert rig.v.set_mission_current(2) == (ACCEPTED, "")
    assert rig.v.snapshot().mission_seq == 2
    assert rig.v.mission_start(3, -1)[0] == DENIED
    assert rig.v.mission_start(1, 2) == (ACCEPTED, "")
    assert rig.v.mode is Mode.MISSION and rig.v.snapshot().mission_seq == 1


def test_alt_att_tracks_attitude_setpoints_smoothly():
    # GIVEN the altitude/attitude model hovering at 3 m in ALT_ATT (perfect-tracking fake plant)
    rig = Rig({"MIS_TAKEOFF_ALT": 3.0}, model="flapping_attitude")
    rig.tick()
    assert rig.v.arm() == (ACCEPTED, "")
    rig.tick(3000)
    assert abs(rig.s.pos_ned_m[2] + 3.0) < 0.05
    # WHEN roll 0.1 rad is commanded (a step) with thrust 0.5 (hold altitude)
    from autopilot.mavlink.frames import quat_wxyz_from_euler
    q = quat_wxyz_from_euler(np.array([0.1, 0.0, 0.0]))
    rolls = []
    for _ in range(500):
        assert rig.v.offboard_attitude_target(rig.t_us * 1e-6, 0, q, None, 0.5) == (ACCEPTED, "")
        rig.tick()
        rolls.append(rig.v.reference.euler_rad[0])
    # THEN the roll reference rises smoothly to 0.1 rad, the altitude is held
    assert abs(rolls[-1] - 0.1) < 1e-3 and np.max(np.abs(np.diff(rolls))) < 0.01
    assert abs(rig.v.reference.pos_ned_m[2] + 3.0) < 0.01
    # and the six_dof controllers refuse attitude setpoints
    v6 = Vehicle("six_dof", "hover", {}, ORIGIN)
    assert v6.offboard_attitude_target(0.0, 0, q, None, 0.5)[0] == DENIED


def test_non_finite_state_never_reaches_the_controller():
    rig = Rig()
    rig.tick()
    rig.v.arm()
    rig.tick(10)
    n = len(rig.fake.refs)
    bad = state(pos=(math.nan, 0.0, 0.0))
    cmd = rig.tick(1, s=bad)
    assert len(rig.fake.refs) == n and np.all(np.isfinite(cmd.u))
    assert rig.v.bad_states == 1 and any("non-finite" in t for t in rig.texts())


def test_snapshot_reports_the_vehicle():
    rig = Rig()
    snap = rig.v.snapshot()
    assert snap.state is None and not snap.armed and snap.prearm_problems
    rig.tick()
    snap = rig.v.snapshot()
    assert snap.prearm_problems == () and snap.mode is Mode.HOLD and snap.landed_state == 1
    assert snap.mission_state == 1 and snap.controller == "hover"
    rig.v.arm()
    rig.tick()
    snap = rig.v.snapshot()
    assert snap.armed and snap.reference is not None and snap.t_us == rig.t_us


def test_bad_parameter_in_flight_keeps_limits_and_blocks_arming():
    params = {"H_RSC_RUNUP_TIME": 0.0}
    v = Vehicle("six_dof", "hover", params, ORIGIN)
    v.controller = FakeController()
    v.tick(4000, state())
    v.arm()
    v.takeoff(5.0)
    params["MPC_XY_CRUISE"] = 0.0  # a PARAM_SET that the shaper cannot use
    v.tick(8000, state())
    assert v.shaper.limits.cruise_mps == 5.0
    assert any("limits unchanged" in t for _, t in v.drain_events())
    v.disarm(force=True)
    result, reason = v.arm()
    assert result == DENIED and "MPC_XY_CRUISE" in reason


def test_mode_failure_falls_back_to_land():
    rig = Rig()
    rig.tick()
    rig.v.arm()
    rig.v.takeoff(5.0)
    rig.tick(1500)

    def broken(ctx):
        raise ZeroDivisionError("bug")
    rig.v.flight_mode.on_step = broken
    rig.tick()
    assert rig.v.mode is Mode.LAND and any("failed" in t for t in rig.texts())


def test_arming_in_offboard_without_setpoints_holds():
    rig = Rig()
    rig.tick()
    assert rig.v.set_mode(Mode.OFFBOARD)[0] == DENIED  # disarmed: still needs setpoints
    rig.v.mode = Mode.OFFBOARD  # as an ArduPilot GUIDED selection leaves it
    assert rig.v.arm() == (ACCEPTED, "")
    assert rig.v.mode is Mode.HOLD and any("holding" in t for t in rig.texts())
    assert rig.v.takeoff(3.0) == (ACCEPTED, "")


def test_nan_means_unset_for_takeoff_altitude_and_reposition_yaw():
    rig = Rig({"MIS_TAKEOFF_ALT": 4.0})
    rig.tick()
    rig.v.arm()
    assert rig.v.takeoff(math.nan) == (ACCEPTED, "")
    rig.tick(2500)
    assert abs(rig.s.pos_ned_m[2] + 4.0) < 0.05
    assert rig.v.reposition(np.array([5.0, 0.0, math.nan]), math.nan, None) == (ACCEPTED, "")
    rig.tick(2500)
    assert np.allclose(rig.s.pos_ned_m, [5.0, 0.0, -4.0], atol=0.05)
    assert rig.v.takeoff(-3.0)[0] == DENIED
