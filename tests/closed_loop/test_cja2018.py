"""Closed-loop tests of the 2018 paper's controller and its baseline on the real plant.

R. Li, M. Chen, Q. Wu, Chin. J. Aeronaut. 31(11), 2018; spec ``paper-cja2018-flapping-ppc.md``
sections 4, 6 and 7. Each scenario runs once (module-scoped fixtures) through
``load_scenario("cja2018_flapping")`` and ``run_closed_loop``. The figures checked are computed
from the plant's own state and the reference (not from the controller's diagnostics), except
where a diagnostic is itself the subject (the BLF margin).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot.control import _compiled
from autopilot.control.backstepping import BacksteppingController, BacksteppingGains
from autopilot.control.base import Reference, VehicleState
from autopilot.control.blocks.prescribed import performance_bound
from autopilot.control.nominal import FlappingNominalModel
from autopilot.control.ppc_nn import PpcNnController, PpcNnGains
from sitl_plant.closed_loop import ExitStatus, RunResult, run_closed_loop
from sitl_plant.disturbances import make_profile
from sitl_plant.models import flapping_attitude as fa
from sitl_plant.models.flapping_attitude import FlappingAttitudeParams
from sitl_plant.plant import Plant
from sitl_plant.scenario import load_scenario

SCENARIO = "cja2018_flapping"
FLAP_BOUND_RAD = 0.3  # Theorem 1: abar + alpha_b = bbar + beta_b = 0.1 + 0.2 rad
CHANNELS = ("z", "phi", "theta", "psi")
SPEC_RMS_LAST_2S = np.array([0.0024, 0.0038, 0.0183, 0.0028])  # spec 7.2, proposed, m / rad
SPEC_Z_SETTLE_S = 2.20  # spec 7.2: z within 0.2 m (2 %) from then on


# -- run helpers ------------------------------------------------------------------------------
def run_case(controller, params=None, disturbance=None) -> RunResult:
    """One run of the scenario with ``controller``, optionally with other true plant parameters
    (the controller keeps its nominal model) or another disturbance profile."""
    sc = load_scenario(SCENARIO)
    plant = Plant(sc.model, sc.model.kernel_params(sc.params if params is None else params,
                                                   sc.uncertainty),
                  sc.x0, sc.u0, sc.limits, sc.plant_dt_us,
                  sc.disturbance if disturbance is None else disturbance)
    return run_closed_loop(plant, controller, sc.trajectory, sc.duration_s, sc.control_period_us,
                           scenario=sc.name, controller_name=type(controller).__name__)


def tracking_errors(res: RunResult) -> np.ndarray:
    """vartheta = x1 - x1d in the paper's frame (z up), from the plant state, (K, 4)."""
    z, z_d = -res.vehicle("pos_d_m"), -res.ref[:, 2]
    euler = np.stack([res.vehicle(c) for c in ("phi_rad", "theta_rad", "psi_rad")], -1)
    return np.concatenate([(z - z_d)[:, None], euler - res.ref[:, 3:6]], -1)


def prescribed_bound(res: RunResult, gains: PpcNnGains = PpcNnGains()) -> np.ndarray:
    """rho(t) of the proposed design at the run's samples, (K, 4)."""
    rho0 = np.array([gains.rho0_z_m, *gains.rho0_att_rad])
    rho_inf = np.array([gains.rho_inf_z_m, *gains.rho_inf_att_rad])
    return performance_bound((res.t_s - res.t_s[0])[:, None], rho0, rho_inf,
                             gains.ppf_decay_per_s).rho


def max_ratio(res: RunResult) -> np.ndarray:
    """max_t |vartheta_i| / rho_i per channel (z, phi, theta, psi)."""
    return np.max(np.abs(tracking_errors(res)) / prescribed_bound(res), axis=0)


