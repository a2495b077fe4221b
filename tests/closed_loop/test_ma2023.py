"""The 2023 paper's SODO-based safe tracking controller on the cave scenario, and its Fig. 14
variants, against the real 6-DOF plant (spec paper-ma2023-spa-sodo.md sections 5-12).

Each variant flies the full 80 s once (module-scoped fixtures); the assertions compare with the
figures of the spec's section 12, with margins where our sampled controller (250 Hz, commands
held) legitimately differs from the spec's reference simulation (controller inside RK4).
"""

import numpy as np
import pytest

from autopilot.control import _compiled as cp
from autopilot.control.base import Bounds, Reference, VehicleState
from autopilot.control.safe_sodo import (
    VARIANTS,
    SafeSodoController,
    SafeSodoGains,
)
from autopilot.control.blocks.safety import CASE_LOWER, CASE_NORMAL, CASE_UPPER
from sitl_plant.closed_loop import ExitStatus, run_closed_loop
from sitl_plant.models.six_dof import Disturbance
from sitl_plant.scenario import load_scenario

SCENARIO = "ma2023_cave"
CONSTRAINED = ("pos_e_m", "pos_d_m", "phi_rad", "theta_rad", "psi_rad", "flap_a_rad",
               "flap_b_rad")
AFTER_TRANSIENT_S = 5.0


def _fly(gains: SafeSodoGains, duration_s=None, x0=None):
    sc = load_scenario(SCENARIO)
    res = run_closed_loop(sc.make_plant(x0), SafeSodoController(gains), sc.trajectory,
                          sc.duration_s if duration_s is None else duration_s,
                          sc.control_period_us, scenario=sc.name)
    assert res.exit is ExitStatus.COMPLETED, res.message
    return res


@pytest.fixture(scope="module")
def proposed():
    return _fly(VARIANTS["safe_sodo"]())


@pytest.fixture(scope="module")
def no_spa():
    return _fly(VARIANTS["safe_sodo_nospa"]())


@pytest.fixture(scope="module")
def no_sodo():
    return _fly(VARIANTS["safe_sodo_nosodo"]())


@pytest.fixture(scope="module")
def rbp():
    return _fly(VARIANTS["safe_sodo_rbp"]())


def _z_tracking_of_safe_reference(res):
    late = res.t_s >= AFTER_TRANSIENT_S
    err = res.vehicle("pos_d_m") - res.diag["pos_s_ned_m"][:, 2]
    return np.sqrt(np.mean(err[late] ** 2))


def _first_case(res, case, before_s):
    hit = np.nonzero((res.diag["spa_case_pos"][:, 2] == case) & (res.t_s < before_s))[0]
    return res.t_s[hit[0]] if len(hit) else np.inf


# ------------------------------------------------------------------ proposed scheme
def test_every_constrained_state_stays_inside_its_time_varying_bounds(proposed):
    # GIVEN the proposed scheme flown through the cave for 80 s
    margins = proposed.constraint_margins()
    # THEN no constrained state ever leaves its bounds, and the position and angle margins are
    # those of the spec (section 12: Y 2.12 m, Z 1.14 m, phi 0.199, theta 0.087, psi 0.168 rad,
    # a 0.106, b 0.095 rad); under the ceiling Z keeps the full safety distance
    # sigma = (Z_u - Z_l) / 4 = 1.13 m; b loses ~10 % of its margin to the cyclic spikes at the
    # SPA slope kinks, which the 250 Hz sampling and the plant's slew limit make larger
    for name in CONSTRAINED:
        assert margins[name]["violated_s"] == 0.0, (name, margins[name])
        assert margins[name]["min_margin"] > 0.0, (name, margins[name])
    expected = {"pos_e_m": 2.12, "pos_d_m": 1.14, "phi_rad": 0.199, "theta_rad": 0.087,
                "psi_rad": 0.168, "flap_a_rad": 0.106, "flap_b_rad": 0.095}
    for name, spec in expected.items():
        assert margins[name]["min_margin"] == pytest.approx(spec, rel=0.15), name
    # and the controller's own margin diagnostic agrees with the run's
    np.testing.assert_allclose(np.min(proposed.diag["margin_pos_d_m"]),
                               margins["pos_d_m"]["min_margin"], rtol=1e-12)


