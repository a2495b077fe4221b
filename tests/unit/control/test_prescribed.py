"""Unit tests of the prescribed-performance bound and error transformation (cja2018 §4.1)."""

import numpy as np
import pytest

from autopilot.control.blocks.prescribed import (
    RATIO_CLIP,
    inside_bound,
    performance_bound,
    transform_error,
    transformed_error_rate,
)

BOUND_PARAMS = [
    # rho0, rho_inf, decay_per_s
    (15.0, 1.0, 1.0),          # the paper's values
    (0.5, 0.05, 3.0),
    (2.0, 2.0, 1.0),           # rho0 == rho_inf: constant bound
    (4.0, 1.0, 0.0),           # no decay: constant bound
]


@pytest.mark.parametrize("rho0, rho_inf, decay", BOUND_PARAMS)
def test_bound_decays_from_rho0_to_rho_inf_monotonically(rho0, rho_inf, decay):
    # GIVEN a time grid from 0 to 40 s
    t = np.linspace(0.0, 40.0, 4001)
    # WHEN the bound is evaluated
    rho, rho_dot = performance_bound(t, rho0, rho_inf, decay)
    # THEN it starts at rho0, never increases, stays >= rho_inf and ends at rho_inf
    assert rho[0] == pytest.approx(rho0, rel=1e-15)
    assert np.all(np.diff(rho) <= 0.0)
    assert np.all(rho >= rho_inf)
    expected_end = rho0 if decay == 0.0 else rho_inf
    assert rho[-1] == pytest.approx(expected_end, rel=1e-12)
    assert np.all(rho_dot <= 0.0)


@pytest.mark.parametrize("rho0, rho_inf, decay", BOUND_PARAMS)
def test_bound_derivative_matches_central_difference(rho0, rho_inf, decay):
    # GIVEN sample times and a small step
    t, h = np.linspace(0.0, 5.0, 51), 1e-6
    # WHEN the analytic derivative is compared with a central difference
    _, rho_dot = performance_bound(t, rho0, rho_inf, decay)
    fd = (performance_bound(t + h, rho0, rho_inf, decay).rho
          - performance_bound(t - h, rho0, rho_inf, decay).rho) / (2 * h)
    # THEN they agree
    np.testing.assert_allclose(rho_dot, fd, rtol=1e-6, atol=1e-8)


def test_bound_broadcasts_time_against_channels():
    # GIVEN four channels with different parameters and a column of times
    t = np.array([0.0, 1.0, 2.0])[:, None]
    rho0, rho_inf, decay = np.array([15.0, 10, 5, 2]), np.array([1.0, 1, 0.5, 0.5]), 1.0
    # WHEN evaluated at once
    rho, _ = performance_bound(t, rho0, rho_inf, decay)
    # THEN the shape is (times, channels) and each entry equals the scalar formula
    assert rho.shape == (3, 4)
    np.testing.assert_allclose(rho[1, 2], (5.0 - 0.5) * np.exp(-1.0) + 0.5, rtol=1e-15)


@pytest.mark.parametrize("rho0, rho_inf, decay", [
    (1.0, 0.0, 1.0),        # rho_inf must be > 0
    (1.0, -1.0, 1.0),
    (0.5, 1.0, 1.0),        # bound may not grow
    (2.0, 1.0, -1.0),       # negative decay
    (np.nan, 1.0, 1.0),
    (2.0, 1.0, np.inf),
])
def test_bound_refuses_bad_parameters(rho0, rho_inf, decay):
    # GIVEN invalid parameters WHEN the bound is evaluated THEN a ValueError names the problem
    with pytest.raises(ValueError):
        performance_bound(0.0, rho0, rho_inf, decay)


def test_transform_is_exact_finite_and_unclipped_strictly_inside():
    # GIVEN errors strictly inside a bound rho = 2 (up to the clip band)
    rho = 2.0
    e = np.linspace(-rho, rho, 20001)[1:-1] * (1 - 2e-6)
    # WHEN transformed
    varpi, r, clipped = transform_error(e, rho)
    # THEN the clip never acted, values are finite, exact, and invert back to e
    assert not clipped.any()
    assert np.all(np.isfinite(varpi)) and np.all(np.isfinite(r)) and np.all(r > 0)
    np.testing.assert_allclose(varpi, np.arctanh(e / rho), rtol=1e-14)
    np.testing.assert_allclose(rho * np.tanh(varpi), e, rtol=1e-12, atol=1e-15)