def max_flap(res: RunResult) -> np.ndarray:
    """max_t |a|, max_t |b| [rad] of the plant."""
    return np.array([np.max(np.abs(res.vehicle("flap_a_rad"))),
                     np.max(np.abs(res.vehicle("flap_b_rad")))])


def rms_last(res: RunResult, window_s: float = 2.0) -> np.ndarray:
    """RMS tracking error over the last ``window_s`` of the run, per channel."""
    last = res.t_s >= res.t_s[-1] + (res.t_s[1] - res.t_s[0]) - window_s - 1e-9
    return np.sqrt(np.mean(tracking_errors(res)[last] ** 2, axis=0))


def z_settling_s(res: RunResult, band_m: float = 0.2) -> float:
    """First time after which |z - z_d| stays within ``band_m``."""
    outside = np.nonzero(np.abs(tracking_errors(res)[:, 0]) > band_m)[0]
    return float(res.t_s[outside[-1] + 1]) if len(outside) else float(res.t_s[0])


def assert_completed_and_finite(res: RunResult) -> None:
    assert res.exit is ExitStatus.COMPLETED, res.message
    assert len(res.t_s) == 10_000  # 10 s at 1 kHz
    for name, arr in [("x", res.x), ("u_cmd", res.u_cmd), *res.diag.items()]:
        assert np.all(np.isfinite(arr)), f"{name} has non-finite samples"


# -- module-scoped runs (each scenario once) --------------------------------------------------
@pytest.fixture(scope="module")
def proposed() -> RunResult:
    return run_case(PpcNnController())


@pytest.fixture(scope="module")
def baseline() -> RunResult:
    return run_case(BacksteppingController())


_P = FlappingAttitudeParams()
ROBUST_CASES = {  # spec 7.3: the true plant differs from the controller's nominal model
    "Lb_Ma-20_T+20_Zcol-10": dict(params=dataclasses.replace(
        _P, l_b_ps2=0.8 * _P.l_b_ps2, m_a_ps2=0.8 * _P.m_a_ps2, flap_tau_s=1.2 * _P.flap_tau_s,
        z_col_n_per_rad=0.9 * _P.z_col_n_per_rad)),
    "Lb_Ma+20_T-20_Alon_Blat-15": dict(params=dataclasses.replace(
        _P, l_b_ps2=1.2 * _P.l_b_ps2, m_a_ps2=1.2 * _P.m_a_ps2, flap_tau_s=0.8 * _P.flap_tau_s,
        a_lon=0.85 * _P.a_lon, b_lat=0.85 * _P.b_lat)),
    "disturbances_x3": dict(disturbance=make_profile("cja2018", 6, np.random.default_rng(0),
                                                     scale=3.0)),
}


@pytest.fixture(scope="module", params=list(ROBUST_CASES), ids=list(ROBUST_CASES))
def robust(request) -> RunResult:
    return run_case(PpcNnController(), **ROBUST_CASES[request.param])


# -- proposed controller, nominal -------------------------------------------------------------
def test_proposed_run_is_finite_and_bounded(proposed):
    # GIVEN the scenario under the proposed controller WHEN run for 10 s
    # THEN it completes with every sample finite, commands bounded and weights bounded
    assert_completed_and_finite(proposed)
    assert np.max(np.abs(proposed.u_cmd[:, :2])) < 1.0  # spec peaks 0.48, 0.58 rad of cyclic
    assert np.max(proposed.u_cmd[:, 2]) < 0.301  # collective: trim + l_col = 0.3006 rad at most
    assert np.max(np.abs(proposed.u_cmd[:, 3])) < 0.2
    for net in ("vr", "pq", "ab"):
        assert np.max(proposed.diag[f"nn_norm_{net}"]) < 50.0
    assert np.max(np.abs(proposed.x[:, 5:8])) < 5.0  # body rates [rad/s]


