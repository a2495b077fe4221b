"""Both helicopter models: trim, signs of the main derivatives, frames, flapping time constant,
batch agreement between the numpy and the compiled evaluation."""

from dataclasses import fields, replace

import numpy as np
import pytest

from autopilot.control.nominal import FlappingNominalModel, SixDofNominalModel
from sitl_plant.integrate import compile_stepper
from sitl_plant.models import flapping_attitude as fa
from sitl_plant.models import six_dof as sd
from sitl_plant.plant import Plant
from tests.conftest import MODEL_CASES


def _xdot(model, params, x, u, unc=None):
    return model.xdot(0.0, x, u, None, model.kernel_params(params, unc))


@pytest.mark.parametrize("model,params", MODEL_CASES)
def test_hover_trim_is_an_equilibrium(model, params):
    # GIVEN the hover trim of the model, WHEN the derivative is evaluated with no disturbance
    x, u = model.hover_trim(params)
    # THEN every state derivative is below 1e-9
    assert np.max(np.abs(_xdot(model, params, x, u))) < 1e-9


def test_flapping_trim_holds_with_the_uncertainty_of_the_true_plant():
    p = fa.FlappingAttitudeParams()
    x, u = fa.hover_trim(p)
    assert np.max(np.abs(_xdot(fa.MODEL, p, x, u, fa.FlappingUncertainty.cja2018()))) < 1e-9


@pytest.mark.parametrize("params", [sd.SixDofParams.medium600(), sd.SixDofParams.light95()])
def test_six_dof_trim_thrust_carries_the_weight(params):
    x, u = sd.hover_trim(params)
    weight_n = params.mass_kg * params.g_mps2
    a, b = x[sd.State.FLAP_A_RAD], x[sd.State.FLAP_B_RAD]
    t_mr = u[sd.Input.T_MR_N]
    # the rotor thrust equals the weight to within the small tilt of the disc and body
    assert t_mr == pytest.approx(weight_n, rel=2e-3)
    # and its vertical component in NED balances gravity exactly
    phi, theta = x[sd.State.PHI_RAD], x[sd.State.THETA_RAD]
    f_body = np.array([-t_mr * np.sin(a), t_mr * np.sin(b) - u[sd.Input.T_TR_N],
                       -t_mr * np.cos(a) * np.cos(b)])
    r_down = np.array([-np.sin(theta), np.sin(phi) * np.cos(theta),
                       np.cos(phi) * np.cos(theta)])
    assert r_down @ f_body == pytest.approx(-weight_n, rel=1e-12)
    # the spec's figures: T_mr ~ 5.9 kN, T_tr ~ 0.25 kN, b ~ 0.01 rad, phi ~ +0.03 rad (600 kg)
    if params.mass_kg == 600.0:
        assert u[sd.Input.T_TR_N] == pytest.approx(249.5, abs=1.0)
        assert b == pytest.approx(0.0105, abs=5e-4)
        assert phi == pytest.approx(0.032, abs=2e-3)


def _derivative_after(model, params, which: str, delta: float, state_change=None):
    """xdot at hover trim with one input (or state) changed by delta."""
    x, u = model.hover_trim(params)
    u = u.copy()
    x = x.copy()
    if state_change:
        x[model.state_names.index(state_change)] += delta
    else:
        u[model.input_names.index(which)] += delta
    return dict(zip(model.state_names, _xdot(model, params, x, u)))


def test_flapping_model_signs():
    m, p = fa.MODEL, fa.FlappingAttitudeParams()
    # more collective climbs: the down velocity decreases
    assert _derivative_after(m, p, "delta_col_rad", 0.01)["vel_d_mps"] < 0
    # longitudinal cyclic raises a (aft disc tilt), lateral cyclic raises b
    assert _derivative_after(m, p, "delta_lon_rad", 0.01)["flap_a_rad"] > 0
    assert _derivative_after(m, p, "delta_lat_rad", 0.01)["flap_b_rad"] > 0
    # aft tilt pitches the nose up, right tilt rolls right
    assert _derivative_after(m, p, None, 0.01, "flap_a_rad")["q_radps"] > 0
    assert _derivative_after(m, p, None, 0.01, "flap_b_rad")["p_radps"] > 0
    # pedal yaws right; roll and pitch rates move the Euler angles their own way
    assert _derivative_after(m, p, "delta_ped_rad", 0.01)["r_radps"] > 0
    assert _derivative_after(m, p, None, 0.01, "p_radps")["phi_rad"] > 0
    assert _derivative_after(m, p, None, 0.01, "q_radps")["theta_rad"] > 0


