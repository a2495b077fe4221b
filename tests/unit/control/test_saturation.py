"""Unit tests of the smooth saturation Tr_l(x) = l tanh(x / l) (cja2018 §4.2)."""

import numpy as np
import pytest

from autopilot.control.blocks.saturation import smooth_saturation, smooth_saturation_slope


@pytest.mark.parametrize("limit", [1e-3, 0.1, 1.0, 250.0])
def test_output_is_bounded_by_the_limit(limit):
    # GIVEN inputs from tiny to huge, including infinities
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(0, 10 * limit, 1000), [1e300, -1e300, np.inf, -np.inf]])
    # WHEN saturated
    y = smooth_saturation(x, limit)
    # THEN |Tr_l(x)| <= l everywhere, strictly below for moderate inputs
    assert np.all(np.abs(y) <= limit)
    moderate = np.abs(x) < 5 * limit
    assert np.all(np.abs(y[moderate]) < limit)


@pytest.mark.parametrize("u", [0.0, 1e-8, -1e-4, 1e-2, -0.1])
def test_near_identity_for_small_inputs(u):
    # GIVEN x = u l with |u| << 1
    limit = 0.3
    x = u * limit
    # WHEN saturated
    y = smooth_saturation(x, limit)
    # THEN Tr_l(x) = x up to the cubic Taylor term, and never exceeds |x|
    assert abs(y - x) <= abs(x) ** 3 / (3 * limit**2) + 1e-18
    assert abs(y) <= abs(x)


def test_odd_and_strictly_increasing():
    x = np.linspace(-5.0, 5.0, 2001)
    y = smooth_saturation(x, 1.0)
    np.testing.assert_allclose(y, -y[::-1], atol=1e-15)
    assert np.all(np.diff(y) > 0)


def test_slope_is_the_derivative_and_lies_in_0_1():
    # GIVEN inputs across the range
    limit, h = 0.5, 1e-7
    x = np.linspace(-3.0, 3.0, 121)
    # WHEN the slope is compared with a central difference
    slope = smooth_saturation_slope(x, limit)
    fd = (smooth_saturation(x + h, limit) - smooth_saturation(x - h, limit)) / (2 * h)
    # THEN they agree, the slope is 1 at zero and in (0, 1]
    np.testing.assert_allclose(slope, fd, rtol=1e-6, atol=1e-8)
    assert smooth_saturation_slope(0.0, limit) == 1.0
    assert np.all((slope > 0) & (slope <= 1))


def test_per_channel_limits_broadcast_over_a_batch():
    # GIVEN a (4, 2) batch and limits (l_col, l_ped) = (0.2, 0.1)
    x = np.array([[0.0, 0.0], [1.0, 1.0], [-1.0, 0.05], [10.0, -10.0]])
    limit = np.array([0.2, 0.1])
    # WHEN saturated THEN each column is saturated at its own limit, as one-by-one calls
    y = smooth_saturation(x, limit)
    for i in range(4):
        for j in range(2):
            assert y[i, j] == smooth_saturation(x[i, j], limit[j])
    assert np.all(np.abs(y) <= limit)


@pytest.mark.parametrize("limit", [0.0, -1.0, np.nan, np.inf, [0.1, 0.0]])
def test_a_bad_limit_is_refused(limit):
    with pytest.raises(ValueError):
        smooth_saturation(1.0, limit)
    with pytest.raises(ValueError):
        smooth_saturation_slope(1.0, limit)
