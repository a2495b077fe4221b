"""First-order command / dynamic-surface (DSC) filter ``dlambda/dt = K (x_in - lambda)``.

Sources: H. Ma, M. Chen, Q. Wu, IEEE/CAA J. Autom. Sinica 2023, filters (22), (27), (42), (47),
(61) (FOUND: first-order filters, diagonal gains K_lambda > 0; spec ``paper-ma2023-spa-sodo.md``
Section 6), and the command filter ``tau_c dx_c/dt = x_d - x_c`` (K = 1/tau_c) that supplies
dx2d/dt and dx3d/dt in R. Li, M. Chen, Q. Wu, Chin. J. Aeronaut. 31(11), 2018 (RECONSTRUCTED
there, spec ``paper-cja2018-flapping-ppc.md`` Section 4.2).  Initialisation at the input on
reset: RECONSTRUCTED (both specs).

Discretisation (implementation choice, documented here): exact exponential (zero-order hold)
with the newest input held over the step just elapsed,
``lambda_k = x_k + (lambda_{k-1} - x_k) exp(-K dt)``, stable and overshoot-free for any K dt.
The returned derivative is the step's exact mean slope,
``lambda_dot_k = (lambda_k - lambda_{k-1}) / dt = (x_k - lambda_{k-1}) (1 - exp(-K dt)) / dt``,
so the output is exactly the integral of the derivative, a ramp of slope s gives
``lambda_dot = s`` in steady state (lag s dt exp(-K dt)/(1 - exp(-K dt)) ~ s/K - s dt/2), and as
K dt -> 0 it tends to the continuous ``K (x_in - lambda)``.

Elementwise; arrays of shape (..., n); the gain is diagonal (scalar or broadcastable to (..., n)).
The compiled controllers' members call ``dsc_filter``: one loop's filters in their state vector,
started at their inputs on the first update after reset, then stepped by ``filter_step_kernel``
(the one copy of that start-or-step loop: both papers' members and their variants use it).
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from autopilot.control.blocks import _validate


@register_jitable
def filter_step_kernel(lam, x_in, gain_per_s, dt_s):
    """(lambda_k, lambda_dot_k) of one exact exponential step, unchecked; scalars or arrays (the
    math of :func:`filter_step`)."""
    lam_dot = (x_in - lam) * (-np.expm1(-gain_per_s * dt_s) / dt_s)
    return lam + dt_s * lam_dot, lam_dot


@register_jitable
def dsc_filter(z, off, x_in, gain_per_s, dt_s, first, lam_dot):
    """The n filters of one loop of a compiled member, their outputs lambda in ``z[off:off + n]``
    (n = ``len(x_in)``, a tuple or a flat view): at the first update after reset they start at
    their inputs with zero derivative (the specs' initialisation), after it each takes
    :func:`filter_step_kernel`'s step under the scalar gain ``gain_per_s``. Writes
    lambda_dot into ``lam_dot`` (n,) and returns the lambda view; unchecked, no allocation."""
    n = len(x_in)
    lam = z[off:off + n]
    for i in range(n):
        if first:
            lam[i], lam_dot[i] = x_in[i], 0.0
        else:
            lam[i], lam_dot[i] = filter_step_kernel(lam[i], x_in[i], gain_per_s, dt_s)
    return lam


def filter_rate(lam, x_in, gain_per_s):
    """Continuous-time filter derivative ``K (x_in - lambda)``.

    Parameters
    ----------
    lam, x_in : array_like, shape (..., n)
        Filter output and input [unit].
    gain_per_s : float or array_like, broadcastable to (..., n)
        Gain K (> 0) [1/s].

    Returns
    -------
    ndarray, shape (..., n)
        d lambda / dt [unit/s].
    """
    return gain_per_s * (np.asarray(x_in, dtype=float) - np.asarray(lam, dtype=float))


def filter_step(lam, x_in, gain_per_s, dt_s):
    """One exact exponential step of the filter (see the module docstring).

    Parameters
    ----------
    lam : array_like, shape (..., n)
        Output at the previous sample [unit].
    x_in : array_like, shape (..., n)
        Input at the new sample, held over the step [unit].
    gain_per_s : float or array_like, broadcastable to (..., n)
        Gain K (> 0, not checked here) [1/s].
    dt_s : float
        Step (> 0, not checked here) [s].

    Returns
    -------
    tuple of ndarray, each of the broadcast shape
        (lambda at the new sample [unit], mean slope over the step [unit/s]).
    """
    return filter_step_kernel(np.asarray(lam, dtype=float), np.asarray(x_in, dtype=float),
                              gain_per_s, dt_s)


class FirstOrderFilter:
    """Stateful first-order command / DSC filter, exact exponential discretisation.

    Parameters
    ----------
    gain_per_s : float or array_like, broadcastable to (..., n)
        Gain K (> 0) [1/s], diagonal (K = 1 / tau_c for a command filter of time constant tau_c).
    """

    def __init__(self, gain_per_s):
        self.gain_per_s = _validate.positive("gain_per_s", gain_per_s)
        self._lam: np.ndarray | None = None
        self._lam_dot: np.ndarray | None = None

    @property
    def output(self) -> np.ndarray:
        """Current output lambda, shape (..., n) (a copy). RuntimeError before :meth:`reset`."""
        return self._state()[0].copy()

    @property
    def rate(self) -> np.ndarray:
        """Derivative returned by the last step (0 after reset), shape (..., n) (a copy)."""
        return self._state()[1].copy()

    def reset(self, x_in0) -> None:
        """Start at the input, lambda = ``x_in0`` (finite, shape (..., n)), with zero derivative."""
        x_in0 = _validate.finite("x_in0", x_in0)
        shape = np.broadcast_shapes(x_in0.shape, self.gain_per_s.shape)
        self._lam = np.broadcast_to(x_in0, shape).copy()
        self._lam_dot = np.zeros(shape)

    def step(self, dt_s: float, x_in) -> tuple[np.ndarray, np.ndarray]:
        """Advance one sample with the new input.

        Parameters
        ----------
        dt_s : float
            Time since the previous sample [s]; finite and > 0.
        x_in : array_like, shape (..., n)
            New input sample (held over the step), the state shape set at reset.

        Returns
        -------
        tuple of ndarray
            (lambda [unit], lambda_dot [unit/s]), copies, shape (..., n).

        Raises
        ------
        ValueError
            On non-finite input, dt_s <= 0 or a shape other than the one set at reset.
        RuntimeError
            Before :meth:`reset`.
        """
        dt_s = float(_validate.positive("dt_s", dt_s))
        lam, _ = self._state()
        x_in = _validate.same_shape("x_in", _validate.finite("x_in", x_in), lam.shape)
        self._lam, self._lam_dot = filter_step(lam, x_in, self.gain_per_s, dt_s)
        return self._lam.copy(), self._lam_dot.copy()

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        if self._lam is None:
            raise RuntimeError("FirstOrderFilter used before reset(x_in0)")
        return self._lam, self._lam_dot
