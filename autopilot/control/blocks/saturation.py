"""Smooth saturation ``Tr_l(x) = l tanh(x / l)`` and its slope.

Source: R. Li, M. Chen, Q. Wu, "Robust control for an unmanned helicopter with constrained
flapping dynamics", Chin. J. Aeronaut. 31(11), 2018, Section 2.2 (sat() replaced by a tanh
function "Tr"), used in laws (28), (31), (32); spec ``paper-cja2018-flapping-ppc.md`` Section 4.2.
FOUND: a tanh-type function replaces sat().  RECONSTRUCTED: the scaling ``l tanh(x / l)``
(|Tr_l(x)| < l, Tr_l(x) ~ x for |x| << l) and reading the paper's l_pq, l_Vr as the limits.

Elementwise on arrays of any shape (..., n); ``limit`` broadcasts (one limit per channel).
The math is written once, in the unchecked kernels ``*_kernel`` (jit-callable from compiled
controllers, numpy-callable on arrays); the public functions check their arguments and call them.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from autopilot.control.blocks import _validate


@register_jitable
def smooth_saturation_kernel(x, limit):
    """``l tanh(x / l)``, unchecked (``limit`` > 0); scalars or arrays."""
    return limit * np.tanh(x / limit)


@register_jitable
def smooth_saturation_slope_kernel(x, limit):
    """``1 - tanh(x / l)^2``, unchecked (``limit`` > 0); scalars or arrays."""
    th = np.tanh(x / limit)
    return 1.0 - th * th


def smooth_saturation(x, limit):
    """Smooth saturation ``l tanh(x / l)``.

    Parameters
    ----------
    x : array_like, shape (..., n)
        Signal [any unit].
    limit : float or array_like, broadcastable with ``x``
        Saturation level l [same unit]; finite and > 0.

    Returns
    -------
    ndarray, broadcast shape
        Saturated signal, strictly inside (-l, l) for finite x ([-l, l] in floating point).

    Raises
    ------
    ValueError
        If ``limit`` is not finite and > 0.
    """
    limit = _validate.positive("limit", limit)
    return smooth_saturation_kernel(np.asarray(x, dtype=float), limit)


def smooth_saturation_slope(x, limit):
    """Derivative of the smooth saturation, ``d Tr_l / dx = 1 - tanh(x / l)^2`` in (0, 1].

    Parameters
    ----------
    x : array_like, shape (..., n)
        Signal [any unit].
    limit : float or array_like, broadcastable with ``x``
        Saturation level l [same unit]; finite and > 0.

    Returns
    -------
    ndarray, broadcast shape
        Slope in (0, 1] (rounds to 0 far out), dimensionless; 1 at x = 0.

    Raises
    ------
    ValueError
        If ``limit`` is not finite and > 0.
    """
    limit = _validate.positive("limit", limit)
    return smooth_saturation_slope_kernel(np.asarray(x, dtype=float), limit)
