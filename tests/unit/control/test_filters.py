"""Unit tests of the first-order command / DSC filter (ma2023 §6, cja2018 §4.2)."""

import numpy as np
import pytest

from autopilot.control.blocks.filters import FirstOrderFilter, filter_rate, filter_step


def _run(filt, inputs, dt_s):
    outs, rates = [], []
    for x_in in inputs:
        lam, lam_dot = filt.step(dt_s, np.atleast_1d(x_in))
        outs.append(lam[0])
        rates.append(lam_dot[0])
    return np.array(outs), np.array(rates)


def test_reset_starts_at_the_input_with_zero_rate():
    # GIVEN a filter WHEN reset at an input THEN its output is that input and its rate is 0
    filt = FirstOrderFilter(5.0)
    filt.reset(np.array([1.5, -2.0]))
    np.testing.assert_array_equal(filt.output, [1.5, -2.0])
    np.testing.assert_array_equal(filt.rate, [0.0, 0.0])
    # AND a constant input keeps it there exactly
    lam, lam_dot = filt.step(0.01, np.array([1.5, -2.0]))
    np.testing.assert_array_equal(lam, [1.5, -2.0])
    np.testing.assert_array_equal(lam_dot, [0.0, 0.0])


@pytest.mark.parametrize("gain, dt_s", [(5.0, 1e-3), (120.0, 4e-3), (60.0, 0.05), (1e4, 0.01)])
def test_step_response_is_the_exact_exponential_at_the_samples(gain, dt_s):
    # GIVEN a filter at 0 and a unit step input
    filt = FirstOrderFilter(gain)
    filt.reset(np.zeros(1))
    n = int(np.ceil(15.0 / (gain * dt_s))) + 5             # 15 time constants
    # WHEN stepped
    lam, lam_dot = _run(filt, np.ones(n), dt_s)
    t = dt_s * np.arange(1, n + 1)
    # THEN lambda_k = 1 - exp(-K t_k), monotone, never overshooting (even for K dt = 100), -> 1
    np.testing.assert_allclose(lam, -np.expm1(-gain * t), rtol=1e-12, atol=1e-15)
    assert np.all(np.diff(lam) >= 0) and np.all(lam <= 1.0)
    assert abs(lam[-1] - 1.0) < 1e-6 and np.all(lam_dot >= 0)


def test_rate_is_consistent_with_the_output():
    # GIVEN a random input sequence
    rng = np.random.default_rng(21)
    filt = FirstOrderFilter(np.array([15.0, 120.0]))
    filt.reset(np.zeros(2))
    prev = filt.output
    dt_s = 4e-3
    for x_in in rng.normal(size=(200, 2)):
        # WHEN stepped
        lam, lam_dot = filt.step(dt_s, x_in)
        # THEN the output is exactly the previous output plus dt times the returned rate
        np.testing.assert_allclose(lam, prev + dt_s * lam_dot, rtol=1e-14, atol=1e-15)
        prev = lam


@pytest.mark.parametrize("gain, dt_s", [(5.0, 1e-3), (20.0, 4e-3), (120.0, 4e-3)])
def test_ramp_is_tracked_with_lag_slope_over_k_and_exact_slope(gain, dt_s):
    # GIVEN a ramp of slope 2 (the X_d ramp of ma2023) starting at 0
    slope, n = 2.0, int(round(12.0 / gain / dt_s)) + 10
    filt = FirstOrderFilter(gain)
    filt.reset(np.zeros(1))
    t = dt_s * np.arange(1, n + 1)
    # WHEN filtered past the transient
    lam, lam_dot = _run(filt, slope * t, dt_s)
    lag = slope * t[-1] - lam[-1]
    # THEN the rate equals the slope, and the lag is slope / K (exactly s dt a / (1 - a),
    # a = exp(-K dt), which is slope / K - slope dt / 2 to first order)
    a = np.exp(-gain * dt_s)
    assert lam_dot[-1] == pytest.approx(slope, rel=1e-5)
    assert lag == pytest.approx(slope * dt_s * a / (1 - a), rel=1e-5)
    assert lag == pytest.approx(slope / gain, rel=gain * dt_s / 2 + 0.01)


def test_rate_tends_to_the_continuous_derivative_for_small_steps():
    # GIVEN an output away from its input
    lam, x_in, gain = np.array([0.2, -1.0]), np.array([1.0, 3.0]), np.array([5.0, 60.0])
    # WHEN one very small step is taken THEN its rate is K (x_in - lambda)
    _, lam_dot = filter_step(lam, x_in, gain, 1e-9)
    np.testing.assert_allclose(lam_dot, filter_rate(lam, x_in, gain), rtol=1e-6)


def test_batch_equals_individual_filters():
    # GIVEN a (3, 2) batch filter with per-channel gains, and six scalar filters
    rng = np.random.default_rng(22)
    gain = np.array([15.0, 60.0])
    x0 = rng.normal(size=(3, 2))
    batch = FirstOrderFilter(gain)
    batch.reset(x0)
    singles = {(i, j): FirstOrderFilter(gain[j]) for i in range(3) for j in range(2)}
    for (i, j), f in singles.items():
        f.reset(np.array([x0[i, j]]))
    # WHEN all are stepped with the same inputs
    for x_in in rng.normal(size=(50, 3, 2)):
        lam, lam_dot = batch.step(2e-3, x_in)
        for (i, j), f in singles.items():
            l1, d1 = f.step(2e-3, np.array([x_in[i, j]]))
            # THEN outputs and rates agree
            assert lam[i, j] == l1[0] and lam_dot[i, j] == d1[0]


@pytest.mark.parametrize("dt_s, x_in", [
    (1e-3, [np.nan, 0.0]), (1e-3, [0.0, -np.inf]), (0.0, [0.0, 0.0]), (-1e-3, [0.0, 0.0]),
    (np.nan, [0.0, 0.0]), (1e-3, [0.0]), (1e-3, [[0.0, 0.0], [1.0, 1.0]]),
])
def test_step_refuses_bad_inputs_and_keeps_its_state(dt_s, x_in):
    filt = FirstOrderFilter(10.0)
    filt.reset(np.array([0.5, 0.5]))
    with pytest.raises(ValueError):
        filt.step(dt_s, np.array(x_in))
    np.testing.assert_array_equal(filt.output, [0.5, 0.5])


def test_use_before_reset_and_bad_gains_are_errors():
    with pytest.raises(RuntimeError):
        FirstOrderFilter(10.0).step(1e-3, np.zeros(1))
    for gain in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError):
            FirstOrderFilter(gain)
    with pytest.raises(ValueError):
        FirstOrderFilter(1.0).reset(np.array([np.nan]))