def test_the_original_reference_is_tracked_when_no_violation_is_predicted(proposed):
    # GIVEN the samples after the initial transient where every position SPA channel is in
    # case 3 (normal tracking, x_s = x_d)
    normal = np.all(proposed.diag["spa_case_pos"] == CASE_NORMAL, axis=1)
    sel = normal & (proposed.t_s >= AFTER_TRANSIENT_S)
    assert 0.3 < np.mean(normal) < 0.6  # spec: no SBV predicted 42 % of the time
    np.testing.assert_array_equal(proposed.diag["pos_s_ned_m"][normal],
                                  proposed.ref[normal, :3])
    # THEN Y and Z follow the original trajectory (spec rms 0.040 m, 0.011 m)
    rms_y = np.sqrt(np.mean((proposed.vehicle("pos_e_m") - proposed.ref[:, 1])[sel] ** 2))
    rms_z = np.sqrt(np.mean((proposed.vehicle("pos_d_m") - proposed.ref[:, 2])[sel] ** 2))
    assert rms_y < 2 * 0.040 and rms_z < 2 * 0.011
    # and X lags its 2 m/s ramp by the DSC filter lag X_d'/K_lambda1 = 0.4 m (spec 0.39 m)
    cruise = proposed.t_s > 30.0
    lag = proposed.ref[cruise, 0] - proposed.vehicle("pos_n_m")[cruise]
    assert np.mean(lag) == pytest.approx(2.0 / 5.0, abs=0.05)


def test_the_spa_acts_before_the_ceiling_and_the_floor(proposed):
    # GIVEN Z_d = -10 m, the ceiling bulge (Z_d enters the sigma band at 19.45 s, crosses the
    # bound at 21.69 s) and the floor bulge (49.76 s, 52.25 s)
    # THEN the 1 s look-ahead switches Z to case 2 (ceiling) and case 1 (floor) earlier
    # (spec 18.24 s and 48.52 s; the analytic switching instants of the SPA are 18.20, 48.50)
    t_ceiling = _first_case(proposed, CASE_LOWER, 30.0)
    t_floor = _first_case(proposed, CASE_UPPER, 60.0)
    assert 17.9 < t_ceiling < 18.5 and 48.2 < t_floor < 48.8


# SODO accuracy, spec section 12 (proposed, t >= 5 s): the error enters 5 % of the disturbance
# peak after 0.48 s (d1), 0.40 s (d2), 0.20 s (d3); rms error / rms value 0.25, 0.27, 0.16 %
SODO_GROUPS = {  # observer -> (disturbance channels, estimate diagnostic, kappa1 [1/s])
    "d1": (slice(Disturbance.D1_N_MPS2, Disturbance.D1_D_MPS2 + 1), "dhat1_ned_mps2", 12.0),
    "d2": (slice(Disturbance.D2_P_RADPS2, Disturbance.D2_R_RADPS2 + 1), "dhat2_frd_radps2", 20.0),
    "d3": (slice(Disturbance.D3_A_RADPS, Disturbance.D3_B_RADPS + 1), "dhat3_radps", 40.0),
}
SPEC_SODO_SETTLE_S = {"d1": 0.48, "d2": 0.40, "d3": 0.20}
SPEC_SODO_RMS_PCT = {"d1": 0.25, "d2": 0.27, "d3": 0.16}
SODO_START_TRANSIENT_S = 0.25  # the observers' own convergence from their zero initial estimate


def _sodo_errors(res, group):
    """(|d_hat - d| per sample (K,), the 5 % band, the error per channel (K, n), d (K, n))."""
    chans, name, _ = SODO_GROUPS[group]
    d = res.dist[:, chans]
    err = res.diag[name] - d
    return np.linalg.norm(err, axis=1), 0.05 * np.max(np.linalg.norm(d, axis=1)), err, d


