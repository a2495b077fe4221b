"""The RK4 kernel: 4th-order convergence with time-varying disturbance samples, and the
actuator limits it applies."""

import numpy as np
import pytest

from sitl_plant.integrate import compile_stepper, substep_times_s


def forced_oscillator(t_s, x, u, d, p):
    """x'' = -x + d(t), with d(t) = cos 2t supplied as samples: exercises the midpoint samples."""
    return (x[1] + 0.0 * u[0], -x[0] + d[0])


def _solve(h_s: float, t_end_s: float = 3.0) -> float:
    st = compile_stepper(forced_oscillator)
    n_sub = int(round(t_end_s / h_s))
    d = np.cos(2.0 * substep_times_s(0.0, h_s, n_sub))[:, None]
    big = np.array([1e9])
    x, _ = st.one(0.0, np.zeros(2), np.zeros(1), np.zeros(1), -big, big, big, d, (), h_s, n_sub)
    return x[0]


def test_rk4_converges_at_fourth_order():
    # exact solution from rest: x(t) = (cos t - cos 2t) / 3
    exact = (np.cos(3.0) - np.cos(6.0)) / 3.0
    errors = [abs(_solve(h) - exact) for h in (0.1, 0.05, 0.025, 0.0125)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.9) and np.all(orders < 4.1), orders
    assert errors[-1] < 1e-8


def test_slew_and_magnitude_limits_shape_the_applied_input():
    st = compile_stepper(forced_oscillator)
    h_s, n_sub = 0.01, 20
    d = np.zeros((2 * n_sub + 1, 1))
    lo, hi, rate = np.array([-1.0]), np.array([0.5]), np.array([2.0])
    # a command of 5 moves at 2 per second and stops at the upper limit 0.5
    _, u = st.one(0.0, np.zeros(2), np.array([5.0]), np.zeros(1), lo, hi, rate, d, (), h_s, 10)
    assert u[0] == pytest.approx(0.2)
    _, u = st.one(0.0, np.zeros(2), np.array([5.0]), np.zeros(1), lo, hi, rate, d, (), h_s, n_sub)
    assert u[0] == pytest.approx(0.4)
    _, u = st.one(0.0, np.zeros(2), np.array([5.0]), np.array([0.45]), lo, hi, rate, d, (), h_s, 5)
    assert u[0] == 0.5
    _, u = st.one(0.0, np.zeros(2), np.array([-5.0]), np.array([-0.99]), lo, hi, rate, d, (), h_s, 5)
    assert u[0] == -1.0
