"""The reference shaper: a step target never becomes a step reference; limits hold."""

import math

import numpy as np

from autopilot.guidance.setpoint_filter import SetpointShaper, ShaperLimits, Target, wrap_pi

DT = 0.004


def run(shaper, target, n):
    refs = [shaper.reference()]
    for _ in range(n):
        refs.append(shaper.step(DT, target))
    return refs


def test_step_target_gives_continuous_limited_reference():
    # GIVEN a shaper at rest at the origin
    lim = ShaperLimits(cruise_mps=5.0, climb_mps=2.0, descent_mps=1.0, acc_hor_mps2=2.0,
                       acc_ver_mps2=1.5, jerk_mps3=6.0)
    sh = SetpointShaper(lim)
    sh.reset(np.zeros(3), 0.0)
    # WHEN the target steps 50 m north-east and 20 m up, heading 90 deg
    refs = run(sh, Target(np.array([30.0, 40.0, -20.0]), yaw_rad=math.pi / 2), 20000)
    pos = np.array([r.pos_ned_m for r in refs])
    vel = np.array([r.vel_ned_mps for r in refs])
    acc = np.array([r.acc_ned_mps2 for r in refs])
    # THEN position, velocity and acceleration move by bounded increments (continuity)
    assert np.max(np.abs(np.diff(pos, axis=0))) <= 5.0 * 1.05 * DT
    assert np.max(np.abs(np.diff(vel, axis=0))) <= 2.0 * 1.05 * DT
    assert np.max(np.abs(np.diff(acc, axis=0))) <= 6.0 * DT + 1e-12
    # and the speed limits hold to within 3 %
    assert np.max(np.hypot(vel[:, 0], vel[:, 1])) <= 5.0 * 1.03
    assert np.min(vel[:, 2]) >= -2.0 * 1.03
    assert np.max(np.hypot(acc[:, 0], acc[:, 1])) <= 2.0 * 1.05
    # and it arrives, at rest, facing east
    assert np.allclose(pos[-1], [30.0, 40.0, -20.0], atol=1e-3)
    assert np.allclose(vel[-1], 0.0, atol=1e-3)
    assert abs(refs[-1].euler_rad[2] - math.pi / 2) < 1e-3
    # and the derivatives are consistent with the position (finite differences)
    assert np.allclose(np.diff(pos, axis=0) / DT, 0.5 * (vel[1:] + vel[:-1]), atol=0.02)


def test_target_change_mid_flight_keeps_continuity():
    sh = SetpointShaper()
    sh.reset(np.zeros(3), 0.0)
    run(sh, Target(np.array([100.0, 0.0, 0.0])), 1000)  # at cruise speed
    v_before = sh.vel_ned_mps.copy()
    ref = sh.step(DT, Target(np.array([-100.0, 0.0, 0.0])))  # reverse the target
    assert np.max(np.abs(ref.vel_ned_mps - v_before)) < 2.0 * DT * 1.05


def test_nan_axis_is_velocity_controlled():
    sh = SetpointShaper(ShaperLimits(descent_mps=1.5))
    sh.reset(np.array([0.0, 0.0, -10.0]), 0.0)
    refs = run(sh, Target(np.array([0.0, 0.0, math.nan]), vel_ned_mps=np.array([0, 0, 0.7])),
               2500)
    assert abs(refs[-1].vel_ned_mps[2] - 0.7) < 1e-3
    assert refs[-1].pos_ned_m[2] > -10.0 + 0.7 * 6.0


def test_yaw_takes_the_short_way_and_wraps():
    sh = SetpointShaper()
    sh.reset(np.zeros(3), math.radians(170))
    refs = run(sh, Target(np.zeros(3), yaw_rad=math.radians(-170)), 3000)
    yaws = np.array([r.euler_rad[2] for r in refs])
    assert np.all(np.abs(yaws) <= math.pi + 1e-12)
    assert abs(wrap_pi(yaws[-1] - math.radians(-170))) < 1e-3
    assert min(abs(y) for y in yaws) > math.radians(160)  # never swung through zero


def test_leash_holds_the_reference_near_a_vehicle_that_cannot_keep_up():
    # GIVEN a target 100 m north and a vehicle that only creeps along at 0.5 m/s
    sh = SetpointShaper()
    sh.reset(np.zeros(3), 0.0)
    target = Target(np.array([100.0, 0.0, 0.0]))
    vehicle = np.zeros(3)
    leads = []
    for _ in range(int(30.0 / DT)):
        ref = sh.step(DT, target, vehicle_pos_ned_m=vehicle)
        vehicle = vehicle + np.array([0.5 * DT, 0.0, 0.0])
        leads.append(ref.pos_ned_m[0] - vehicle[0])
    # THEN the reference never runs away: past the leash it brakes within its acceleration
    # limit (a few metres at these speeds) and settles between one and two leashes ahead
    leash = sh.limits.leash_m
    assert max(leads) <= 2.5 * leash
    steady = leads[-int(10.0 / DT):]
    assert leash < min(steady) and max(steady) < 2.0 * leash


def test_leash_does_not_touch_a_vehicle_that_keeps_up():
    free, leashed = SetpointShaper(), SetpointShaper()
    for sh in (free, leashed):
        sh.reset(np.zeros(3), 0.0)
    target = Target(np.array([30.0, -20.0, -5.0]), yaw_rad=1.0)
    for _ in range(5000):
        a = free.step(DT, target)
        b = leashed.step(DT, target, vehicle_pos_ned_m=a.pos_ned_m - 0.5)  # 0.7 m behind
        assert np.array_equal(a.pos_ned_m, b.pos_ned_m)


def test_the_compiled_step_is_its_python_bit_for_bit():
    # GIVEN random shaper states, targets (some axes velocity-controlled, some headings free)
    # and vehicle positions (some far enough for the leash), under the default limits
    from autopilot.guidance.setpoint_filter import N_STATE, _compiled_step, _step_math
    rng = np.random.default_rng(17)
    lim = SetpointShaper()._lim
    compiled = _compiled_step()
    for _ in range(400):
        x = rng.normal(0.0, 5.0, N_STATE)
        tgt = rng.normal(0.0, 30.0, 3)
        tgt[rng.random(3) < 0.2] = math.nan
        v_ff = rng.normal(0.0, 2.0, 3)
        vehicle = x[:3] + rng.normal(0.0, 6.0, 3) if rng.random() < 0.7 else np.full(3, math.nan)
        yaw = math.nan if rng.random() < 0.3 else rng.uniform(-4.0, 4.0)
        args = (rng.uniform(1e-4, 0.05), tgt, v_ff, rng.uniform(0.0, 12.0),
                rng.uniform(0.5, 4.0), rng.uniform(0.5, 4.0), yaw, rng.normal(), vehicle, lim)
        a, b = x.copy(), x.copy()
        for _ in range(5):
            # WHEN both paths take the same steps
            _step_math(a, *args)
            compiled(b, *args)
        # THEN they agree to the last bit
        assert a.tobytes() == b.tobytes()