def _start_undershoot_bound(res, group):
    """|d~(t)| bound of the continuous SODO's free response from its zero initial estimate,
    d~(0) = d(0), d~_dot(0) = d_dot(0): with the double pole -w (kappa1 = 2 w, kappa2 = w^2),
    d~(t) = exp(-w t) ((1 - w t) d~(0) + t d~_dot(0)); past its zero crossing |d~| <=
    exp(-2) |d~(0)| + |d~_dot(0)| / (e w)."""
    chans, _, kappa1 = SODO_GROUPS[group]
    w = 0.5 * kappa1
    d0 = res.dist[0, chans]
    d0_dot = (res.dist[1, chans] - res.dist[0, chans]) / (res.t_s[1] - res.t_s[0])
    return float(np.linalg.norm(np.exp(-2.0) * np.abs(d0) + np.abs(d0_dot) / (np.e * w)))


def _case_switch_times(res):
    cases = np.concatenate([res.diag["spa_case_pos"], res.diag["spa_case_euler"],
                            res.diag["spa_case_flap"]], axis=1)
    return res.t_s[1:][np.any(np.diff(cases, axis=0) != 0, axis=1)]


@pytest.mark.parametrize("group", list(SODO_GROUPS))
def test_each_sodo_estimate_stays_inside_the_5_percent_band_once_it_has_entered(proposed, group):
    # GIVEN the 250 Hz run, whose SPA switches case ~20 times after the start (each switch a
    # slope kink and a brief cyclic spike, where the Euler-stepped observers left the band 23
    # times with peaks of 15-46x it)
    switches = _case_switch_times(proposed)
    assert np.sum(switches > 5.0) >= 15, switches
    err, band, _, _ = _sodo_errors(proposed, group)
    t = proposed.t_s
    first = int(np.argmax(err <= band))
    outside = np.nonzero(err[first:] > band)[0] + first
    # THEN once inside the band the estimate never leaves it again after the observer's own
    # start transient: not at any case switch
    assert len(outside) == 0 or t[outside[-1]] < SODO_START_TRANSIENT_S, t[outside]
    # AND from 1 s on, case switches included, it stays within half the band (measured peaks
    # 0.13 / 0.29 / 0.18 of it, all within 0.3 s after a switch; 0.06-0.08 elsewhere)
    assert np.max(err[t >= 1.0]) <= 0.5 * band
    # AND a leave during the start transient is the continuous observer's undershoot past its
    # zero crossing (d3: enters at 0.04 s, undershoots to 1.97x the band, back at 0.18 s), within
    # the free response's bound (0.99 of it here; 20 % allowed for the forced part: the
    # disturbance's own change and the error term over those 0.2 s)
    if len(outside):
        assert np.max(err[outside]) <= 1.2 * _start_undershoot_bound(proposed, group)
    # AND it has settled as fast as the spec's (0.48, 0.40, 0.20 s; ours 0.47, 0.40, 0.18 s)
    settled_s = t[outside[-1] + 1] if len(outside) else t[first]
    assert settled_s <= 1.1 * SPEC_SODO_SETTLE_S[group], settled_s


@pytest.mark.parametrize("group", list(SODO_GROUPS))
def test_each_sodo_estimate_is_as_accurate_as_the_spec_reference(proposed, group):
    # GIVEN the three SODO estimates after the initial transient (t >= 5 s)
    late = proposed.t_s >= AFTER_TRANSIENT_S
    _, _, err, d = _sodo_errors(proposed, group)
    rms = lambda a: np.sqrt(np.mean(a[late] ** 2, axis=0))  # noqa: E731
    pct = 100.0 * rms(err) / rms(d)
    # THEN every channel's rms error / rms value is within 2x the spec's figure for its
    # observer (spec 0.25 / 0.27 / 0.16 %; ours at worst 0.25 / 0.28 / 0.16 %; the Euler step
    # gave 0.39 / 6.9 / 14.2 %)
    assert np.all(pct <= 2.0 * SPEC_SODO_RMS_PCT[group]), pct


def test_the_sodo_derivative_estimate_is_coarser_but_right(proposed):
    # GIVEN the estimate of d1_dot (spec: 11-13 % rms error, limited by the observer bandwidth
    # and the e-coupling)
    late = proposed.t_s >= AFTER_TRANSIENT_S
    d1_dot = np.gradient(proposed.dist[:, :3], proposed.t_s, axis=0)[late]
    err1_dot = proposed.diag["dhat1_dot_ned_mps3"][late] - d1_dot
    rms = lambda a: np.sqrt(np.mean(a ** 2, axis=0))  # noqa: E731
    assert np.all(rms(err1_dot) < 0.25 * rms(d1_dot))


