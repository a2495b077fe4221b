"""The blocks' jit-callable kernels, compiled by numba on scalars (as the compiled controllers
call them), give the public numpy functions' values; the loop forms of the RBF network equal its
einsum forms. Each comparison runs both forms on the same inputs, to 1e-12."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from autopilot.control.blocks.barrier import barrier_kernel, barrier_margin, barrier_terms
from autopilot.control.blocks.filters import filter_step, filter_step_kernel
from autopilot.control.blocks.observer import (do_estimate, do_estimate_kernel, do_rate,
                                               do_rate_kernel, sodo_estimates,
                                               sodo_estimates_kernel, sodo_rates,
                                               sodo_rates_kernel)
from autopilot.control.blocks.prescribed import (performance_bound, performance_bound_kernel,
                                                 transform_error, transform_error_kernel)
from autopilot.control.blocks.rbf import (diagonal_centres, rbf_basis, rbf_basis_into,
                                          rbf_output, rbf_output_into, sigma_modification_kernel,
                                          sigma_modification_rate)
from autopilot.control.blocks.safety import (reactionary_boundary_protection, rbp_kernel,
                                             safety_protection_from_increments, spa_kernel)
from autopilot.control.blocks.saturation import (smooth_saturation, smooth_saturation_kernel,
                                                 smooth_saturation_slope,
                                                 smooth_saturation_slope_kernel)
from autopilot.control.nominal import SixDofNominalModel, rotor_torque_kernel

TOL = dict(rtol=1e-12, atol=1e-12)


def _run(kernel, n_out, *args):
    """Compiled scalar kernel over 1-D inputs (each broadcast to one length), (n_out, n)."""
    args = np.broadcast_arrays(*[np.asarray(a, dtype=float) for a in args])
    arr = np.stack(args)
    k = numba.njit(kernel)
    n_in = len(args)

    # numba cannot star-unpack a row, so dispatch on the arity
    if n_in == 2:
        f = numba.njit(lambda a, i: k(a[0, i], a[1, i]))
    elif n_in == 3:
        f = numba.njit(lambda a, i: k(a[0, i], a[1, i], a[2, i]))
    elif n_in == 4:
        f = numba.njit(lambda a, i: k(a[0, i], a[1, i], a[2, i], a[3, i]))
    elif n_in == 5:
        f = numba.njit(lambda a, i: k(a[0, i], a[1, i], a[2, i], a[3, i], a[4, i]))
    elif n_in == 7:
        f = numba.njit(lambda a, i: k(a[0, i], a[1, i], a[2, i], a[3, i], a[4, i], a[5, i],
                                      a[6, i]))
    else:
        raise AssertionError(n_in)
    rows = [f(arr, i) for i in range(arr.shape[1])]
    return np.array(rows, dtype=float).reshape(arr.shape[1], n_out).T


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_saturation_kernels_compiled_equal_the_public_functions(rng):
    x, lim = rng.normal(scale=0.3, size=50), rng.uniform(0.05, 1.0, 50)
    np.testing.assert_allclose(_run(smooth_saturation_kernel, 1, x, lim)[0],
                               smooth_saturation(x, lim), **TOL)
    np.testing.assert_allclose(_run(smooth_saturation_slope_kernel, 1, x, lim)[0],
                               smooth_saturation_slope(x, lim), **TOL)


def test_barrier_kernel_compiled_equals_the_public_function(rng):
    k = rng.uniform(0.1, 0.3, 50)
    e = k * rng.uniform(-0.99, 0.99, 50)
    got = _run(barrier_kernel, 4, e, k)
    want = barrier_terms(e, k)
    for i, field in enumerate(want):
        np.testing.assert_allclose(got[i], field, **TOL)
    np.testing.assert_allclose(got[3], barrier_margin(e, k), **TOL)


def test_prescribed_kernels_compiled_equal_the_public_functions(rng):
    t = rng.uniform(0.0, 10.0, 50)
    got = _run(performance_bound_kernel, 2, t, 15.0, 1.0, 1.0)
    want = performance_bound(t, 15.0, 1.0, 1.0)
    np.testing.assert_allclose(got[0], want.rho, **TOL)
    np.testing.assert_allclose(got[1], want.rho_dot, **TOL)
    rho = rng.uniform(0.5, 2.0, 50)
    e = rho * rng.uniform(-1.2, 1.2, 50)  # some outside: the clip
    got = _run(transform_error_kernel, 3, e, rho)
    want = transform_error(e, rho)
    np.testing.assert_allclose(got[0], want.varpi, **TOL)
    np.testing.assert_allclose(got[1], want.r, **TOL)
    np.testing.assert_array_equal(got[2].astype(bool), want.clipped)
    assert want.clipped.any() and not want.clipped.all()


def test_filter_and_observer_kernels_compiled_equal_the_public_functions(rng):
    a, b, c, e = (rng.normal(size=40) for _ in range(4))
    got = _run(filter_step_kernel, 2, a, b, 20.0, 1e-3)
    want = filter_step(a, b, 20.0, 1e-3)
    np.testing.assert_allclose(got[0], want[0], **TOL)
    np.testing.assert_allclose(got[1], want[1], **TOL)
    np.testing.assert_allclose(_run(do_estimate_kernel, 1, a, b, 10.0)[0],
                               do_estimate(a, b, 10.0), **TOL)
    np.testing.assert_allclose(_run(do_rate_kernel, 1, a, b, c, 10.0)[0],
                               do_rate(a, b, c, 10.0), **TOL)
    got = _run(sodo_estimates_kernel, 2, a, b, c, 12.0, 36.0)
    for g, w in zip(got, sodo_estimates(a, b, c, 12.0, 36.0)):
        np.testing.assert_allclose(g, w, **TOL)
    got = _run(sodo_rates_kernel, 2, a, b, c, e, 0.5 * e, 12.0, 36.0)
    for g, w in zip(got, sodo_rates(a, b, c, e, 0.5 * e, 12.0, 36.0)):
        np.testing.assert_allclose(g, w, **TOL)


def test_safety_kernels_compiled_equal_the_public_functions(rng):
    x_l = rng.uniform(-2.0, 0.0, 200)
    x_u = x_l + rng.uniform(0.5, 3.0, 200)
    x_d = rng.uniform(-3.0, 3.0, 200)
    incr = rng.normal(scale=0.5, size=(3, 200))
    got = _run(spa_kernel, 5, x_d, x_l, x_u, 4.0, *incr)
    want = safety_protection_from_increments(x_d, x_l, x_u, 4.0, incr_d=incr[0],
                                             incr_l=incr[1], incr_u=incr[2])
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, **TOL)
    assert set(np.unique(want.case)) == {1, 2, 3}  # every case exercised
    np.testing.assert_allclose(_run(rbp_kernel, 1, x_d, x_l, x_u, 0.2)[0],
                               reactionary_boundary_protection(x_d, x_l, x_u, 0.2), **TOL)


def test_rotor_torque_kernel_compiled_equals_the_model_method(rng):
    t = rng.uniform(-1e3, 1e4, 30)
    m = SixDofNominalModel()
    np.testing.assert_allclose(_run(rotor_torque_kernel, 1, t, m.c_q_m_per_sqrtn, m.d_q_nm)[0],
                               m.rotor_torque_nm(t), **TOL)


@pytest.mark.parametrize("q", [2, 3, 4])
def test_rbf_loop_forms_equal_the_einsum_forms(rng, q):
    # GIVEN the compiled loop forms (one member) and the public numpy forms of the network
    centres = diagonal_centres(11, q, -2.0, 2.0) + rng.normal(scale=0.1, size=(11, q))
    basis_into = numba.njit(rbf_basis_into)
    output_into = numba.njit(rbf_output_into)
    sigma_mod = numba.njit(sigma_modification_kernel)
    for _ in range(20):
        z = rng.normal(scale=1.5, size=q)
        w = rng.normal(size=(11, 2))
        e = rng.normal(size=2)
        s = np.empty(11)
        basis_into(z, centres, 2.0, s)
        out = np.empty(2)
        output_into(w, s, out)
        rate = np.array([[sigma_mod(w[j, m], s[j], e[m], 2.0, 0.5) for m in range(2)]
                         for j in range(11)])
        # THEN basis, output and weight rate agree with rbf_basis, rbf_output and
        # sigma_modification_rate
        np.testing.assert_allclose(s, rbf_basis(z, centres, 2.0), **TOL)
        np.testing.assert_allclose(out, rbf_output(w, s), **TOL)
        np.testing.assert_allclose(rate, sigma_modification_rate(w, s, e, 2.0, 0.5), **TOL)
