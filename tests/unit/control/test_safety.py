"""Unit tests of the safety protection algorithm (ma2023 §5) and the RBP baseline (§11)."""

import numpy as np
import pytest

from autopilot.control.blocks.safety import (
    CASE_LOWER,
    CASE_NORMAL,
    CASE_UPPER,
    reactionary_boundary_protection,
    safety_protection,
    safety_protection_from_increments,
)


def _random_channels(rng, n):
    """Random bounds, betas, signals (often far outside) and increments, n channels."""
    x_l = rng.uniform(-20.0, 10.0, n)
    x_u = x_l + rng.uniform(1e-3, 30.0, n)
    beta = 2.0 + rng.exponential(2.0, n) + 1e-9
    width = x_u - x_l
    x_d = x_l + width * rng.uniform(-1.5, 2.5, n)
    incr = {k: width * rng.normal(0.0, 0.5, n) for k in ("incr_d", "incr_l", "incr_u")}
    return x_d, x_l, x_u, beta, incr


def test_output_never_leaves_the_inner_safe_band():
    # GIVEN 200 000 random channels (bounds, beta > 2, signals, increments), seeded
    rng = np.random.default_rng(2023)
    x_d, x_l, x_u, beta, incr = _random_channels(rng, 200_000)
    # WHEN protected in one call
    out = safety_protection_from_increments(x_d, x_l, x_u, beta, **incr)
    # THEN x_s lies in [x_l + sigma, x_u - sigma], sigma = (x_u - x_l) / beta, every case occurs
    np.testing.assert_allclose(out.sigma, (x_u - x_l) / beta, rtol=1e-15)
    tol = 1e-12 * (1 + np.abs(x_u) + np.abs(x_l))
    assert np.all(out.x_s >= x_l + out.sigma - tol)
    assert np.all(out.x_s <= x_u - out.sigma + tol)
    assert set(np.unique(out.case)) == {CASE_UPPER, CASE_LOWER, CASE_NORMAL}


def test_normal_case_is_exactly_the_desired_signal_and_only_when_no_violation_is_predicted():
    # GIVEN random channels
    rng = np.random.default_rng(5)
    x_d, x_l, x_u, beta, incr = _random_channels(rng, 50_000)
    # WHEN protected
    out = safety_protection_from_increments(x_d, x_l, x_u, beta, **incr)
    normal = out.case == CASE_NORMAL
    # THEN case 3 gives x_s == x_d bit for bit, and it is the case iff both margins are >= 0
    # and x_d is inside the inner band
    np.testing.assert_array_equal(out.x_s[normal], x_d[normal])
    inside = (x_d >= x_l + out.sigma) & (x_d <= x_u - out.sigma)
    np.testing.assert_array_equal(normal, (out.mu_u >= 0) & (out.mu_l >= 0) & inside)


# bounds [-1, 1], beta = 4: sigma = 0.5, inner band [-0.5, 0.5]
CASES = [
    # x_d, incr_d, incr_l, incr_u, expected x_s, expected case
    (0.0, 0.0, 0.0, 0.0, 0.0, CASE_NORMAL),
    (0.5, 0.0, 0.0, 0.0, 0.5, CASE_NORMAL),          # on the inner band edge: still normal
    (0.8, 0.0, 0.0, 0.0, 0.5, CASE_UPPER),           # inside the margin
    (3.0, 0.0, 0.0, 0.0, 0.5, CASE_UPPER),           # beyond the bound
    (-0.8, 0.0, 0.0, 0.0, -0.5, CASE_LOWER),
    (0.3, 0.4, 0.0, 0.0, 0.1, CASE_UPPER),           # x_d predicted to enter the margin
    (0.3, 0.0, 0.0, -0.3, 0.2, CASE_UPPER),          # the upper bound predicted to come down
    (0.45, 0.0, 0.0, 0.5, 0.45, CASE_NORMAL),        # the upper bound predicted to recede
    (0.7, 0.0, 0.0, 0.5, 0.5, CASE_UPPER),           # receding bound: the projection keeps sigma
    (-0.3, -0.4, 0.0, 0.0, -0.1, CASE_LOWER),
    (-0.3, 0.0, 0.4, 0.0, -0.1, CASE_LOWER),         # the lower bound predicted to come up
    (0.0, 0.0, 0.8, -0.8, -0.3, CASE_UPPER),         # both predicted: upper first (Fig. 2 order)
]


@pytest.mark.parametrize("x_d, incr_d, incr_l, incr_u, x_s, case", CASES)
def test_case_table(x_d, incr_d, incr_l, incr_u, x_s, case):
    # GIVEN bounds [-1, 1], beta 4 and the increments WHEN protected THEN x_s and the case match
    out = safety_protection_from_increments(x_d, -1.0, 1.0, 4.0, incr_d=incr_d, incr_l=incr_l,
                                            incr_u=incr_u)
    assert out.x_s == pytest.approx(x_s, abs=1e-15)
    assert out.case == case
    assert out.mu_u == pytest.approx(1.0 + incr_u - x_d - incr_d - 0.5, abs=1e-15)
    assert out.mu_l == pytest.approx(x_d + incr_d + 1.0 - incr_l - 0.5, abs=1e-15)
    assert out.sigma == 0.5