def test_commands_stay_in_the_spec_range_for_the_thrusts(proposed):
    # spec: T_mr 5.36-8.36 kN (hover 5.9 kN), T_tr 0.19-0.38 kN
    t_mr, t_tr = proposed.u_cmd[:, 0], proposed.u_cmd[:, 1]
    assert 5.0e3 < t_mr.min() < 5.9e3 and 8.0e3 < t_mr.max() < 8.7e3
    assert 150.0 < t_tr.min() and t_tr.max() < 420.0


# ------------------------------------------------------------------ Fig. 14 comparison
def test_without_spa_z_leaves_its_bounds(no_spa, proposed):
    # GIVEN the same gains, SODO and initial state, but x_s = x_d everywhere
    m = no_spa.constraint_margins()["pos_d_m"]
    # THEN Z follows Z_d through the ceiling and the floor (spec: 1.50 m for 12.1 s)
    assert m["min_margin"] == pytest.approx(-1.50, abs=0.15)
    assert m["violated_s"] == pytest.approx(12.1, abs=1.0)
    assert _z_tracking_of_safe_reference(no_spa) < 0.01  # Z_s = Z_d, tracked (spec 0.0008 m)
    assert proposed.constraint_margins()["pos_d_m"]["violated_s"] == 0.0


def test_without_sodo_the_safe_reference_is_tracked_worse(no_sodo, proposed):
    # GIVEN SPA kept but the disturbance estimates unused
    rms_with, rms_without = (_z_tracking_of_safe_reference(r) for r in (proposed, no_sodo))
    # THEN the down-draft pushes Z away from Z_s (spec rms 0.407 m vs 0.057 m)
    assert rms_with < 0.1 and rms_without > 0.3 and rms_without > 4 * rms_with
    # and it eats into the safety margin without breaking it here (spec 0.834 m vs 1.144 m)
    m_with = proposed.constraint_margins()["pos_d_m"]["min_margin"]
    m_without = no_sodo.constraint_margins()["pos_d_m"]["min_margin"]
    assert 0.0 < m_without < m_with - 0.2
    # the SPA itself acts on the reference only: the same switching instants
    assert _first_case(no_sodo, CASE_LOWER, 30.0) == _first_case(proposed, CASE_LOWER, 30.0)


def test_rbp_keeps_z_inside_but_with_a_much_smaller_margin_than_spa(rbp, proposed):
    # GIVEN reactionary boundary protection (clip into [x_l + 0.25 m, x_u - 0.25 m])
    m_rbp = rbp.constraint_margins()["pos_d_m"]
    m_spa = proposed.constraint_margins()["pos_d_m"]
    # THEN Z stays within its bounds, but close to them (spec 0.067 m vs 1.144 m)
    assert m_rbp["violated_s"] == 0.0 and m_rbp["min_margin"] > 0.0
    assert m_rbp["min_margin"] < 0.2 < 1.0 < m_spa["min_margin"]
    # and it reacts only when Z_d reaches the buffer (spec 21.40 s vs SPA 18.24 s)
    assert _first_case(rbp, CASE_LOWER, 30.0) > _first_case(proposed, CASE_LOWER, 30.0) + 2.5


# ------------------------------------------------------------------ contract
def _state(batch=()):
    sc = load_scenario(SCENARIO)
    x = np.broadcast_to(sc.x0, batch + sc.x0.shape)
    return VehicleState(**sc.model.to_vehicle_ned(x)), sc


