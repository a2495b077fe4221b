"""Unit tests of the first-order DO (cja2018 §4.2) and the SODO with error term (ma2023 §7),
and of their discretisation (``blocks.discretise``: exact in the gains, the lumped disturbance
held at its step mean)."""

import functools

import numpy as np
import pytest
import scipy.linalg

from autopilot.control.blocks.observer import (
    DisturbanceObserver,
    SecondOrderDisturbanceObserver,
    do_estimate,
    do_rate,
    sodo_estimates,
    sodo_rates,
)

DT_S = 1e-3


def _run(observer, d_amp, d_omega, d_bias, t_end_s, error=None):
    """Close a known plant dx/dt = u + d(t), d = bias + amp sin(omega t), around an observer.

    The plant is integrated exactly over each step (u held, d integrated analytically); the
    observer sees f_nom = u at both ends of the step. Returns times and the estimates taken at
    each sample.
    """
    n = np.size(d_amp)
    x, t = np.full(n, 0.3), 0.0
    observer.reset(x)
    ts, est = [], []
    for _ in range(int(round(t_end_s / DT_S))):
        estimate = observer.estimate(x)
        ts.append(t)
        est.append(estimate)
        u = -2.0 * x + np.cos(0.7 * t)                                   # any known input
        d_int = d_bias * DT_S + d_amp / d_omega * (np.cos(d_omega * t)
                                                   - np.cos(d_omega * (t + DT_S)))
        x_next = x + DT_S * u + d_int
        if error is None:
            observer.step(DT_S, x, u, x_next, u)
        else:
            observer.step(DT_S, x, u, x_next, u, error)
        x, t = x_next, t + DT_S
    return np.array(ts), est