def test_proposed_errors_stay_inside_the_prescribed_bounds(proposed):
    # GIVEN the nominal run WHEN each tracking error is compared with rho(t)
    ratio = max_ratio(proposed)
    # THEN every channel stays strictly inside its bound for the whole run (spec z: 0.847)
    assert np.all(ratio < 1.0), dict(zip(CHANNELS, ratio))
    assert 0.5 < ratio[0]  # the altitude bound is really exercised, not met trivially
    assert not np.any(proposed.diag["ppf_clipped"])
    # AND the controller's errors are the paper's (z up: vartheta_z(0) = 0 - 10 m) and agree
    # with the plant's, as does its ratio
    errs = np.stack([proposed.diag[k] for k in ("err_z_m", "err_phi_rad", "err_theta_rad",
                                                 "err_psi_rad")], -1)
    np.testing.assert_allclose(errs, tracking_errors(proposed), rtol=1e-12, atol=1e-12)
    assert errs[0, 0] == pytest.approx(-10.0)
    diag_ratio = np.max(np.stack([proposed.diag[f"ratio_{c}"] for c in CHANNELS], -1), 0)
    np.testing.assert_allclose(diag_ratio, ratio, rtol=1e-9, atol=1e-12)


def test_proposed_flapping_stays_inside_theorem1_bound(proposed):
    # GIVEN the nominal run THEN |a|, |b| < abar + alpha_b = 0.3 rad at every sample
    flap = max_flap(proposed)
    assert np.all(flap < FLAP_BOUND_RAD), flap  # spec: 0.183, 0.174
    margins = proposed.constraint_margins()
    for name in ("flap_a_rad", "flap_b_rad"):
        assert margins[name]["min_margin"] > 0.0 and margins[name]["violated_s"] == 0.0
    # AND the desired flapping respects abar and the flapping error its barrier alpha_b, beta_b
    assert np.max(np.abs(proposed.diag["flap_d_rad"])) < 0.1
    assert np.min(proposed.diag["blf_margin_rad"]) > 0.0
    assert not np.any(proposed.diag["blf_clipped"])


def test_proposed_errors_converge(proposed):
    # GIVEN the nominal run WHEN the last 2 s are examined
    rms = rms_last(proposed)
    # THEN the RMS errors are below twice the spec's figures (z 0.0024 m, phi 0.0038,
    # theta 0.0183, psi 0.0028 rad)
    assert np.all(rms < 2.0 * SPEC_RMS_LAST_2S), dict(zip(CHANNELS, rms))
    # AND the altitude settles into 2 % (0.2 m) of the 10 m step about as fast as the spec's
    assert z_settling_s(proposed) < SPEC_Z_SETTLE_S + 0.3
    # AND the error for t >= 3 s is small in every channel (spec: 0.028 m, 0.019, 0.062, 0.009)
    late = np.max(np.abs(tracking_errors(proposed)[proposed.t_s >= 3.0]), axis=0)
    assert np.all(late < np.array([0.06, 0.04, 0.09, 0.02])), dict(zip(CHANNELS, late))


# -- disturbance observers (35), (36), (45) -----------------------------------------------------
DO_CHANNELS = ("v", "r", "p", "q", "a", "b")  # observer order: [v (up), r], [p, q], [a, b]
DO_GAINS_PS = (10.0, 10.0, 10.0, 10.0, 20.0, 20.0)  # Lambda_Vr, Lambda_pq, Lambda_ab (spec 4.5)


