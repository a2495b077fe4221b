"""Unit tests of the log-type barrier Lyapunov terms (cja2018 §4.3)."""

import numpy as np
import pytest

from autopilot.control.blocks.barrier import barrier_margin, barrier_terms


def test_terms_at_zero_error():
    # GIVEN a zero error under a bound of 0.2 rad
    # WHEN the terms are computed
    value, nu, gap, margin = barrier_terms(0.0, 0.2)
    # THEN V = 0, nu = 0, D = k^2 and the margin is k
    assert (value, nu) == (0.0, 0.0)
    assert gap == pytest.approx(0.04, rel=1e-15) and margin == pytest.approx(0.2, rel=1e-15)


@pytest.mark.parametrize("e, k", [(0.1, 0.2), (-0.15, 0.2), (0.9, 1.0), (-1e-3, 0.5)])
def test_terms_match_the_formulas(e, k):
    # GIVEN an error inside the bound WHEN the terms are computed THEN they match the definitions
    value, nu, gap, margin = barrier_terms(e, k)
    assert value == pytest.approx(0.5 * np.log(k**2 / (k**2 - e**2)), rel=1e-12)
    assert nu == pytest.approx(e / (k**2 - e**2), rel=1e-12)
    assert gap == pytest.approx(k**2 - e**2, rel=1e-12)
    assert margin == pytest.approx(k - abs(e), rel=1e-12)


def test_nu_is_the_gradient_of_v():
    # GIVEN errors across the open interval
    k, h = 0.2, 1e-8
    e = np.linspace(-0.19, 0.19, 39)
    # WHEN nu is compared with dV/de by central difference
    fd = (barrier_terms(e + h, k).value - barrier_terms(e - h, k).value) / (2 * h)
    # THEN they agree
    np.testing.assert_allclose(barrier_terms(e, k).nu, fd, rtol=1e-6, atol=1e-9)


def test_lemma_1_inequality_holds():
    # GIVEN random non-zero errors inside random bounds
    rng = np.random.default_rng(7)
    k = rng.uniform(0.01, 5.0, 10000)
    u = rng.uniform(-0.999, 0.999, 10000)
    keep = np.abs(u) > 1e-6
    k, e = k[keep], (k * u)[keep]
    # WHEN V and nu are computed
    value, nu, _, _ = barrier_terms(e, k)
    # THEN ln(k^2/(k^2-e^2)) < e^2/(k^2-e^2), i.e. 2 V < e nu, and V >= 0
    assert np.all(2 * value < e * nu)
    assert np.all(value >= 0.0)


def test_terms_blow_up_as_the_error_approaches_the_bound():
    # GIVEN errors approaching the bound from inside, from both sides
    k = 0.2
    frac = 1 - np.logspace(-1, -12, 12)
    for sign in (1.0, -1.0):
        value, nu, gap, margin = barrier_terms(sign * k * frac, k)
        # THEN V and |nu| grow without bound while D and the margin shrink to 0
        assert np.all(np.diff(value) > 0) and np.all(np.diff(np.abs(nu)) > 0)
        assert value[-1] > 10.0 and abs(nu[-1]) > 1e10
        assert np.all(np.diff(gap) < 0) and gap[-1] < 1e-12
        assert np.all(margin > 0) and margin[-1] < 1e-12
        assert np.all(np.sign(nu) == sign)


@pytest.mark.parametrize("e", [0.2, -0.2, 0.2000001, -1.0, 1e9, np.inf, np.nan])
def test_terms_are_refused_at_and_beyond_the_bound(e):
    # GIVEN an error on or outside the bound (or non-finite) WHEN the terms are asked for
    # THEN a ValueError is raised
    with pytest.raises(ValueError):
        barrier_terms(e, 0.2)


def test_one_violating_channel_refuses_the_whole_batch():
    with pytest.raises(ValueError, match="barrier violated"):
        barrier_terms(np.array([[0.0, 0.1], [0.05, 0.3]]), np.array([0.2, 0.2]))


@pytest.mark.parametrize("k", [0.0, -0.2, np.nan, np.inf])
def test_a_bad_bound_is_refused(k):
    with pytest.raises(ValueError):
        barrier_terms(0.0, k)


@pytest.mark.parametrize("e, k, expected", [(0.1, 0.2, 0.1), (-0.25, 0.2, -0.05), (0.2, 0.2, 0.0)])
def test_margin_never_raises_and_is_negative_when_violated(e, k, expected):
    # GIVEN any error WHEN the margin is asked for THEN it is k - |e|, without raising
    assert barrier_margin(e, k) == pytest.approx(expected, abs=1e-15)


def test_batch_equals_individual_calls_with_per_channel_bounds():
    # GIVEN a (6, 2) batch of flapping errors with bounds (alpha_b, beta_b) = (0.2, 0.3)
    rng = np.random.default_rng(3)
    k = np.array([0.2, 0.3])
    e = rng.uniform(-0.99, 0.99, size=(6, 2)) * k
    # WHEN computed at once and one by one
    batch = barrier_terms(e, k)
    # THEN every entry agrees
    for i in range(6):
        for j in range(2):
            for got, want in zip(batch, barrier_terms(e[i, j], k[j])):
                assert got[i, j] == want
