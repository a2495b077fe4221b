"""Safety protection algorithm (SPA) and the reactionary boundary protection (RBP) baseline.

Source: H. Ma, M. Chen, Q. Wu, "Disturbance Observer-Based Safe Tracking Control for Unmanned
Helicopters With Partial State Constraints and Disturbances", IEEE/CAA J. Autom. Sinica 2023,
SPA with inequality (11), increments (12), margins (13) and the decision order of Fig. 2; spec
``paper-ma2023-spa-sodo.md`` Sections 5 and 11. Structure FOUND, formulas RECONSTRUCTED::

    sigma = (x_u - x_l) / beta,  beta > 2          safety distance (the paper's varsigma_x)
    xbar_u = x_u - sigma,  xbar_l = x_l + sigma    inner safe band, width (1 - 2/beta)(x_u - x_l)
    mu_u = (x_u + dx_u) - (x_d + dx_d) - sigma     predictive margins (13), dx_z = increment
    mu_l = (x_d + dx_d) - (x_l + dx_l) - sigma     over the look-ahead (12): dx_z = xdot_z dt_x
    case 1 (upper): mu_u < 0 or x_d > xbar_u  ->  x_s = x_d + min(mu_u, 0)
    case 2 (lower): else mu_l < 0 or x_d < xbar_l  ->  x_s = x_d - min(mu_l, 0)
    case 3 (normal): otherwise x_s = x_d
    step 6 (projection, RECONSTRUCTED addition): x_s <- clip(x_s, xbar_l, xbar_u)

So x_s always lies in [x_l + sigma, x_u - sigma], equals x_d in case 3 and is continuous in x_d
(Lipschitz 1) whenever the predicted band stays at least 2 sigma wide (mu_u + mu_l >= 0); if the
bounds are predicted to close in faster than that, the upper case wins and x_s may jump when
x_d moves across the upper switching point.

RBP (spec Section 11, RECONSTRUCTED stand-in for the paper's refs [29], [30]): purely reactive
``x_s = clip(x_d, x_l + delta, x_u - delta)`` with a fixed buffer delta, no look-ahead.

All inputs broadcast elementwise: one scalar channel or many, arrays of shape (..., n).
Unconstrained channels need large finite bounds (the paper uses +-1e4 m), not inf.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable

from autopilot.control.blocks import _validate

CASE_UPPER = 1
"""Active case: an upper safety-boundary violation is predicted."""
CASE_LOWER = 2
"""Active case: a lower safety-boundary violation is predicted."""
CASE_NORMAL = 3
"""Active case: normal tracking, x_s = x_d."""


@register_jitable
def spa_kernel(x_d, x_l, x_u, beta, incr_d, incr_l, incr_u):
    """(x_s, case, mu_u, mu_l, sigma) of the SPA, unchecked; scalars (in compiled code) or
    broadcast arrays. The selection is written arithmetically (the cases exclude each other),
    which gives the same values as nested ``where`` and needs no array for one channel."""
    sigma = (x_u - x_l) / beta
    safe_lo, safe_hi = x_l + sigma, x_u - sigma
    mu_u = (x_u + incr_u) - (x_d + incr_d) - sigma
    mu_l = (x_d + incr_d) - (x_l + incr_l) - sigma
    upper = (mu_u < 0.0) | (x_d > safe_hi)
    lower = np.logical_not(upper) & ((mu_l < 0.0) | (x_d < safe_lo))
    x_s = x_d + upper * np.minimum(mu_u, 0.0) - lower * np.minimum(mu_l, 0.0)
    case = CASE_NORMAL - (CASE_NORMAL - CASE_UPPER) * upper - (CASE_NORMAL - CASE_LOWER) * lower
    return np.minimum(np.maximum(x_s, safe_lo), safe_hi), case, mu_u, mu_l, sigma


@register_jitable
def rbp_kernel(x_d, x_l, x_u, buffer):
    """RBP ``clip(x_d, x_l + delta, x_u - delta)``, unchecked; scalars or arrays."""
    return np.minimum(np.maximum(x_d, x_l + buffer), x_u - buffer)


class SafeSignal(NamedTuple):
    """SPA output, every field of the broadcast shape of the inputs."""

    x_s: np.ndarray
    """Safe signal, inside [x_l + sigma, x_u - sigma] [unit of x]."""
    case: np.ndarray
    """int8, CASE_UPPER (1), CASE_LOWER (2) or CASE_NORMAL (3)."""
    mu_u: np.ndarray
    """Predictive upper margin, < 0 when an upper violation is predicted [unit]."""
    mu_l: np.ndarray
    """Predictive lower margin, < 0 when a lower violation is predicted [unit]."""
    sigma: np.ndarray
    """Safety distance (x_u - x_l) / beta [unit]."""


def _bounds(x_l, x_u) -> tuple[np.ndarray, np.ndarray]:
    x_l = _validate.finite("x_l", x_l)
    x_u = _validate.finite("x_u", x_u)
    if not np.all(x_l < x_u):
        raise ValueError(f"need x_l < x_u everywhere; worst x_u - x_l = {np.min(x_u - x_l)!r}")
    return x_l, x_u


def safety_protection_from_increments(x_d, x_l, x_u, beta, *, incr_d=0.0, incr_l=0.0,
                                      incr_u=0.0) -> SafeSignal:
    """SPA with the predicted increments over the look-ahead given directly.

    Parameters
    ----------
    x_d : array_like, shape (..., n)
        Signal to protect (original or virtual desired value) [unit].
    x_l, x_u : array_like, broadcastable with ``x_d``
        Lower and upper constraint at t, x_l < x_u [unit].
    beta : float or array_like, broadcastable
        Design constant, > 2 (sets sigma = (x_u - x_l) / beta).
    incr_d, incr_l, incr_u : array_like, broadcastable
        Predicted increments x_z(t + dt_x) - x_z(t) of x_d, x_l, x_u [unit]; 0 gives the SPA
        without prediction.

    Returns
    -------
    SafeSignal
        x_s, case, mu_u, mu_l, sigma.

    Raises
    ------
    ValueError
        On any non-finite input, beta <= 2, or x_l >= x_u anywhere.
    """
    x_l, x_u = _bounds(x_l, x_u)
    beta = _validate.finite("beta", beta)
    if not np.all(beta > 2.0):
        raise ValueError(f"beta must be > 2, got min {beta.min()!r}")
    x_d = _validate.finite("x_d", x_d)
    incr_d = _validate.finite("incr_d", incr_d)
    incr_l = _validate.finite("incr_l", incr_l)
    incr_u = _validate.finite("incr_u", incr_u)

    x_s, case, mu_u, mu_l, sigma = spa_kernel(x_d, x_l, x_u, beta, incr_d, incr_l, incr_u)
    fields = (x_s, np.asarray(case).astype(np.int8), mu_u, mu_l, sigma)
    shape = np.broadcast_shapes(*(np.shape(f) for f in fields))
    return SafeSignal(*(np.broadcast_to(f, shape).copy() for f in fields))


def safety_protection(x_d, x_l, x_u, beta, *, rate_d=0.0, rate_l=0.0, rate_u=0.0,
                      lookahead_s=0.0) -> SafeSignal:
    """SPA with first-order prediction, increments ``dx_z = xdot_z * lookahead_s``.

    Parameters
    ----------
    x_d : array_like, shape (..., n)
        Signal to protect [unit].
    x_l, x_u : array_like, broadcastable with ``x_d``
        Lower and upper constraint at t, x_l < x_u [unit].
    beta : float or array_like, broadcastable
        Design constant, > 2.
    rate_d, rate_l, rate_u : array_like, broadcastable
        Time derivatives of x_d, x_l, x_u [unit/s]. The spec uses rate_d = 0 for virtual
        (state-dependent) signals: only the bound motion is predicted.
    lookahead_s : float or array_like, broadcastable
        Look-ahead dt_x >= 0 [s] (the spec uses 1.0 for position, 0.1 for attitude, 0.02 for
        flapping).

    Returns
    -------
    SafeSignal
        As :func:`safety_protection_from_increments`.

    Raises
    ------
    ValueError
        On any non-finite input, lookahead_s < 0, beta <= 2, or x_l >= x_u anywhere.
    """
    dt_x = _validate.nonnegative("lookahead_s", lookahead_s)
    return safety_protection_from_increments(
        x_d, x_l, x_u, beta,
        incr_d=_validate.finite("rate_d", rate_d) * dt_x,
        incr_l=_validate.finite("rate_l", rate_l) * dt_x,
        incr_u=_validate.finite("rate_u", rate_u) * dt_x,
    )


def reactionary_boundary_protection(x_d, x_l, x_u, buffer):
    """RBP baseline: clip x_d into [x_l + delta, x_u - delta].

    Parameters
    ----------
    x_d : array_like, shape (..., n)
        Signal to protect [unit].
    x_l, x_u : array_like, broadcastable with ``x_d``
        Lower and upper constraint, x_l < x_u [unit].
    buffer : float or array_like, broadcastable
        Fixed buffer delta >= 0 with 2 delta <= x_u - x_l [unit] (the spec uses 0.25 m for Y, Z,
        0.01 rad for attitude, 0.005 rad for flapping).

    Returns
    -------
    ndarray, broadcast shape
        The clipped signal [unit].

    Raises
    ------
    ValueError
        On non-finite input, delta < 0, x_l >= x_u, or 2 delta > x_u - x_l.
    """
    x_l, x_u = _bounds(x_l, x_u)
    delta = _validate.nonnegative("buffer", buffer)
    if not np.all(2.0 * delta <= x_u - x_l):
        raise ValueError("buffer too large: need 2 * buffer <= x_u - x_l")
    return rbp_kernel(_validate.finite("x_d", x_d), x_l, x_u, delta)
