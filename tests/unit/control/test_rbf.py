"""Unit tests of the Gaussian RBF network and the sigma-modification law (cja2018 §4.4), stepped
with the leakage exact and the drive at its trapezoid mean (``blocks.discretise``)."""

import warnings

import numpy as np
import pytest

from autopilot.control.blocks.rbf import (
    AdaptiveRbf,
    diagonal_centres,
    rbf_basis,
    rbf_output,
    sigma_modification_rate,
)


@pytest.mark.parametrize("n_inputs", [1, 2, 4])
def test_default_centres_lie_on_the_diagonal_from_minus_2_to_2(n_inputs):
    # GIVEN the defaults (11 nodes on [-2, 2]) WHEN the centres are built
    c = diagonal_centres(n_inputs=n_inputs)
    # THEN row j is (-2 + 0.4 j) [1, ..., 1]
    assert c.shape == (11, n_inputs)
    expected = (-2 + 0.4 * np.arange(11))[:, None] * np.ones(n_inputs)
    np.testing.assert_allclose(c, expected, atol=1e-15)


def test_basis_values():
    # GIVEN the default centres for two inputs and width 2
    c = diagonal_centres(n_inputs=2)
    # WHEN evaluated at the origin and at a centre
    s0 = rbf_basis(np.zeros(2), c, 2.0)
    s_c = rbf_basis(c[3], c, 2.0)
    # THEN S_j(0) = exp(-2 cbar_j^2 / 4), and S_j = 1 at its own centre; all in [0, 1]
    np.testing.assert_allclose(s0, np.exp(-2 * c[:, 0] ** 2 / 4), rtol=1e-15)
    assert s_c[3] == 1.0 and np.all((s_c >= 0) & (s_c <= 1))


@pytest.mark.parametrize("z", [
    [0.0, 0.0, 0.0], [1e6, 0.0, 0.0], [-1e6, 1e6, -1e6], [1e200, -1e200, 3.0], [1e-300, 2.0, -2.0],
])
def test_zero_weights_give_exactly_zero_for_any_finite_input(z):
    # GIVEN a freshly reset network (W = 0) with 3 inputs and 2 outputs
    net = AdaptiveRbf(3, 2, gain=2.0, sigma=0.5)
    # WHEN its output is evaluated, with warnings turned into errors
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = net.output(np.array(z))
    # THEN it is exactly zero (not NaN, not -0 issues)
    assert out.shape == (2,)
    assert np.array_equal(out, np.zeros(2))


def test_far_inputs_give_a_zero_basis_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = rbf_basis(np.array([[1e6, 1e6], [1e300, 0.0]]), diagonal_centres(n_inputs=2), 2.0)
    assert np.array_equal(s, np.zeros((2, 11)))


def test_output_is_w_transpose_s():
    # GIVEN random weights and inputs in a batch of 5
    rng = np.random.default_rng(2)
    w = rng.normal(size=(5, 11, 3))
    s = rbf_basis(rng.normal(size=(5, 4)), diagonal_centres(n_inputs=4), 2.0)
    # WHEN the output is computed THEN it is W^T S for each batch member
    out = rbf_output(w, s)
    for b in range(5):
        np.testing.assert_allclose(out[b], w[b].T @ s[b], rtol=1e-13)


def test_sigma_modification_rate_formula():
    # GIVEN weights, a basis and an error
    rng = np.random.default_rng(4)
    w, s, e = rng.normal(size=(11, 2)), rng.uniform(size=11), rng.normal(size=2)
    # WHEN the rate is computed THEN it is Gamma (S e^T - sigma W)
    np.testing.assert_allclose(sigma_modification_rate(w, s, e, 2.0, 0.5),
                               2.0 * (np.outer(s, e) - 0.5 * w), rtol=1e-14)


def test_adaptation_reduces_the_error_it_is_driven_by():
    # GIVEN a network learning a constant target y at a fixed input, error e = y - W^T S
    net = AdaptiveRbf(2, 2, gain=5.0, sigma=0.01)
    z, y = np.array([0.3, -0.4]), np.array([1.5, -0.7])
    s2 = float(net.basis(z) @ net.basis(z))
    # WHEN adapted for 6 s at dt = 2 ms, the error at each sample taken before the step to it
    e_prev = y - net.output(z)
    for _ in range(3000):
        e = y - net.output(z)
        net.step(2e-3, z, e_prev, z, e)
        e_prev = e
    # THEN the output reaches the sigma-biased equilibrium y |S|^2 / (sigma + |S|^2)
    np.testing.assert_allclose(net.output(z), y * s2 / (0.01 + s2), rtol=1e-6)


def test_weights_stay_bounded_under_a_bounded_error():
    # GIVEN random inputs and errors with |e| <= 0.8, gain 2, sigma 2
    rng = np.random.default_rng(5)
    net = AdaptiveRbf(3, 2, gain=2.0, sigma=2.0)
    e_max, peak = 0.8, 0.0
    z0, e0 = np.zeros(3), np.zeros(2)
    # WHEN adapted for 8 s, the second half with a constant worst-case error at one centre
    for k in range(4000):
        if k < 2000:
            z, e = rng.uniform(-3, 3, 3), rng.uniform(-e_max, e_max, 2)
        else:
            z, e = np.zeros(3), np.full(2, e_max)
        net.step(2e-3, z0, e0, z, e)
        z0, e0 = z, e
        peak = max(peak, np.abs(net.weights).max())
    # THEN every weight stays within e_max / sigma, and the bound is nearly reached (not trivial)
    assert peak <= e_max / 2.0 + 1e-12
    assert net.weights[5, 0] == pytest.approx(e_max / 2.0, rel=1e-6)