def lumped_term(res: RunResult) -> np.ndarray:
    """What the DOs estimate, delta = d + Delta - W^T S (spec 4.2), per observer channel (K, 6):
    the true plant's rates minus the nominal model's (the controller's nominal copy equals the
    plant defaults, a test above checks it), minus the networks' outputs."""
    sc = load_scenario(SCENARIO)
    x, u, d = res.x.T, res.u_applied.T, res.dist.T
    true = fa.rates(0.0, x, u, d, sc.model.kernel_params(sc.params, sc.uncertainty))
    nominal = fa.rates(0.0, x, u, np.zeros_like(d), sc.model.kernel_params(sc.params, None))
    s = fa.State
    diff = {k: true[k] - nominal[k] for k in (s.VEL_D_MPS, s.R_RADPS, s.P_RADPS, s.Q_RADPS,
                                               s.FLAP_A_RAD, s.FLAP_B_RAD)}
    lumped = np.stack([fa.flip_vertical(diff[s.VEL_D_MPS]), diff[s.R_RADPS], diff[s.P_RADPS],
                       diff[s.Q_RADPS], diff[s.FLAP_A_RAD], diff[s.FLAP_B_RAD]], -1)
    nn = np.concatenate([res.diag[k] for k in ("nn_vr_mps2_radps2", "nn_pq_radps2",
                                               "nn_ab_radps")], -1)
    return lumped - nn


