"""Log-type barrier Lyapunov terms for a symmetric error bound |e| < k.

Source: R. Li, M. Chen, Q. Wu, "Robust control for an unmanned helicopter with constrained
flapping dynamics", Chin. J. Aeronaut. 31(11), 2018, rotor-flapping loop, Eqs. (39)-(45), as
reconstructed in ``spec/paper-cja2018-flapping-ppc.md`` Section 4.3.

* Log-type BLF ``V = 1/2 ln(k^2 / (k^2 - e^2))`` and Lemma 1
  (``ln(k^2/(k^2-e^2)) < e^2/(k^2-e^2)``): FOUND (paper text: a log-type BLF via Lemma 1;
  the bound beta_b = 0.2 rad).
* ``nu = e / (k^2 - e^2)`` (= dV/de) and ``D = k^2 - e^2`` (the factor on the loop-2 coupling term
  of control law (43)): RECONSTRUCTED.

Outside the bound the terms do not exist: :func:`barrier_terms` raises ValueError (it returns no
flag). :func:`barrier_margin` never raises and is the one to log.  Elementwise; arrays of shape
(..., n) with ``k`` broadcastable, one term per channel (the BLF is the sum over channels).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable

from autopilot.control.blocks import _validate


@register_jitable
def barrier_margin_kernel(e, bound):
    """``k - |e|``, unchecked; scalars or arrays (the math of :func:`barrier_margin`)."""
    return bound - np.abs(e)


@register_jitable
def barrier_kernel(e, bound):
    """(value, nu, gap, margin) of the log-type BLF, unchecked (needs |e| < k, k > 0); scalars
    or arrays (the math of :func:`barrier_terms`)."""
    margin = barrier_margin_kernel(e, bound)
    gap = margin * (bound + np.abs(e))
    ratio = e / bound
    return -0.5 * np.log1p(-(ratio * ratio)), e / gap, gap, margin


class BarrierTerms(NamedTuple):
    """Per-channel barrier quantities, each of the broadcast shape of ``e`` and ``k``."""

    value: np.ndarray
    """V = 1/2 ln(k^2 / (k^2 - e^2)) >= 0, dimensionless."""
    nu: np.ndarray
    """nu = e / (k^2 - e^2) = dV/de [1/unit of e]."""
    gap: np.ndarray
    """D = k^2 - e^2 > 0 [unit^2]."""
    margin: np.ndarray
    """k - |e| > 0 [unit]."""


def barrier_margin(e, bound):
    """Distance to the barrier, ``k - |e|`` (negative when violated); never raises.

    Parameters
    ----------
    e : array_like, shape (..., n)
        Constrained error [unit].
    bound : array_like, broadcastable with ``e``
        Barrier k [unit].

    Returns
    -------
    ndarray, broadcast shape
        k - |e| [unit].
    """
    return barrier_margin_kernel(np.asarray(e, dtype=float), np.asarray(bound, dtype=float))


def barrier_terms(e, bound) -> BarrierTerms:
    """Log-type barrier value, gradient, gap and margin for ``|e| < k``.

    Parameters
    ----------
    e : array_like, shape (..., n)
        Constrained error [unit].
    bound : array_like, broadcastable with ``e``
        Barrier k [unit]; > 0.

    Returns
    -------
    BarrierTerms
        value, nu, gap and margin, each of the broadcast shape.

    Raises
    ------
    ValueError
        If ``bound`` is not finite and > 0, if ``e`` is not finite, or if any ``|e| >= k``
        (the message gives the worst margin).
    """
    k = _validate.positive("bound", bound)
    e = _validate.finite("e", e)
    margin = barrier_margin(e, k)
    if not np.all(margin > 0.0):
        raise ValueError(f"barrier violated: |e| >= k (worst margin k - |e| = {margin.min()!r})")
    return BarrierTerms(*barrier_kernel(e, k))
