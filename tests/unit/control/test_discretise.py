"""The exact discretisation shared by the observers and weight laws (``blocks.discretise``): its
coefficients equal scipy's matrix exponential, compiled and in Python, for every kind of pole
and step; and the compiled step kernels the controllers call give the block classes' steps (one
piece of math, two callers)."""

from __future__ import annotations

import numba
import numpy as np
import pytest
import scipy.linalg

from autopilot.control.blocks.discretise import (zoh1_coefficients, zoh1_coefficients_kernel,
                                                 zoh2_coefficients, zoh2_coefficients_kernel)
from autopilot.control.blocks.observer import (DisturbanceObserver,
                                               SecondOrderDisturbanceObserver,
                                               do_step_kernel, sodo_coefficients_kernel,
                                               sodo_step_kernel)
from autopilot.control.blocks.rbf import AdaptiveRbf, sigma_modification_step_kernel


def _expm_reference(a, dt_s):
    """(Phi, Gamma0) from the augmented matrix [[A T, I T], [0, 0]] (Van Loan)."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    n = len(a)
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n], big[:n, n:] = a * dt_s, np.eye(n) * dt_s
    e = scipy.linalg.expm(big)
    return e[:n, :n], e[:n, n:]


zoh1_c = numba.njit(zoh1_coefficients_kernel)
zoh2_c = numba.njit(zoh2_coefficients_kernel)


@pytest.mark.parametrize("a_ps", [0.0, 1e-3, 0.5, 10.0, 20.0, 200.0])
@pytest.mark.parametrize("dt_s", [1e-4, 1e-3, 4e-3, 0.05, 1.0])
def test_scalar_coefficients_equal_the_matrix_exponential(a_ps, dt_s):
    # GIVEN dy/dt = -a y + g over a step, from no decay to a = 200/s at 1 s (a T = 200)
    phi, gamma0 = _expm_reference([[-a_ps]], dt_s)
    # THEN the kernel (compiled and in Python) gives exp(-a T) and int_0^T exp(-a s) ds
    for got in (zoh1_c(a_ps, dt_s), zoh1_coefficients_kernel(a_ps, dt_s)):
        np.testing.assert_allclose(got, (phi[0, 0], gamma0[0, 0]), rtol=1e-13, atol=1e-300)


@pytest.mark.parametrize("a", [
    [[-12.0, 1.0], [-36.0, 0.0]],    # SODO-1: double pole at -6 (a defective matrix)
    [[-40.0, 1.0], [-400.0, 0.0]],   # SODO-3: double pole at -20
    [[-40.0, 1.0], [-300.0, 0.0]],   # distinct real poles -10, -30
    [[-4.0, 1.0], [-400.0, 0.0]],    # lightly damped complex poles
    [[0.0, 1.0], [0.0, 0.0]],        # double integrator (nilpotent)
    [[-3.0, 2.0], [0.5, -1.0]],      # a general matrix
])
@pytest.mark.parametrize("dt_s", [1e-4, 1e-3, 4e-3, 0.05, 0.5])
def test_2x2_coefficients_equal_the_matrix_exponential(a, dt_s):
    phi, gamma0 = _expm_reference(a, dt_s)
    entries = np.asarray(a, dtype=float).ravel()
    for got_phi, got_gamma0 in (zoh2_c(*entries, dt_s), zoh2_coefficients_kernel(*entries, dt_s)):
        np.testing.assert_allclose(np.reshape(got_phi, (2, 2)), phi, rtol=1e-12,
                                   atol=1e-14 * np.abs(phi).max())
        np.testing.assert_allclose(np.reshape(got_gamma0, (2, 2)), gamma0, rtol=1e-12,
                                   atol=1e-14 * np.abs(gamma0).max())


def test_the_numpy_forms_apply_the_kernels_elementwise():
    a = np.array([[0.0, 5.0], [20.0, 400.0]])
    phi, gamma0 = zoh1_coefficients(a, 4e-3)
    for idx in np.ndindex(a.shape):
        assert (phi[idx], gamma0[idx]) == zoh1_coefficients_kernel(a[idx], 4e-3)
    k1, k2 = np.array([12.0, 40.0]), np.array([36.0, 300.0])
    phi2, gamma02 = zoh2_coefficients(-k1, 1.0, -k2, 0.0, 4e-3)
    assert phi2.shape == gamma02.shape == (4, 2)
    for i in range(2):
        p, g = zoh2_coefficients_kernel(-k1[i], 1.0, -k2[i], 0.0, 4e-3)
        np.testing.assert_array_equal(phi2[:, i], p)
        np.testing.assert_array_equal(gamma02[:, i], g)


@numba.njit
def _compiled_sodo_run(k1, k2, dt_s, x, f0, f1, e):
    """The compiled controllers' calls: coefficients once per step, then the step per sample."""
    z1, z2 = -k1 * x[0], -k2 * x[0]
    coef = sodo_coefficients_kernel(k1, k2, dt_s)
    for k in range(len(x) - 1):
        z1, z2 = sodo_step_kernel(z1, z2, x[k], f0[k], x[k + 1], f1[k], e[k], k1, k2, dt_s, coef)
    return z1, z2


@numba.njit
def _compiled_do_run(gain, dt_s, x, f0, f1):
    xi = -gain * x[0]
    coef = zoh1_coefficients_kernel(gain, dt_s)
    for k in range(len(x) - 1):
        xi = do_step_kernel(xi, x[k], f0[k], x[k + 1], f1[k], gain, dt_s, coef)
    return xi


@numba.njit
def _compiled_weight_run(gain, sigma, dt_s, w, drive):
    coef = zoh1_coefficients_kernel(gain * sigma, dt_s)
    for k in range(len(drive) - 1):
        w = sigma_modification_step_kernel(w, drive[k], drive[k + 1], gain, coef)
    return w


def test_the_compiled_step_kernels_equal_the_block_classes():
    # GIVEN random samples of a loop (x, f_nom at both ends of each step, an error term)
    rng = np.random.default_rng(21)
    n, dt_s = 40, 4e-3
    x, f0, f1, e = (rng.normal(size=n) for _ in range(4))
    # WHEN the SODO, DO and weight law are stepped by their block classes and by the compiled
    # kernels the controllers call
    sodo = SecondOrderDisturbanceObserver(40.0, 400.0)
    do = DisturbanceObserver(20.0)
    net = AdaptiveRbf(1, 1, gain=2.0, sigma=0.5, n_nodes=1)
    sodo.reset(x[:1])
    do.reset(x[:1])
    z_in = rng.normal(size=n)
    for k in range(n - 1):
        sodo.step(dt_s, x[k:k + 1], f0[k:k + 1], x[k + 1:k + 2], f1[k:k + 1], e[k:k + 1])
        do.step(dt_s, x[k:k + 1], f0[k:k + 1], x[k + 1:k + 2], f1[k:k + 1])
        net.step(dt_s, z_in[k:k + 1], e[k:k + 1], z_in[k + 1:k + 2], e[k + 1:k + 2])
    # THEN they agree to rounding
    np.testing.assert_allclose(np.ravel(sodo.zeta),
                               _compiled_sodo_run(40.0, 400.0, dt_s, x, f0, f1, e), rtol=1e-12)
    np.testing.assert_allclose(do.xi[0], _compiled_do_run(20.0, dt_s, x, f0, f1), rtol=1e-12)
    drive = net.basis(z_in[:, None])[:, 0] * e
    np.testing.assert_allclose(net.weights[0, 0],
                               _compiled_weight_run(2.0, 0.5, dt_s, 0.0, drive), rtol=1e-12)
