"""``ppc_nn`` on the 6-DOF helicopter (``autopilot/control/ppc_nn_6dof.py``: the 2018 paper's
prescribed performance, RBF networks, DOs and BLF flapping loop under a 2023-style position
loop) in the 2023 cave, in-process against the real 6-DOF plant: the flapping and every other
bound kept, the attitude errors inside their prescribed bounds over the whole run, the
funnel's restarts, and the compiled-controller contract (batch member == single, parallel ==
serial; the compiled loop == the Python loop is ``test_compiled_loop.py``'s case)."""

import dataclasses

import numpy as np
import pytest

from autopilot.control import _compiled as cp
from autopilot.control.base import VehicleState
from autopilot.control.ppc_nn_6dof import PpcNn6DofController, PpcNn6DofGains
from sitl_plant.closed_loop import ExitStatus, run_closed_loop
from sitl_plant.scenario import load_scenario

SCENARIO = "ma2023_cave"
CONSTRAINED = ("pos_e_m", "pos_d_m", "phi_rad", "theta_rad", "psi_rad", "flap_a_rad",
               "flap_b_rad")


def _fly(duration_s=None, x0=None, gains=None):
    sc = load_scenario(SCENARIO)
    res = run_closed_loop(sc.make_plant(x0), PpcNn6DofController(gains), sc.trajectory,
                          sc.duration_s if duration_s is None else duration_s,
                          sc.control_period_us, scenario=sc.name, controller_name="ppc_nn")
    assert res.exit is ExitStatus.COMPLETED, res.message
    return res


@pytest.fixture(scope="module")
def cave():
    return _fly()


def test_the_flapping_and_every_constrained_state_stay_inside_their_bounds(cave):
    margins = cave.constraint_margins()
    print({ch: round(margins[ch]["min_margin"], 4) for ch in CONSTRAINED})
    for ch in CONSTRAINED:
        assert margins[ch]["violated_s"] == 0.0 and margins[ch]["min_margin"] > 0.0, ch
    # the flapping: a margin of at least 1 - fraction_cmd - fraction_blf of the half-width
    assert margins["flap_a_rad"]["min_margin"] > 0.05
    assert margins["flap_b_rad"]["min_margin"] > 0.05
    # the BLF's own bound held, without the guard acting
    assert np.all(cave.diag["blf_margin_rad"] > 0.0) and not cave.diag["blf_clipped"].any()


def test_the_attitude_errors_stay_inside_their_prescribed_bounds_over_the_whole_run(cave):
    d = cave.diag
    ratio = np.stack([d["ratio_phi"], d["ratio_theta"], d["ratio_psi"]], -1)
    print("max |error| / rho (phi, theta, psi):", ratio.max(0))
    assert ratio.max() < 0.8
    assert not d["ppf_clipped"].any()
    # one funnel from t = 0: the smooth reference never jumps, the guard never acts
    assert d["ppf_jump_restarts"][-1] == 0 and d["ppf_guard_restarts"][-1] == 0
    # and the bound is the prescribed one: rho0 -> rho_inf at the prescribed rate
    g = PpcNn6DofGains()
    rho = (g.rho0_rad[1] - g.rho_inf_rad[1]) * np.exp(-g.ppf_decay_per_s * cave.t_s) \
        + g.rho_inf_rad[1]
    np.testing.assert_allclose(d["rho_theta_rad"], rho, rtol=1e-12)
    late = cave.t_s > 10.0
    assert np.all(np.abs(d["err_theta_rad"][late]) < g.rho_inf_rad[1])


def test_the_safe_position_reference_is_tracked(cave):
    late = cave.t_s >= 5.0
    z_err = cave.vehicle("pos_d_m") - cave.diag["pos_s_ned_m"][:, 2]
    rms = float(np.sqrt(np.mean(z_err[late] ** 2)))
    assert rms < 0.15, rms


def _state(x: VehicleState, **change) -> VehicleState:
    return dataclasses.replace(x, **change)