def test_commands_are_finite_and_shaped_for_finite_inputs_and_bad_inputs_are_refused():
    x, sc = _state()
    ctrl = SafeSodoController()
    with pytest.raises(RuntimeError):
        ctrl.update(0.0, x, sc.trajectory.at(0.0))
    ctrl.reset(0.0, x)
    for k in range(3):
        cmd, diag = ctrl.update(0.004 * k, x, sc.trajectory.at(0.004 * k))
        assert cmd.u.shape == (4,) and np.all(np.isfinite(cmd.u))
        assert cmd.names == ("t_mr_n", "t_tr_n", "cyc_a", "cyc_b") == ctrl.input_names
        assert all(np.all(np.isfinite(v)) for v in diag.values.values())
    for key in ("pos_s_ned_m", "euler_s_rad", "flap_s_rad", "spa_case_pos", "lambda_pos_ned_m",
                "e5_flap_rad", "dhat1_ned_mps2", "dhat2_dot_frd_radps3", "t_mr_d_n",
                "margin_flap_b_rad"):
        assert key in diag.values, key
    bad_pos = x.pos_ned_m.copy()
    bad_pos[1] = np.nan
    with pytest.raises(ValueError):
        ctrl.update(0.02, VehicleState(bad_pos, x.vel_ned_mps, x.euler_rad, x.omega_frd_radps,
                                       x.flap_rad), sc.trajectory.at(0.02))
    ref = sc.trajectory.at(0.02)
    bad_ref = Reference(ref.pos_ned_m, np.full(3, np.inf), ref.acc_ned_mps2,
                        ref.euler_rad, ref.euler_rate_radps, ref.euler_acc_radps2, ref.bounds)
    with pytest.raises(ValueError):
        ctrl.update(0.02, x, bad_ref)
    b = ref.bounds
    bad_bounds = Bounds(b.names, b.lo, b.hi * np.nan, b.lo_rate, b.hi_rate)
    with pytest.raises(ValueError):
        ctrl.update(0.02, x, Reference(ref.pos_ned_m, ref.vel_ned_mps, ref.acc_ned_mps2,
                                       ref.euler_rad, ref.euler_rate_radps,
                                       ref.euler_acc_radps2, bad_bounds))


@pytest.mark.parametrize("gains,change", [
    (SafeSodoGains(), "crossed"),  # x_l >= x_u: the SPA's box does not exist
    (SafeSodoGains.rbp(), "crossed"),
    (SafeSodoGains.rbp(rbp_buffer_pos_m=50.0), "none"),  # 2 delta > x_u - x_l
])
def test_impossible_bounds_are_refused(gains, change):
    # GIVEN a reset controller and a cave reference whose bounds the protection cannot use
    x, sc = _state()
    ref = sc.trajectory.at(20.0)
    b = ref.bounds
    lo, hi = b.lo.copy(), b.hi.copy()
    if change == "crossed":
        k = b.names.index("pos_d_m")
        lo[k], hi[k] = hi[k], lo[k]
    bad = Reference(ref.pos_ned_m, ref.vel_ned_mps, ref.acc_ned_mps2, ref.euler_rad,
                    ref.euler_rate_radps, ref.euler_acc_radps2,
                    Bounds(b.names, lo, hi, b.lo_rate, b.hi_rate))
    ctrl = SafeSodoController(gains)
    ctrl.reset(20.0, x)
    # WHEN updated THEN ValueError, and the controller still works with the good reference
    with pytest.raises(ValueError, match="bounds|buffer"):
        ctrl.update(20.0, x, bad)
    if change == "crossed":
        cmd, _ = ctrl.update(20.0, x, ref)
        assert np.all(np.isfinite(cmd.u))


def test_a_channel_without_a_bound_is_unconstrained():
    # GIVEN a reference whose bounds omit pos_d_m and the flapping, with Z_d far outside the
    # cave's Z box
    x, sc = _state()
    ref = sc.trajectory.at(21.0)
    b = ref.bounds
    keep = [i for i, n in enumerate(b.names) if n not in ("pos_d_m", "flap_a_rad", "flap_b_rad")]
    partial = Bounds(tuple(b.names[i] for i in keep), b.lo[keep], b.hi[keep], b.lo_rate[keep],
                     b.hi_rate[keep])
    pos_d = ref.pos_ned_m + np.array([0.0, 0.0, -30.0])
    ref = Reference(pos_d, ref.vel_ned_mps, ref.acc_ned_mps2, ref.euler_rad,
                    ref.euler_rate_radps, ref.euler_acc_radps2, partial)
    ctrl = SafeSodoController()
    ctrl.reset(21.0, x)
    _, diag = ctrl.update(21.0, x, ref)
    # THEN Z_s = Z_d (case 3) while the bounded channels are still protected
    assert diag.values["pos_s_ned_m"][2] == pos_d[2]
    assert diag.values["spa_case_pos"][2] == CASE_NORMAL
    assert "margin_pos_d_m" not in diag.values and "margin_pos_e_m" in diag.values