def _zoh(a, dt_s):
    """(Phi, Gamma0) of dy/dt = A y + g by scipy's expm of the augmented matrix (independent of
    ``blocks.discretise``)."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    return _zoh_cached(a.tobytes(), a.shape[0], float(dt_s))


@functools.lru_cache(maxsize=64)
def _zoh_cached(a_bytes, n, dt_s):
    a = np.frombuffer(a_bytes).reshape(n, n)
    n = a.shape[0]
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n], big[:n, n:] = a * dt_s, np.eye(n) * dt_s
    e = scipy.linalg.expm(big)
    return e[:n, :n], e[:n, n:]


def _sodo_matrix(k1, k2):
    return np.array([[-k1, 1.0], [-k2, 0.0]])


def _sampled_error_amplitudes(a, b, omega):
    """Steady-state amplitudes of (estimate - truth) at the samples, per unit sinusoid amplitude.

    Independent frequency-domain model of the sampled observer on the exactly integrated plant
    (f_nom = u held, so the step mean of dx/dt - f_nom is the step average D_k of d): the
    estimate vector X obeys X_{k+1} = a X_k + b D_k with a = Phi, b = Gamma0 B; the truths at
    t_k are d and d_dot (phasors 1 and j omega).
    """
    z = np.exp(1j * omega * DT_S)
    step_average = (z - 1) / (1j * omega * DT_S)
    x = np.linalg.solve(z * np.eye(len(b)) - a, np.asarray(b, dtype=complex) * step_average)
    return np.abs(x - np.array([1.0, 1j * omega])[: len(b)])


def test_first_order_do_starts_at_zero_and_converges_on_a_constant():
    # GIVEN a plant with a constant disturbance 0.4 and a DO with Lambda = 20
    obs = DisturbanceObserver(20.0)
    # WHEN run for 2 s
    t, est = _run(obs, np.array([0.0]), 1.0, 0.4, 2.0)
    d_hat = np.array(est)[:, 0]
    # THEN the estimate starts at exactly 0 and ends at the disturbance
    assert d_hat[0] == 0.0
    assert abs(d_hat[-1] - 0.4) < 1e-9


@pytest.mark.parametrize("gain, omega", [(20.0, 2.0), (10.0, 1.0), (50.0, 5.0)])
def test_first_order_do_tracks_a_sinusoid_with_the_predicted_lag_error(gain, omega):
    # GIVEN d = 0.3 + 0.5 sin(omega t) and a DO with gain Lambda
    obs = DisturbanceObserver(gain)
    settle_s = 10.0 / gain                                   # 10 time constants
    t, est = _run(obs, np.array([0.5]), omega, 0.3, settle_s + 2 * np.pi / omega + 0.1)
    d_hat = np.array(est)[:, 0]
    d = 0.3 + 0.5 * np.sin(omega * t)
    # WHEN the transient is over (one full period is left)
    after = t > settle_s
    err = np.abs(d_hat - d)[after].max()
    # THEN the error amplitude is that of the sampled observer, close to the continuous
    # d~ = s / (s + Lambda) d, and small
    phi, gamma0 = _zoh([[-gain]], DT_S)
    sampled = 0.5 * _sampled_error_amplitudes(phi, gamma0 @ [gain], omega)[0]
    assert err == pytest.approx(sampled, rel=0.01)
    assert err == pytest.approx(0.5 * omega / np.hypot(omega, gain), rel=0.05)
    assert err < 0.1


def test_sodo_starts_at_zero_and_converges_on_a_constant():
    # GIVEN a constant disturbance and a SODO with a double pole at -20
    obs = SecondOrderDisturbanceObserver(40.0, 400.0)
    t, est = _run(obs, np.array([0.0]), 1.0, -0.7, 3.0)
    d_hat = np.array([e[0][0] for e in est])
    d_dot_hat = np.array([e[1][0] for e in est])
    # THEN both estimates start at 0, d_hat -> d and d_dot_hat -> 0
    assert d_hat[0] == 0.0 and d_dot_hat[0] == 0.0
    assert abs(d_hat[-1] + 0.7) < 1e-9 and abs(d_dot_hat[-1]) < 1e-8


def test_sodo_estimates_a_sinusoid_and_its_derivative():
    # GIVEN d = 0.3 + 0.5 sin(2 t) and a SODO with a double pole at -50
    k1, k2, omega, amp = 100.0, 2500.0, 2.0, 0.5
    obs = SecondOrderDisturbanceObserver(k1, k2)
    t, est = _run(obs, np.array([amp]), omega, 0.3, 5.0)
    d_hat = np.array([e[0][0] for e in est])
    d_dot_hat = np.array([e[1][0] for e in est])
    # WHEN the transient is over
    after = t > 1.0
    err_d = np.abs(d_hat - (0.3 + amp * np.sin(omega * t)))[after].max()
    err_dd = np.abs(d_dot_hat - amp * omega * np.cos(omega * t))[after].max()
    # THEN both errors have the amplitudes of the sampled observer, near the continuous ones
    # (d~ = s^2 / P d, d~_dot = (s^2 + kappa1 s) / P s d, P = s^2 + kappa1 s + kappa2), and small
    phi, gamma0 = _zoh(_sodo_matrix(k1, k2), DT_S)
    sampled = amp * _sampled_error_amplitudes(phi, gamma0 @ [k1, k2], omega)
    assert err_d == pytest.approx(sampled[0], rel=0.01)
    assert err_dd == pytest.approx(sampled[1], rel=0.01)
    poly = abs(complex(k2 - omega**2, k1 * omega))
    assert err_d == pytest.approx(amp * omega**2 / poly, rel=0.25)
    err_dd_continuous = amp * omega * abs(complex(-omega**2, k1 * omega)) / poly
    assert err_dd == pytest.approx(err_dd_continuous, rel=0.05)
    assert err_d < 0.01 * amp and err_dd < 0.1 * amp * omega


def test_sodo_error_term_biases_the_rate_estimate_by_minus_e():
    # GIVEN a constant disturbance and a constant tracking error e fed into the SODO
    obs = SecondOrderDisturbanceObserver(40.0, 400.0)
    e = np.array([0.2])
    t, est = _run(obs, np.array([0.0]), 1.0, 0.5, 3.0, error=e)
    d_hat, d_dot_hat = est[-1]
    # THEN in steady state d_hat = d and d_dot_hat = d_dot - e = -e (Remark 6 cross term)
    assert abs(d_hat[0] - 0.5) < 1e-8
    assert abs(d_dot_hat[0] + 0.2) < 1e-8


def test_estimate_error_dynamics_match_the_design():
    # GIVEN random states, inputs, disturbances and errors in a (7, 3) batch
    rng = np.random.default_rng(11)
    xi, z1, z2, x, f_nom, d, e = rng.normal(size=(7, 7, 3))
    lam, k1, k2 = np.array([10.0, 20.0, 5.0]), 12.0, 36.0
    x_dot = f_nom + d
    # WHEN the time derivative of each estimate is formed from the observer rates
    dd_do = do_rate(xi, x, f_nom, lam) + lam * x_dot
    r1, r2 = sodo_rates(z1, z2, x, f_nom, e, k1, k2)
    d_hat, d_dot_hat = sodo_estimates(z1, z2, x, k1, k2)
    # THEN d(d_hat)/dt = Lambda (d - d_hat) for the DO, and for the SODO
    # d(d_hat)/dt = kappa1 (d - d_hat) + d_dot_hat + e,  d(d_dot_hat)/dt = kappa2 (d - d_hat)
    np.testing.assert_allclose(dd_do, lam * (d - do_estimate(xi, x, lam)), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r1 + k1 * x_dot, k1 * (d - d_hat) + d_dot_hat + e,
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r2 + k2 * x_dot, k2 * (d - d_hat), rtol=1e-12, atol=1e-12)


# -- discretisation: a stiff loop whose nominal dynamics change fast within a period ----------
STIFF_A_PS, D_BIAS, D_AMP, D_OMEGA = 50.0, 0.3, 0.5, 2.0


def _forced_step(a, y0, t_s, dt_s, b):
    """Exact y(t + dt) of dy/dt = A y + b d(s), d = D_BIAS + D_AMP sin(D_OMEGA s) (complex
    phasor form with scipy's expm; independent of the code under test)."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    phi, gamma0 = _zoh(a, dt_s)
    forced = _forced_response(a.tobytes(), len(a), dt_s) @ b
    return phi @ y0 + gamma0 @ b * D_BIAS + D_AMP * np.imag(np.exp(1j * D_OMEGA * t_s) * forced)


@functools.lru_cache(maxsize=64)
def _forced_response(a_bytes, n, dt_s):
    """int_0^T exp(A (T - s)) exp(j w s) ds = (j w I - A)^-1 (exp(j w T) I - exp(A T))."""
    a = np.frombuffer(a_bytes).reshape(n, n)
    w = 1j * D_OMEGA
    return np.linalg.solve(w * np.eye(n) - a, np.exp(w * dt_s) * np.eye(n) - _zoh(a, dt_s)[0])


def _deviation_from_continuous(make, a_obs, b_obs, dt_s, t_end_s=1.5):
    """Max |d_hat - d_hat_continuous| over t >= 0.5 s on the loop dx/dt = -50 x + u + d(t),
    u a +-3 square wave (period 0.2 s) held per step, f_nom = -50 x + u seen at both ends of
    each step. The plant and the continuous-time observer (dy/dt = A y + B d: dx/dt - f_nom is
    exactly d) are integrated exactly."""
    obs = make()
    x, y, t = np.array([0.3]), np.zeros(len(b_obs)), 0.0
    obs.reset(x)
    worst = 0.0
    for _ in range(int(round(t_end_s / dt_s))):
        est = obs.estimate(x)
        d_hat = (est[0] if isinstance(est, tuple) else est)[0]
        if t >= 0.5:
            worst = max(worst, abs(d_hat - y[0]))
        u = 3.0 * (-1.0) ** np.floor(t / 0.1)
        x1 = _forced_step([[-STIFF_A_PS]], x, t, dt_s, np.array([1.0])) + \
            u * _zoh([[-STIFF_A_PS]], dt_s)[1][0]
        y = _forced_step(a_obs, y, t, dt_s, b_obs)
        obs.step(dt_s, x, -STIFF_A_PS * x + u, x1, -STIFF_A_PS * x1 + u)
        x, t = x1, t + dt_s
    return worst


@pytest.mark.parametrize("make, a_obs, b_obs", [
    (lambda: DisturbanceObserver(20.0), [[-20.0]], np.array([20.0])),
    (lambda: SecondOrderDisturbanceObserver(40.0, 400.0), _sodo_matrix(40.0, 400.0),
     np.array([40.0, 400.0])),
], ids=["do", "sodo"])
def test_the_sampled_observer_follows_the_continuous_one_to_second_order(make, a_obs, b_obs):
    # GIVEN a loop whose nominal dynamics move fast within a control period (pole -50, input
    # steps) and an observer sampled at 250, 500 and 1000 Hz
    devs = [_deviation_from_continuous(make, a_obs, b_obs, dt) for dt in (4e-3, 2e-3, 1e-3)]
    # THEN at 250 Hz its estimate stays within 2 % of the disturbance amplitude of the
    # continuous-time observer's (measured 0.7 % DO, 1.4 % SODO; explicit Euler with the start
    # values: 23 % and 46 %), and the deviation falls 4x per halving of the step (Euler: 2x)
    assert devs[0] < 0.02 * D_AMP, devs
    assert devs[0] / devs[1] > 3.5 and devs[1] / devs[2] > 3.5, devs


def test_a_constant_disturbance_is_estimated_exactly_at_any_gain_times_step():
    # GIVEN gains far beyond explicit Euler's stability limit for the step (Lambda dt = 5,
    # kappa1 dt = 8), a constant disturbance 0.4 and a constant error term 0.1
    for obs, error in ((DisturbanceObserver(50.0), ()),
                       (SecondOrderDisturbanceObserver(80.0, 1600.0), (0.1,))):
        x = np.array([0.2])
        obs.reset(x)
        # WHEN stepped 20 times at dt = 0.1 s on dx/dt = u + d with u held
        for k in range(20):
            u = np.cos(0.3 * k)
            x1 = x + 0.1 * (u + 0.4)
            obs.step(0.1, x, u, x1, u, *error)
            x = x1
        # THEN the estimates equal d (and d_dot_hat = -e) to rounding: no overshoot, no blow-up
        est = obs.estimate(x)
        if error:
            np.testing.assert_allclose(est[0], 0.4, rtol=1e-12)
            np.testing.assert_allclose(est[1], -0.1, rtol=1e-10)
        else:
            np.testing.assert_allclose(est, 0.4, rtol=1e-12)


@pytest.mark.parametrize("make", [
    lambda: DisturbanceObserver(np.array([10.0, 20.0])),
    lambda: SecondOrderDisturbanceObserver(np.array([12.0, 40.0]), np.array([36.0, 400.0])),
])
def test_batch_equals_individual_observers(make):
    # GIVEN one observer over a (4, 2) batch and four single observers, same per-channel gains
    rng = np.random.default_rng(12)
    x0 = rng.normal(size=(4, 2))
    batch, singles = make(), [make() for _ in range(4)]
    batch.reset(x0)
    for i, obs in enumerate(singles):
        obs.reset(x0[i])
    # WHEN all are stepped with the same random signals
    x = x0
    for _ in range(30):
        f_nom0, x1, f_nom1, e = rng.normal(size=(4, 4, 2))
        args = (x, f_nom0, x1, f_nom1)
        args += (e,) if isinstance(batch, SecondOrderDisturbanceObserver) else ()
        x = x1
        batch.step(DT_S, *args)
        for i, obs in enumerate(singles):
            obs.step(DT_S, *(a[i] for a in args))
    # THEN the estimates agree member by member
    x = rng.normal(size=(4, 2))
    got = batch.estimate(x)
    for i, obs in enumerate(singles):
        np.testing.assert_allclose(np.asarray(got)[..., i, :], np.asarray(obs.estimate(x[i])),
                                   rtol=1e-13, atol=1e-14)


OBSERVERS = [lambda: DisturbanceObserver(10.0), lambda: SecondOrderDisturbanceObserver(12.0, 36.0)]


@pytest.mark.parametrize("make", OBSERVERS)
@pytest.mark.parametrize("dt_s, x, f_nom", [
    (DT_S, [np.nan, 0.0], [0.0, 0.0]),
    (DT_S, [0.0, 0.0], [0.0, np.inf]),
    (0.0, [0.0, 0.0], [0.0, 0.0]),
    (-DT_S, [0.0, 0.0], [0.0, 0.0]),
    (np.inf, [0.0, 0.0], [0.0, 0.0]),
    (DT_S, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),                   # not the shape given at reset
    (DT_S, [0.0, 0.0], [[0.0, 0.0], [0.0, 0.0]]),              # would turn the state into a batch
])
@pytest.mark.parametrize("end", ["start", "end"])
def test_step_refuses_bad_inputs_and_keeps_its_state(make, dt_s, x, f_nom, end):
    # GIVEN a reset observer WHEN stepped with a bad sample at either end of the step
    obs = make()
    good = np.array([0.1, -0.2])
    obs.reset(good)
    before = np.asarray(obs.estimate(good))
    bad = (np.array(x), np.array(f_nom))
    samples = bad + (good, np.zeros(2)) if end == "start" else (good, np.zeros(2)) + bad
    # THEN ValueError, and the state is unchanged
    with pytest.raises(ValueError):
        obs.step(dt_s, *samples)
    np.testing.assert_array_equal(np.asarray(obs.estimate(good)), before)


def test_sodo_refuses_a_non_finite_error():
    obs = SecondOrderDisturbanceObserver(12.0, 36.0)
    obs.reset(np.zeros(2))
    with pytest.raises(ValueError):
        obs.step(DT_S, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.array([np.nan, 0.0]))


@pytest.mark.parametrize("make", OBSERVERS)
def test_use_before_reset_is_an_error(make):
    with pytest.raises(RuntimeError):
        make().step(DT_S, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))


@pytest.mark.parametrize("make", [lambda: DisturbanceObserver(0.0),
                                  lambda: DisturbanceObserver(np.nan),
                                  lambda: SecondOrderDisturbanceObserver(-1.0, 36.0),
                                  lambda: SecondOrderDisturbanceObserver(12.0, 0.0)])
def test_non_positive_gains_are_refused(make):
    with pytest.raises(ValueError):
        make()
