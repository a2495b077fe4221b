"""Prescribed-performance bound and the symmetric error transformation.

Source: R. Li, M. Chen, Q. Wu, "Robust control for an unmanned helicopter with constrained
flapping dynamics", Chin. J. Aeronaut. 31(11), 2018, loop 1 (the input of virtual law (22)),
as reconstructed in ``spec/paper-cja2018-flapping-ppc.md`` Section 4.1.

* Performance function ``rho(t) = (rho0 - rho_inf) exp(-l t) + rho_inf``: FOUND (paper text),
  with the paper's values rho0 = 15, rho_inf = 1, l = 1.
* Error transformation ``e = rho tanh(varpi)``, i.e. ``varpi = atanh(e / rho)``, its factor
  ``r = 1 / (rho (1 - e^2 / rho^2))`` and ``dvarpi/dt = r (de/dt - e drho/dt / rho)``:
  RECONSTRUCTED (standard symmetric form; only the symbol varpi is FOUND).
* Clip of ``e / rho`` to ``+-(1 - 1e-6)`` before ``atanh``: RECONSTRUCTED implementation guard;
  here it is reported (``clipped``) so the caller can flag a lost performance bound.

All functions are elementwise and broadcast, so arrays of shape (..., n) (batch axes first,
one column per channel) work unchanged.  ``e`` and ``rho`` share one unit (m or rad).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable

from autopilot.control.blocks import _validate

RATIO_CLIP = 1.0 - 1e-6
"""Largest |e / rho| passed to atanh; beyond it the ratio is clipped and ``clipped`` is True."""


@register_jitable
def performance_bound_kernel(t_s, rho0, rho_inf, decay_per_s):
    """(rho, rho_dot) of the performance function, unchecked; scalars or arrays (the math of
    :func:`performance_bound`)."""
    excess = (rho0 - rho_inf) * np.exp(-decay_per_s * t_s)
    return excess + rho_inf, -decay_per_s * excess


@register_jitable
def transform_error_kernel(e, rho):
    """(varpi, r, clipped) of the error transformation, unchecked (rho > 0); scalars or arrays
    (the math of :func:`transform_error`)."""
    ratio = e / rho
    clipped = np.abs(ratio) > RATIO_CLIP
    ratio = np.minimum(np.maximum(ratio, -RATIO_CLIP), RATIO_CLIP)
    return np.arctanh(ratio), 1.0 / (rho * (1.0 - ratio) * (1.0 + ratio)), clipped


class PerformanceBound(NamedTuple):
    """Value and time derivative of the performance function."""

    rho: np.ndarray
    """Bound, same unit as the error, shape of the broadcast inputs."""
    rho_dot: np.ndarray
    """d rho / dt, unit of the error per second (<= 0: the bound shrinks)."""


class ErrorTransform(NamedTuple):
    """Transformed error and the factor of its derivative."""

    varpi: np.ndarray
    """atanh(e / rho) of the clipped ratio, dimensionless."""
    r: np.ndarray
    """1 / (rho (1 - (e/rho)^2)) of the clipped ratio, 1 / unit of the error; > 0."""
    clipped: np.ndarray
    """bool, True where |e / rho| > RATIO_CLIP and the clip acted (varpi is then not exact)."""


def performance_bound(t_s, rho0, rho_inf, decay_per_s) -> PerformanceBound:
    """Exponentially decaying prescribed-performance bound.

    Parameters
    ----------
    t_s : float or array_like, shape (...)
        Time since the bound started [s].
    rho0 : float or array_like, shape (..., n) or (n,)
        Initial bound rho(0) [unit of e]; must satisfy rho0 >= rho_inf.
    rho_inf : float or array_like, broadcastable with ``rho0``
        Final bound [unit of e]; > 0.
    decay_per_s : float or array_like, broadcastable with ``rho0``
        Decay rate l [1/s]; >= 0 (0 gives a constant bound).

    Returns
    -------
    PerformanceBound
        ``rho = (rho0 - rho_inf) exp(-l t) + rho_inf`` and
        ``rho_dot = -l (rho0 - rho_inf) exp(-l t)``, broadcast to the common shape of the inputs
        (``t_s`` broadcasts against the channel axis, so pass ``t_s[..., None]`` for a time
        vector against n channels).

    Raises
    ------
    ValueError
        If a parameter is non-finite, ``rho_inf <= 0``, ``rho0 < rho_inf`` or ``decay_per_s < 0``.
    """
    rho0 = _validate.finite("rho0", rho0)
    rho_inf = _validate.positive("rho_inf", rho_inf)
    decay = _validate.nonnegative("decay_per_s", decay_per_s)
    if not np.all(rho0 >= rho_inf):
        raise ValueError("rho0 must be >= rho_inf (the bound may not grow)")
    t_s = _validate.finite("t_s", t_s)
    return PerformanceBound(*performance_bound_kernel(t_s, rho0, rho_inf, decay))


def transform_error(e, rho) -> ErrorTransform:
    """Symmetric prescribed-performance transformation ``varpi = atanh(e / rho)``.

    Parameters
    ----------
    e : array_like, shape (..., n)
        Tracking error [unit of rho]. NaN propagates into ``varpi`` and ``r``.
    rho : array_like, broadcastable with ``e``
        Performance bound (> 0) [same unit].

    Returns
    -------
    ErrorTransform
        ``varpi``, ``r`` and ``clipped``, all of the broadcast shape. For |e| < rho(1 - 1e-6)
        the values are exact; otherwise the ratio is clipped to +-RATIO_CLIP (varpi saturates
        at +-atanh(RATIO_CLIP) ~ +-7.25 and r at ~5e5 / rho) and ``clipped`` is True.

    Raises
    ------
    ValueError
        If ``rho`` is not finite and > 0.
    """
    rho = _validate.positive("rho", rho)
    return ErrorTransform(*transform_error_kernel(np.asarray(e, dtype=float), rho))


def transformed_error_rate(e, e_dot, rho, rho_dot, r):
    """Time derivative of the transformed error, ``dvarpi/dt = r (de/dt - e rho_dot / rho)``.

    Parameters
    ----------
    e, e_dot : array_like, shape (..., n)
        Error [unit] and its time derivative [unit/s].
    rho, rho_dot : array_like, broadcastable
        Bound [unit] (> 0, not checked here) and its time derivative [unit/s].
    r : array_like, broadcastable
        Factor from :func:`transform_error` [1/unit].

    Returns
    -------
    ndarray, broadcast shape
        d varpi / dt [1/s].
    """
    e = np.asarray(e, dtype=float)
    return r * (e_dot - e * rho_dot / rho)


def inside_bound(e, rho) -> np.ndarray:
    """True where the error is strictly inside the bound, ``|e| < rho``.

    Parameters
    ----------
    e : array_like, shape (..., n)
        Tracking error [unit of rho].
    rho : array_like, broadcastable with ``e``
        Performance bound [same unit].

    Returns
    -------
    ndarray of bool, broadcast shape
        False on the bound, outside it, and for NaN.
    """
    return np.abs(np.asarray(e, dtype=float)) < rho