def continuous_observer(delta: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """The continuous-time DO d(d_hat)/dt = Lambda (delta - d_hat), d_hat(0) = 0, driven by the
    sampled delta taken as linear between samples (integrated exactly; the reference the spec's
    RK4 simulation approximates)."""
    out = np.zeros_like(delta)
    dt = np.diff(t_s)
    for i, lam in enumerate(DO_GAINS_PS):
        phi = np.exp(-lam * dt)
        g0 = (1.0 - phi) / lam
        g1 = (dt - g0) / (lam * dt)  # (1/T) int_0^T exp(-lam s) (T - s) ds
        for k in range(len(dt)):
            out[k + 1, i] = phi[k] * out[k, i] + lam * (g0[k] * delta[k, i]
                                                       + g1[k] * (delta[k + 1, i] - delta[k, i]))
    return out


def test_the_disturbance_observers_follow_the_continuous_time_observers(proposed):
    # GIVEN the nominal run at the scenario's 1 kHz, the lumped term each DO estimates and the
    # continuous-time DOs' estimate of it (the spec gives no observer figures: its reference
    # integrates the observers inside RK4 at 2e-4 s, so the continuous observer is the figure)
    delta = lumped_term(proposed)
    d_hat = np.concatenate([proposed.diag[k] for k in ("dhat_vr_mps2_radps2", "dhat_pq_radps2",
                                                       "dhat_ab_radps")], -1)
    ideal = continuous_observer(delta, proposed.t_s)
    band = 0.05 * np.max(np.abs(delta), axis=0)
    # THEN each sampled estimate stays inside 5 % of its lumped term's peak around the
    # continuous one for the whole run (measured at worst 0.44 of it, a, where the cyclic
    # spikes reach the plant's slew limit within a period; explicit Euler: 3.9x, p)
    dev = np.max(np.abs(d_hat - ideal), axis=0)
    assert np.all(dev <= band), dict(zip(DO_CHANNELS, dev / band))
    # AND the sampling adds at most 2 % to the continuous observers' own rms error (which is
    # 12-52 % of the lumped term's rms here: first-order DOs with Lambda = 10, 20 /s lag the fast
    # state-dependent uncertainty, at any step)
    rms = lambda a: np.sqrt(np.mean(a ** 2, axis=0))  # noqa: E731
    sampled, continuous = rms(d_hat - delta), rms(ideal - delta)
    assert np.all(sampled <= 1.02 * continuous), dict(zip(DO_CHANNELS, sampled / continuous))
    assert np.all(continuous > 0.05 * rms(delta))  # the figure is not trivially small


# -- baseline ---------------------------------------------------------------------------------
def test_baseline_violates_the_flapping_bound(baseline):
    # GIVEN the same scenario under plain backstepping WHEN run
    assert_completed_and_finite(baseline)
    # THEN the flapping leaves the 0.3 rad bound (spec: max |a| 0.654, |b| 0.390), for a
    # measurable time
    flap = max_flap(baseline)
    assert flap[0] > FLAP_BOUND_RAD + 0.1 and flap[1] > FLAP_BOUND_RAD, flap
    assert baseline.constraint_margins()["flap_a_rad"]["violated_s"] > 0.05


def test_baseline_tracks_but_with_much_more_flapping_than_proposed(baseline, proposed):
    # GIVEN both nominal runs THEN the baseline also tracks (its errors stay inside the same
    # bounds) but uses well over twice the flapping: the constraint, not tracking, is the issue
    assert np.all(max_ratio(baseline) < 1.0)
    assert np.max(max_flap(baseline)) > 2.0 * np.max(max_flap(proposed))


# -- robustness (spec 7.3) --------------------------------------------------------------------
def test_robust_cases_keep_the_bounds(robust):
    # GIVEN a true plant off the nominal model, or 3x disturbances WHEN run
    assert_completed_and_finite(robust)
    # THEN the prescribed bounds and the flapping bound still hold (spec: ratio <= 0.885,
    # flapping <= 0.197 rad)
    ratio, flap = max_ratio(robust), max_flap(robust)
    assert np.all(ratio < 1.0), dict(zip(CHANNELS, ratio))
    assert np.all(flap < FLAP_BOUND_RAD), flap
    assert np.min(robust.diag["blf_margin_rad"]) > 0.0
    # AND the errors still converge (spec's worst case: 0.0066 m, 0.0057, 0.0230, 0.0041 rad)
    rms = rms_last(robust)
    assert np.all(rms < np.array([0.015, 0.012, 0.045, 0.01])), dict(zip(CHANNELS, rms))


# -- contract ---------------------------------------------------------------------------------
CONTROLLERS = [pytest.param(PpcNnController, id="ppc_nn"),
               pytest.param(BacksteppingController, id="backstepping")]


def _states(rng: np.random.Generator, batch: tuple[int, ...] = ()) -> VehicleState:
    """Random states near hover (NED), batch shape ``batch``."""
    def r(n, s):
        return rng.normal(scale=s, size=batch + (n,))
    pos = r(3, 1.0)
    return VehicleState(pos_ned_m=pos, vel_ned_mps=r(3, 0.5), euler_rad=r(3, 0.1),
                        omega_frd_radps=r(3, 0.3), flap_rad=r(2, 0.03))


def _reference(t_s: float) -> Reference:
    return load_scenario(SCENARIO).trajectory.at(t_s)


def _take(x: VehicleState, i: int) -> VehicleState:
    return VehicleState(**{k: v[i] for k, v in vars(x).items()})


@pytest.mark.parametrize("cls", CONTROLLERS)
def test_commands_are_finite_and_shaped(cls):
    # GIVEN a reset controller WHEN updated with finite inputs at 1 kHz
    rng = np.random.default_rng(1)
    ctrl = cls()
    ctrl.reset(0.0, _states(rng))
    traj = load_scenario(SCENARIO).trajectory
    for k in range(5):
        cmd, diag = ctrl.update(k * 1e-3, _states(rng), traj.at(k * 1e-3))
        # THEN the command is finite, (4,), in the declared input order
        assert cmd.u.shape == (4,) and np.all(np.isfinite(cmd.u))
        assert cmd.names == ctrl.input_names == ("delta_lat_rad", "delta_lon_rad",
                                                  "delta_col_rad", "delta_ped_rad")
        for name in ("err_z_m", "err_phi_rad", "err_theta_rad", "err_psi_rad", "flap_d_rad",
                     "flap_err_rad", "blf_margin_rad"):
            assert np.all(np.isfinite(diag.values[name])), name


@pytest.mark.parametrize("cls", CONTROLLERS)
@pytest.mark.parametrize("where", ["pos_ned_m", "omega_frd_radps", "flap_rad",
                                   "ref.pos_ned_m", "ref.euler_rate_radps"])
def test_non_finite_inputs_are_refused(cls, where):
    # GIVEN a reset controller
    rng = np.random.default_rng(2)
    ctrl = cls()
    x = _states(rng)
    ctrl.reset(0.0, x)
    ref = _reference(0.0)
    # WHEN one state or reference entry is NaN or inf THEN update raises ValueError
    for bad in (np.nan, np.inf):
        if where.startswith("ref."):
            field = where[4:]
            arr = getattr(ref, field).copy()
            arr[0] = bad
            args = (x, dataclasses.replace(ref, **{field: arr}))
        else:
            arr = getattr(x, where).copy()
            arr[-1] = bad
            args = (dataclasses.replace(x, **{where: arr}), ref)
        with pytest.raises(ValueError):
            ctrl.update(1e-3, *args)
    # AND a non-finite state is refused at reset too
    if not where.startswith("ref."):
        with pytest.raises(ValueError):
            cls().reset(0.0, args[0])


@pytest.mark.parametrize("threads", ["serial", "parallel"])
@pytest.mark.parametrize("cls", CONTROLLERS)
def test_batch_equals_single_controllers(cls, threads, monkeypatch):
    # GIVEN one controller on a batch of 3 different states (run serially, or in parallel
    # threads as a large batch is) and 3 controllers on one each
    if threads == "parallel":
        monkeypatch.setattr(_compiled, "PARALLEL_MIN_MEMBERS", 1)
    rng = np.random.default_rng(3)
    batch = cls()
    singles = [cls() for _ in range(3)]
    x0 = _states(rng, (3,))
    batch.reset(0.0, x0)
    for i, c in enumerate(singles):
        c.reset(0.0, _take(x0, i))
    traj = load_scenario(SCENARIO).trajectory
    # WHEN all are updated over 30 steps (so filters, NN weights and observers evolve)
    for k in range(30):
        t_s = k * 1e-3
        x = _states(rng, (3,))
        ref = traj.at(t_s)
        cmd_b, diag_b = batch.update(t_s, x, ref)
        assert cmd_b.u.shape == (3, 4)
        for i, c in enumerate(singles):
            cmd_i, diag_i = c.update(t_s, _take(x, i), ref)
            # THEN the batch member's command and diagnostics equal the single controller's,
            # bit for bit (the same compiled function runs each member)
            np.testing.assert_array_equal(cmd_b.u[i], cmd_i.u)
            assert diag_b.values.keys() == diag_i.values.keys()
            for name, value in diag_i.values.items():
                np.testing.assert_array_equal(diag_b.values[name][i], value, err_msg=name)


@pytest.mark.parametrize("gains_cls", [PpcNnGains, BacksteppingGains])
def test_nominal_model_defaults_equal_the_plant_defaults(gains_cls):
    # GIVEN the controller's nominal copy of the model THEN it equals the plant's defaults
    plant = FlappingAttitudeParams()
    gains = gains_cls()
    for f in dataclasses.fields(FlappingNominalModel):
        assert getattr(gains, f.name) == getattr(plant, f.name), f.name


@pytest.mark.parametrize("cls", CONTROLLERS)
def test_update_before_reset_is_refused(cls):
    # GIVEN a fresh controller WHEN updated before reset THEN it raises RuntimeError
    with pytest.raises(RuntimeError):
        cls().update(0.0, _states(np.random.default_rng(4)), _reference(0.0))


@pytest.mark.parametrize("gains", [PpcNnGains(k_a_ps=(2.0, -3.0, 3.0, 2.0)),
                                   PpcNnGains(alpha_b_rad=0.0),
                                   PpcNnGains(cmd_filter_tau_s=float("nan")),
                                   BacksteppingGains(k_ab_ps=(20.0, 0.0))])
def test_invalid_gains_are_refused(gains):
    # GIVEN a gain that is not finite and positive WHEN the controller is built THEN ValueError
    cls = PpcNnController if isinstance(gains, PpcNnGains) else BacksteppingController
    with pytest.raises(ValueError):
        cls(gains)