@pytest.mark.parametrize("seed", range(5))
def test_output_is_continuous_as_the_signal_crosses_into_the_margin(seed):
    # GIVEN 200 random bound/increment configurations whose predicted band stays >= 2 sigma wide
    rng = np.random.default_rng(seed)
    _, x_l, x_u, beta, incr = _random_channels(rng, 200)
    width, sigma = x_u - x_l, (x_u - x_l) / beta
    keep = (x_u + incr["incr_u"]) - (x_l + incr["incr_l"]) >= 2 * sigma
    x_l, x_u, beta = x_l[keep], x_u[keep], beta[keep]
    incr = {k: v[keep] for k, v in incr.items()}
    # WHEN x_d sweeps finely from far below to far above the bounds (one row per sample)
    frac = np.linspace(-1.0, 2.0, 6001)[:, None]
    x_d = x_l + width[keep] * frac
    out = safety_protection_from_increments(x_d, x_l, x_u, beta, **incr)
    # THEN x_s never jumps: it moves at most as far as x_d did (Lipschitz 1), through every case
    step = np.abs(np.diff(x_d, axis=0))
    assert np.all(np.abs(np.diff(out.x_s, axis=0)) <= step * (1 + 1e-9) + 1e-12)
    assert {CASE_UPPER, CASE_LOWER, CASE_NORMAL} <= set(np.unique(out.case))


def test_rates_and_lookahead_give_the_increments():
    # GIVEN rates and a look-ahead
    rng = np.random.default_rng(9)
    x_d, x_l, x_u, beta, _ = _random_channels(rng, 1000)
    rates = rng.normal(size=(3, 1000))
    # WHEN protected with rates THEN it equals the SPA with increments rate * dt_x
    got = safety_protection(x_d, x_l, x_u, beta, rate_d=rates[0], rate_l=rates[1],
                            rate_u=rates[2], lookahead_s=0.1)
    want = safety_protection_from_increments(x_d, x_l, x_u, beta, incr_d=0.1 * rates[0],
                                             incr_l=0.1 * rates[1], incr_u=0.1 * rates[2])
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)
    # AND a zero look-ahead ignores the rates
    no_pred = safety_protection(x_d, x_l, x_u, beta, rate_d=rates[0], lookahead_s=0.0)
    np.testing.assert_array_equal(no_pred.x_s, safety_protection(x_d, x_l, x_u, beta).x_s)


def test_prediction_triggers_earlier_than_the_margin():
    # GIVEN the cave ceiling scenario: Z_d rising at 1 m/s towards a bound 2 m away, beta 4
    x_l, x_u, beta = 0.0, 8.0, 4.0                      # sigma = 2, inner band [2, 6]
    x_d = np.array([5.5])
    # WHEN protected without and with a 1 s look-ahead
    plain = safety_protection(x_d, x_l, x_u, beta, rate_d=1.0, lookahead_s=0.0)
    pred = safety_protection(x_d, x_l, x_u, beta, rate_d=1.0, lookahead_s=1.0)
    # THEN only the predictive SPA acts, shifting x_s down by the predicted intrusion
    assert plain.case[0] == CASE_NORMAL and plain.x_s[0] == 5.5
    assert pred.case[0] == CASE_UPPER and pred.x_s[0] == pytest.approx(5.0)


def test_batch_equals_individual_calls():
    # GIVEN a (4, 3) batch with per-channel betas
    rng = np.random.default_rng(10)
    x_d, x_l, x_u, _, incr = _random_channels(rng, 12)
    x_d, x_l, x_u = x_d.reshape(4, 3), x_l.reshape(4, 3), x_u.reshape(4, 3)
    incr = {k: v.reshape(4, 3) for k, v in incr.items()}
    beta = np.array([3.0, 4.0, 6.0])
    # WHEN protected at once and one by one
    batch = safety_protection_from_increments(x_d, x_l, x_u, beta, **incr)
    # THEN every field agrees, with the batch shape
    for i in range(4):
        for j in range(3):
            single = safety_protection_from_increments(
                x_d[i, j], x_l[i, j], x_u[i, j], beta[j],
                **{k: v[i, j] for k, v in incr.items()})
            for got, want in zip(batch, single):
                assert got.shape == (4, 3) and got[i, j] == want


@pytest.mark.parametrize("kwargs", [
    dict(beta=2.0), dict(beta=1.5), dict(beta=np.nan), dict(beta=[4.0, 2.0]),
    dict(x_l=1.0), dict(x_l=2.0), dict(x_u=np.inf), dict(x_d=np.nan),
    dict(lookahead_s=-0.1), dict(rate_u=np.nan, lookahead_s=0.1),
])
def test_bad_inputs_are_refused(kwargs):
    # GIVEN valid arguments with one made invalid WHEN protected THEN a ValueError is raised
    args = dict(x_d=np.array([0.0, 0.1]), x_l=-1.0, x_u=1.0, beta=4.0) | kwargs
    with pytest.raises(ValueError):
        safety_protection(**args)


@pytest.mark.parametrize("x_d, expected", [
    (0.0, 0.0), (0.8, 0.8), (0.95, 0.9), (5.0, 0.9), (-0.95, -0.9), (-1e4, -0.9), (0.9, 0.9),
])
def test_rbp_clips_into_the_buffered_bounds(x_d, expected):
    # GIVEN bounds [-1, 1] and buffer 0.1 WHEN protected reactively THEN x_d is clipped to +-0.9
    got = reactionary_boundary_protection(x_d, -1.0, 1.0, 0.1)
    assert got == pytest.approx(expected, abs=1e-15)


def test_rbp_batch_and_validation():
    x_d = np.array([[-2.0, 0.0, 2.0]])
    np.testing.assert_allclose(reactionary_boundary_protection(x_d, [-1.0, -1.0, 0.0], 1.0, 0.25),
                               [[-0.75, 0.0, 0.75]])
    for args in [(0.0, 1.0, -1.0, 0.1), (0.0, -1.0, 1.0, -0.1), (0.0, -1.0, 1.0, 1.1),
                 (np.nan, -1.0, 1.0, 0.1)]:
        with pytest.raises(ValueError):
            reactionary_boundary_protection(*args)