def test_weights_decay_with_zero_error():
    # GIVEN non-zero weights
    rng = np.random.default_rng(6)
    net = AdaptiveRbf(2, 3, gain=2.0, sigma=0.5)
    w0 = rng.normal(size=(11, 3))
    net.reset(w0)
    norms = []
    # WHEN adapted with zero error for 5 s
    for _ in range(5000):
        net.step(1e-3, rng.normal(size=2), np.zeros(3), rng.normal(size=2), np.zeros(3))
        norms.append(np.linalg.norm(net.weights))
    # THEN the norm decreases every step, as the exact solution W0 exp(-Gamma sigma t)
    assert np.all(np.diff(norms) < 0)
    np.testing.assert_allclose(net.weights, w0 * np.exp(-2.0 * 0.5 * 5.0), rtol=1e-10)


@pytest.mark.parametrize("dt_s", [1e-3, 0.05, 1.0])
def test_a_constant_drive_is_integrated_exactly_at_any_step(dt_s):
    # GIVEN weights W0 and a constant input and error, gain 2, sigma 2.5 (Gamma sigma dt up to 5,
    # beyond explicit Euler's stability limit of 2)
    net = AdaptiveRbf(2, 2, gain=2.0, sigma=2.5)
    w0 = np.full((11, 2), 0.3)
    net.reset(w0)
    z, e = np.array([0.4, -0.1]), np.array([0.5, -0.2])
    # WHEN stepped to t = 2 s
    for _ in range(int(round(2.0 / dt_s))):
        net.step(dt_s, z, e, z, e)
    # THEN W(t) = W_inf + (W0 - W_inf) exp(-Gamma sigma t), W_inf = S e^T / sigma, at every dt
    w_inf = np.outer(net.basis(z), e) / 2.5
    np.testing.assert_allclose(net.weights, w_inf + (w0 - w_inf) * np.exp(-5.0 * 2.0),
                               rtol=1e-9, atol=1e-12)


def test_reset_returns_to_zero_weights():
    net = AdaptiveRbf(2, 2, gain=1.0, sigma=0.1)
    net.step(0.01, np.ones(2), np.ones(2), np.ones(2), np.ones(2))
    assert np.abs(net.weights).max() > 0
    net.reset()
    assert np.array_equal(net.weights, np.zeros((11, 2)))


def test_batch_equals_individual_networks():
    # GIVEN a batch of 3 networks and 3 single networks, fed the same random signals
    rng = np.random.default_rng(8)
    batch = AdaptiveRbf(4, 2, gain=0.5, sigma=0.5, batch_shape=(3,))
    singles = [AdaptiveRbf(4, 2, gain=0.5, sigma=0.5) for _ in range(3)]
    z0, e0 = rng.normal(size=(3, 4)), rng.normal(size=(3, 2))
    for _ in range(50):
        z, e = rng.normal(size=(3, 4)), rng.normal(size=(3, 2))
        # WHEN both adapt
        batch.step(2e-3, z0, e0, z, e)
        for i, net in enumerate(singles):
            net.step(2e-3, z0[i], e0[i], z[i], e[i])
        z0, e0 = z, e
    # THEN weights and outputs agree member by member
    z = rng.normal(size=(3, 4))
    for i, net in enumerate(singles):
        np.testing.assert_allclose(batch.weights[i], net.weights, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(batch.output(z)[i], net.output(z[i]), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("dt_s, z, e", [
    (1e-3, [np.nan, 0.0], [0.0, 0.0]),
    (1e-3, [0.0, 0.0], [np.inf, 0.0]),
    (0.0, [0.0, 0.0], [0.0, 0.0]),
    (-1e-3, [0.0, 0.0], [0.0, 0.0]),
    (np.nan, [0.0, 0.0], [0.0, 0.0]),
    (1e-3, [[0.0, 0.0], [1.0, 1.0]], [0.0, 0.0]),      # would turn one network into a batch
])
@pytest.mark.parametrize("end", ["start", "end"])
def test_step_refuses_bad_inputs(dt_s, z, e, end):
    net = AdaptiveRbf(2, 2, gain=1.0, sigma=0.1)
    bad, good = (np.array(z), np.array(e)), (np.zeros(2), np.ones(2))
    with pytest.raises(ValueError):
        net.step(dt_s, *(bad + good if end == "start" else good + bad))
    assert np.array_equal(net.weights, np.zeros((11, 2)))


@pytest.mark.parametrize("kwargs", [dict(gain=0.0, sigma=0.1), dict(gain=1.0, sigma=-0.1),
                                    dict(gain=1.0, sigma=0.1, width=0.0)])
def test_constructor_refuses_bad_parameters(kwargs):
    with pytest.raises(ValueError):
        AdaptiveRbf(2, 2, **kwargs)


def test_reset_refuses_wrong_shape_or_non_finite_weights():
    net = AdaptiveRbf(2, 2, gain=1.0, sigma=0.1)
    with pytest.raises(ValueError):
        net.reset(np.zeros((10, 2)))
    with pytest.raises(ValueError):
        net.reset(np.full((11, 2), np.nan))