def test_a_batch_of_three_equals_three_single_controllers(rng):
    # GIVEN three perturbed initial states, flown 1.5 s as one batch and one by one
    sc = load_scenario(SCENARIO)
    x0 = sc.x0 + 0.05 * rng.standard_normal((3, sc.model.n_state))
    batch = _fly(SafeSodoGains(), duration_s=1.5, x0=x0)
    assert batch.u_cmd.shape == (len(batch.t_s), 3, 4)
    for i in range(3):
        single = _fly(SafeSodoGains(), duration_s=1.5, x0=x0[i])
        # THEN the commands, states and diagnostics agree bit for bit (the controller and the
        # plant run the same compiled function on each member)
        np.testing.assert_array_equal(batch.u_cmd[:, i], single.u_cmd)
        np.testing.assert_array_equal(batch.x[:, i], single.x)
        assert batch.diag.keys() == single.diag.keys()
        for name, value in single.diag.items():
            np.testing.assert_array_equal(batch.diag[name][:, i], value, err_msg=name)


@pytest.mark.parametrize("variant", ["safe_sodo", "safe_sodo_rbp"])
def test_a_batch_in_parallel_threads_equals_the_serial_batch_and_the_singles(variant, rng,
                                                                            monkeypatch):
    # GIVEN three perturbed states near the cave's start, one reference (shared bounds), and
    # the same controller as a serial batch, a parallel batch and three singles
    x_b, sc = _state((3,))
    x_b = VehicleState(**{k: v + 0.05 * rng.standard_normal(v.shape) for k, v in vars(x_b).items()})
    take = lambda i: VehicleState(**{k: v[i] for k, v in vars(x_b).items()})  # noqa: E731
    serial, parallel = (SafeSodoController(VARIANTS[variant]()) for _ in range(2))
    singles = [SafeSodoController(VARIANTS[variant]()) for _ in range(3)]
    for c in (serial, parallel):
        c.reset(18.0, x_b)
    for i, c in enumerate(singles):
        c.reset(18.0, take(i))
    # WHEN all are updated over 20 control periods (filters, observers and the lag evolve)
    for k in range(20):
        t_s = 18.0 + 0.004 * k
        ref = sc.trajectory.at(t_s)
        cmd_s, diag_s = serial.update(t_s, x_b, ref)
        monkeypatch.setattr(cp, "PARALLEL_MIN_MEMBERS", 1)
        cmd_p, diag_p = parallel.update(t_s, x_b, ref)
        monkeypatch.undo()
        # THEN the three agree bit for bit
        np.testing.assert_array_equal(cmd_p.u, cmd_s.u)
        assert diag_p.values.keys() == diag_s.values.keys()
        for name, value in diag_s.values.items():
            np.testing.assert_array_equal(diag_p.values[name], value, err_msg=name)
        for i, c in enumerate(singles):
            cmd_i, diag_i = c.update(t_s, take(i), ref)
            np.testing.assert_array_equal(cmd_s.u[i], cmd_i.u)
            for name, value in diag_i.values.items():
                np.testing.assert_array_equal(diag_s.values[name][i], value, err_msg=name)


def test_the_variants_are_gains_of_one_class():
    assert VARIANTS["safe_sodo_nospa"]().protection == "none"
    assert VARIANTS["safe_sodo_nosodo"]().use_sodo is False
    assert VARIANTS["safe_sodo_rbp"]().protection == "rbp"
    nopred = VARIANTS["safe_sodo_nopred"]()
    assert (nopred.lookahead_pos_s, nopred.lookahead_att_s, nopred.lookahead_flap_s) == (0, 0, 0)
    with pytest.raises(ValueError):
        SafeSodoGains(protection="magic")
    with pytest.raises(ValueError):
        SafeSodoGains(spa_beta=2.0)