def test_a_reference_jump_restarts_the_funnel_from_the_current_error():
    # GIVEN the controller in the cave's first second
    sc = load_scenario(SCENARIO)
    plant = sc.make_plant()
    ctrl = PpcNn6DofController()
    ctrl.reset(0.0, plant.vehicle_state())
    for _ in range(250):
        cmd, diag = ctrl.update(plant.t_s, plant.vehicle_state(), sc.trajectory.at(plant.t_s))
        plant.step(cmd.u, sc.control_period_us)
    rho_before = diag.values["rho_phi_rad"]
    assert diag.values["ppf_jump_restarts"] == 0 and rho_before < 0.25
    # WHEN the reference position jumps by 3 m (a new setpoint, a mode change)
    ref = sc.trajectory.at(plant.t_s)
    jumped = dataclasses.replace(ref, pos_ned_m=ref.pos_ned_m + np.array([3.0, 0.0, 0.0]))
    _, diag = ctrl.update(plant.t_s, plant.vehicle_state(), jumped)
    # THEN the funnel restarted: counted, its bound back at rho0 (the error is small here)
    assert diag.values["ppf_jump_restarts"] == 1 and diag.values["ppf_guard_restarts"] == 0
    assert diag.values["rho_phi_rad"] == PpcNn6DofGains().rho0_rad[0]


def test_an_error_at_the_guard_restarts_the_funnel_from_that_error():
    sc = load_scenario(SCENARIO)
    plant = sc.make_plant()
    ctrl = PpcNn6DofController()
    x = plant.vehicle_state()
    ctrl.reset(0.0, x)
    for k in range(1000):  # 4 s: the roll bound is down to about 0.055 rad
        t = 0.004 * k
        cmd, diag = ctrl.update(t, plant.vehicle_state(), sc.trajectory.at(t))
        plant.step(cmd.u, sc.control_period_us)
    x = plant.vehicle_state()
    err = diag.values["err_phi_rad"]
    # WHEN the measured roll is suddenly 0.2 rad off (beyond the bound)
    bad = _state(x, euler_rad=x.euler_rad + np.array([0.2, 0.0, 0.0]))
    _, diag = ctrl.update(4.0, bad, sc.trajectory.at(4.0))
    # THEN the guard restarted the funnel around the new error, which is inside again
    assert diag.values["ppf_guard_restarts"] == 1 and diag.values["ppf_jump_restarts"] == 0
    e = diag.values["err_phi_rad"]
    assert abs(e - err) > 0.15
    assert diag.values["rho_phi_rad"] == pytest.approx(abs(e) / PpcNn6DofGains().restart_ratio)
    assert diag.values["ratio_phi"] == pytest.approx(PpcNn6DofGains().restart_ratio)
    assert not diag.values["ppf_clipped"]


def test_a_batch_of_three_equals_three_single_controllers(rng):
    sc = load_scenario(SCENARIO)
    x0 = sc.x0 + 0.05 * rng.standard_normal((3, sc.model.n_state))
    batch = _fly(1.5, x0)
    for i in range(3):
        single = _fly(1.5, x0[i])
        np.testing.assert_array_equal(batch.u_cmd[:, i], single.u_cmd)
        np.testing.assert_array_equal(batch.x[:, i], single.x)
        assert batch.diag.keys() == single.diag.keys()
        for name, value in single.diag.items():
            np.testing.assert_array_equal(batch.diag[name][:, i], value, err_msg=name)


def test_a_batch_in_parallel_threads_equals_the_serial_batch(rng, monkeypatch):
    sc = load_scenario(SCENARIO)
    plant = sc.make_plant(sc.x0 + 0.05 * rng.standard_normal((3, sc.model.n_state)))
    serial, parallel = PpcNn6DofController(), PpcNn6DofController()
    x = plant.vehicle_state()
    serial.reset(0.0, x)
    parallel.reset(0.0, x)
    for k in range(20):
        t = 0.004 * k
        cmd_s, diag_s = serial.update(t, x, sc.trajectory.at(t))
        monkeypatch.setattr(cp, "PARALLEL_MIN_MEMBERS", 1)
        cmd_p, diag_p = parallel.update(t, x, sc.trajectory.at(t))
        monkeypatch.undo()
        np.testing.assert_array_equal(cmd_p.u, cmd_s.u)
        for name, value in diag_s.values.items():
            np.testing.assert_array_equal(diag_p.values[name], value, err_msg=name)
        plant.step(cmd_s.u, sc.control_period_us)
        x = plant.vehicle_state()


@pytest.mark.parametrize("change", [dict(rho0_rad=(0.01, 0.3, 0.3)),
                                    dict(flap_cmd_fraction=0.6, flap_blf_fraction=0.45),
                                    dict(guard_ratio=0.4), dict(k_a_ps=(3.0, -1.0, 3.0))])
def test_invalid_gains_are_refused(change):
    with pytest.raises(ValueError):
        PpcNn6DofGains(**change)