def test_transform_is_strictly_increasing_and_odd_inside():
    # GIVEN a fine grid inside the bound
    rho = 1.5
    e = np.linspace(-1.0, 1.0, 4001)[1:-1] * rho * (1 - 2e-6)
    # WHEN transformed
    varpi = transform_error(e, rho).varpi
    # THEN varpi is strictly increasing and odd
    assert np.all(np.diff(varpi) > 0.0)
    np.testing.assert_allclose(varpi, -varpi[::-1], atol=1e-12)


@pytest.mark.parametrize("ratio", [1.0, -1.0, 1.0 + 1e-12, 1.5, -3.0, 1e6, 1 - 1e-7])
def test_transform_clips_at_and_outside_the_bound_and_reports_it(ratio):
    # GIVEN an error on, outside, or within 1e-6 of the bound
    rho = 0.7
    # WHEN transformed
    varpi, r, clipped = transform_error(ratio * rho, rho)
    # THEN the clip acted, is reported, and the result is the finite saturated value
    assert bool(clipped)
    assert varpi == pytest.approx(np.sign(ratio) * np.arctanh(RATIO_CLIP), rel=1e-15)
    assert np.isfinite(r) and r == pytest.approx(1 / (rho * (1 - RATIO_CLIP**2)), rel=1e-9)


def test_transform_non_decreasing_across_the_whole_line():
    # GIVEN errors from far below to far above the bound
    e = np.linspace(-5.0, 5.0, 10001)
    # WHEN transformed with rho = 1
    varpi, _, clipped = transform_error(e, 1.0)
    # THEN varpi is non-decreasing everywhere, and the clip acts exactly where |e| >= rho here
    assert np.all(np.diff(varpi) >= 0.0)
    np.testing.assert_array_equal(clipped, ~inside_bound(e, 1.0))


def test_r_is_the_derivative_of_varpi_with_respect_to_e():
    # GIVEN errors inside the bound
    rho, h = 3.0, 1e-7
    e = np.linspace(-2.9, 2.9, 59)
    # WHEN r is compared with d varpi / d e by central difference
    r = transform_error(e, rho).r
    fd = (transform_error(e + h, rho).varpi - transform_error(e - h, rho).varpi) / (2 * h)
    # THEN they agree
    np.testing.assert_allclose(r, fd, rtol=1e-6)


def test_transformed_error_rate_matches_finite_difference_along_a_trajectory():
    # GIVEN a time-varying bound and an error trajectory that stays at 80 % of it
    def traj(t):
        rho, rho_dot = performance_bound(t, 15.0, 1.0, 1.0)
        e = 0.8 * rho * np.sin(3 * t)
        e_dot = 0.8 * (rho_dot * np.sin(3 * t) + 3 * rho * np.cos(3 * t))
        return e, e_dot, rho, rho_dot

    t, h = np.linspace(0.1, 6.0, 60), 1e-6
    e, e_dot, rho, rho_dot = traj(t)
    # WHEN the analytic rate is compared with the finite difference of varpi(t)
    rate = transformed_error_rate(e, e_dot, rho, rho_dot, transform_error(e, rho).r)
    e_p, _, rho_p, _ = traj(t + h)
    e_m, _, rho_m, _ = traj(t - h)
    fd = (transform_error(e_p, rho_p).varpi - transform_error(e_m, rho_m).varpi) / (2 * h)
    # THEN they agree
    np.testing.assert_allclose(rate, fd, rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize("e, rho, expected", [
    (0.5, 1.0, True), (-0.999, 1.0, True), (0.0, 1e-9, True),
    (1.0, 1.0, False), (-1.0, 1.0, False), (1.5, 1.0, False), (np.nan, 1.0, False),
])
def test_inside_bound_is_strict(e, rho, expected):
    # GIVEN an error and a bound WHEN checked THEN only |e| < rho is inside
    assert bool(inside_bound(e, rho)) is expected


@pytest.mark.parametrize("rho", [0.0, -1.0, np.nan, np.inf])
def test_transform_refuses_a_non_positive_or_non_finite_bound(rho):
    with pytest.raises(ValueError):
        transform_error(0.1, rho)


def test_batch_equals_individual_calls():
    # GIVEN a (5, 4) batch of errors and per-channel bounds, some outside
    rng = np.random.default_rng(1)
    rho = np.array([15.0, 1.0, 1.0, 0.5])
    e = rng.uniform(-1.2, 1.2, size=(5, 4)) * rho
    # WHEN transformed at once and one by one
    batch = transform_error(e, rho)
    # THEN every entry agrees
    for i in range(5):
        for j in range(4):
            single = transform_error(e[i, j], rho[j])
            for got, want in zip(batch, single):
                assert got[i, j] == want