def test_six_dof_model_signs():
    m, p = sd.MODEL, sd.SixDofParams()
    assert _derivative_after(m, p, "t_mr_n", 100.0)["vel_d_mps"] < 0
    assert _derivative_after(m, p, "cyc_a", 0.1)["flap_a_rad"] > 0
    assert _derivative_after(m, p, "cyc_b", 0.1)["flap_b_rad"] > 0
    aft = _derivative_after(m, p, None, 0.01, "flap_a_rad")
    assert aft["q_radps"] > 0 and aft["vel_n_mps"] < 0  # nose up, thrust tilted aft
    right = _derivative_after(m, p, None, 0.01, "flap_b_rad")
    assert right["p_radps"] > 0 and right["vel_e_mps"] > 0
    assert _derivative_after(m, p, "t_tr_n", 10.0)["r_radps"] > 0
    # pitching nose-up at hover accelerates backwards (north velocity decreases)
    assert _derivative_after(m, p, None, 0.02, "theta_rad")["vel_n_mps"] < 0


@pytest.mark.parametrize("model,params,cyclic,flap,tau_s,gain", [
    (fa.MODEL, replace(fa.FlappingAttitudeParams(), l_a_ps2=0.0, l_b_ps2=0.0, m_a_ps2=0.0,
                       m_b_ps2=0.0, a_lat=0.0, b_lon=0.0), "delta_lon_rad", "flap_a_rad",
     0.05, 0.80),
    (fa.MODEL, replace(fa.FlappingAttitudeParams(), l_a_ps2=0.0, l_b_ps2=0.0, m_a_ps2=0.0,
                       m_b_ps2=0.0, a_lat=0.0, b_lon=0.0), "delta_lat_rad", "flap_b_rad",
     0.05, 0.85),
    (sd.MODEL, replace(sd.SixDofParams(), k_beta_nm_per_rad=0.0, h_mr_m=0.0), "cyc_a",
     "flap_a_rad", 0.12, 0.30),
    (sd.MODEL, replace(sd.SixDofParams(), k_beta_nm_per_rad=0.0, h_mr_m=0.0), "cyc_b",
     "flap_b_rad", 0.10, 0.28),
])
def test_flapping_follows_cyclic_with_the_spec_time_constant(model, params, cyclic, flap, tau_s,
                                                              gain):
    # GIVEN a rotor decoupled from the body (no flapping moments, no tail thrust), at rest
    x0, u0 = np.zeros(model.n_state), np.zeros(model.n_input)
    lim = model.default_limits(params)
    lim = type(lim)(lo=lim.lo - 10, hi=lim.hi + 10, rate_per_s=lim.rate_per_s * 1e6)
    plant = Plant(model, model.kernel_params(params), x0, u0, lim, plant_dt_us=100)
    i_flap = model.state_names.index(flap)
    flap0 = x0[i_flap]
    # WHEN the cyclic steps by 0.1 and is held for one time constant
    u = u0.copy()
    u[model.input_names.index(cyclic)] += 0.1
    steps = int(round(tau_s / 1e-4))
    plant.step(u, steps * 100)
    # THEN the flapping has covered 1 - 1/e of its way to gain * 0.1 (first-order lag)
    assert plant.x[i_flap] - flap0 == pytest.approx(gain * 0.1 * (1 - np.exp(-1.0)), rel=1e-3)


def test_small_model_altitude_maps_to_ned_down_in_one_place():
    # the paper's z-up altitude of 10 m is NED down = -10 m, and the map is its own inverse
    assert fa.flip_vertical(10.0) == -10.0
    assert fa.flip_vertical(fa.flip_vertical(3.5)) == 3.5
    p = fa.FlappingAttitudeParams()
    x, u = fa.hover_trim(p, down_m=-10.0)
    ned = fa.to_vehicle_ned(x)
    assert ned["pos_ned_m"][2] == -10.0
    # climbing in the paper's frame (v = +1 m/s up) is a negative NED down velocity, and the
    # position derivative follows it
    x[fa.State.VEL_D_MPS] = -1.0
    xd = _xdot(fa.MODEL, p, x, u)
    assert xd[fa.State.POS_D_M] == -1.0
    # the paper's gravity pulls down: with no collective, down velocity grows at g
    u[fa.Input.DELTA_COL_RAD] = 0.0
    x[fa.State.VEL_D_MPS] = 0.0
    assert _xdot(fa.MODEL, p, x, u)[fa.State.VEL_D_MPS] == pytest.approx(p.g_mps2)


@pytest.mark.parametrize("model,params", MODEL_CASES)
def test_numpy_batch_derivative_equals_compiled_single_evaluations(model, params, rng):
    # GIVEN random states, inputs and disturbances around trim
    x0, u0 = model.hover_trim(params)
    n = 50
    x = x0 + 0.1 * rng.standard_normal((n, model.n_state))
    u = u0 + 0.05 * np.abs(u0 + 1) * rng.standard_normal((n, model.n_input))
    d = rng.standard_normal((n, model.n_dist))
    kp = model.kernel_params(params)
    # WHEN evaluated once as a numpy batch and once per member by the compiled kernel's rates
    batch = model.xdot(0.0, x, u, d, kp)
    import numba
    compiled = numba.njit(model.rates)
    singles = np.array([np.array(compiled(0.0, x[i], u[i], d[i], kp)) for i in range(n)])
    # THEN they agree to 1e-12
    np.testing.assert_allclose(batch, singles, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("model,params", MODEL_CASES)
def test_batch_plant_equals_single_plants(model, params, rng):
    # GIVEN N different initial states and commands
    x0, u0 = model.hover_trim(params)
    n = 8
    xs = x0 + 0.05 * rng.standard_normal((n, model.n_state))
    us = u0 * (1 + 0.02 * rng.standard_normal((n, model.n_input)))
    kp = model.kernel_params(params)
    lim = model.default_limits(params)
    batch = Plant(model, kp, xs, u0, lim, plant_dt_us=1000)
    singles = [Plant(model, kp, xs[i], u0, lim, plant_dt_us=1000) for i in range(n)]
    # WHEN stepped together and one by one for 0.5 s
    for _ in range(50):
        batch.step(us, 10_000)
        for i, plant in enumerate(singles):
            plant.step(us[i], 10_000)
    # THEN the batch equals the single runs to 1e-12
    np.testing.assert_allclose(batch.x, np.array([p.x for p in singles]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("model,params", MODEL_CASES)
def test_compiled_step_equals_its_python_source(model, params, rng):
    x0, u0 = model.hover_trim(params)
    x = x0 + 0.05 * rng.standard_normal(model.n_state)
    lim = model.default_limits(params)
    d = rng.standard_normal((11, model.n_dist))
    st = compile_stepper(model.rates)
    kp = model.kernel_params(params)
    args = (0.0, x, u0 * 1.01, u0, lim.lo, lim.hi, lim.rate_per_s, d, kp, 1e-3, 5)
    xc, uc = st.one(*args)
    xp, up = st.py_one(*args)
    np.testing.assert_allclose(xc, xp, rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(uc, up)


@pytest.mark.parametrize("gains_type,params_type", [
    (FlappingNominalModel, fa.FlappingAttitudeParams), (SixDofNominalModel, sd.SixDofParams)])
def test_autopilot_nominal_model_defaults_match_the_plant_defaults(gains_type, params_type):
    # the flight software keeps its own copy of the nominal model; it must start equal
    gains, params = gains_type(), params_type()
    inertia = getattr(gains, "inertia_kgm2", None)
    for f in fields(params):
        if f.name in ("ixx_kgm2", "iyy_kgm2", "izz_kgm2"):
            assert inertia[("ixx_kgm2", "iyy_kgm2", "izz_kgm2").index(f.name)] == getattr(params, f.name)
        else:
            assert getattr(gains, f.name) == getattr(params, f.name), f.name


def test_six_dof_rotation_follows_eulers_equations(rng):
    # GIVEN no rotor force or moment (zero thrusts, flat disc, no rotor drag) and random rates
    p = replace(sd.SixDofParams(), d_q_nm=0.0)
    x = np.zeros(sd.MODEL.n_state)
    omega = rng.standard_normal(3)
    x[[sd.State.P_RADPS, sd.State.Q_RADPS, sd.State.R_RADPS]] = omega
    xd = _xdot(sd.MODEL, p, x, np.zeros(sd.MODEL.n_input))
    pr, qr, rr = omega
    ixx, iyy, izz = p.ixx_kgm2, p.iyy_kgm2, p.izz_kgm2
    # THEN I omega_dot = (I_other - I_third) * product of the other rates, as in every textbook
    expected = [(iyy - izz) * qr * rr / ixx, (izz - ixx) * rr * pr / iyy,
                (ixx - iyy) * pr * qr / izz]
    got = xd[[sd.State.P_RADPS, sd.State.Q_RADPS, sd.State.R_RADPS]]
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    # and the rotational energy is conserved
    assert np.dot(omega * [ixx, iyy, izz], got) == pytest.approx(0.0, abs=1e-9)
