"""Disturbance observers: first-order nonlinear DO and second-order SODO with the error term.

For a loop ``dx/dt = f_nom(x, u) + d`` with measured x and known nominal dynamics f_nom
(evaluated with the inputs actually applied), both observers estimate the lumped term d.

First-order nonlinear DO. Source: R. Li, M. Chen, Q. Wu, Chin. J. Aeronaut. 31(11), 2018,
observers (35), (36), (45); spec ``paper-cja2018-flapping-ppc.md`` Section 4.2 (form
RECONSTRUCTED, "standard nonlinear DO of Chen's group")::

    d_hat = xi + Lambda x,        dxi/dt = -Lambda (f_nom + d_hat)
    => d(d_hat)/dt = Lambda (d - d_hat);   reset: xi(0) = -Lambda x(0), so d_hat(0) = 0.

SODO. Source: H. Ma, M. Chen, Q. Wu, IEEE/CAA J. Autom. Sinica 2023, observers (31), (51), (65)
and Remark 6 (an error term e in the observer); spec ``paper-ma2023-spa-sodo.md`` Section 7
(structure FOUND, equations RECONSTRUCTED)::

    d_hat     = zeta1 + kappa1 x,   dzeta1/dt = -kappa1 (f_nom + d_hat) + d_dot_hat + e
    d_dot_hat = zeta2 + kappa2 x,   dzeta2/dt = -kappa2 (f_nom + d_hat)
    => errors obey d(d~)/dt = -kappa1 d~ + d~_dot - e,  d(d~_dot)/dt = -kappa2 d~ + d_ddot,
       poles s^2 + kappa1 s + kappa2; with a constant e the steady d_dot_hat is d_dot - e.

Gains are diagonal: a scalar or an array broadcastable to (..., n), applied elementwise.

Discretisation (OURS, ``blocks.discretise``): in the estimates' own coordinates both observers
are linear systems driven by the lumped disturbance ``m = dx/dt - f_nom``::

    d(d_hat)/dt = -Lambda d_hat + Lambda m                                  (DO)
    d/dt [d_hat; d_dot_hat] = [[-kappa1, 1], [-kappa2, 0]] [d_hat; d_dot_hat]
                              + [kappa1 m + e; kappa2 m]                     (SODO)

and a step from one sample to the next integrates them exactly with m held at its step mean
``(x1 - x0) / T - (f_nom0 + f_nom1) / 2`` (``step_mean_disturbance_kernel``) and e at the value
the caller gives (the compiled 2023 controller gives the step mean of its tracking error). f_nom0
and f_nom1 are the nominal dynamics at the two ends of the step *under the input applied over
it*: at the start, with the command just sent; at the end, at the new measured state, with the
same command. Exact for a constant (or step-averaged) disturbance at any Lambda T, kappa T; for a
smooth disturbance the error is second order in T.

Calling order in a control tick at t1: ``step(dt_s, x0, f_nom0, x1, f_nom1[, e])`` (advances the
state from the last sample t0 to t1) -> ``estimate(x1)`` -> control law -> f_nom at x1 under the
new command, the next step's f_nom0.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from autopilot.control.blocks import _validate
from autopilot.control.blocks.discretise import (zoh1_coefficients, zoh2_coefficients,
                                                 zoh2_coefficients_kernel, zoh2_step_kernel)


# The math, once: unchecked kernels on scalars or arrays (jit-callable from compiled controllers);
# the public functions below convert their arguments and call them.
@register_jitable
def do_estimate_kernel(xi, x, gain):
    """``d_hat = xi + Lambda x`` (see :func:`do_estimate`)."""
    return xi + gain * x


@register_jitable
def do_rate_kernel(xi, x, f_nom, gain):
    """``dxi/dt = -Lambda (f_nom + d_hat)`` (see :func:`do_rate`)."""
    return -gain * (f_nom + do_estimate_kernel(xi, x, gain))


@register_jitable
def sodo_estimates_kernel(zeta1, zeta2, x, kappa1, kappa2):
    """``(zeta1 + kappa1 x, zeta2 + kappa2 x)`` (see :func:`sodo_estimates`)."""
    return zeta1 + kappa1 * x, zeta2 + kappa2 * x


@register_jitable
def sodo_rates_kernel(zeta1, zeta2, x, f_nom, error, kappa1, kappa2):
    """``(dzeta1/dt, dzeta2/dt)`` (see :func:`sodo_rates`)."""
    d_hat, d_dot_hat = sodo_estimates_kernel(zeta1, zeta2, x, kappa1, kappa2)
    innovation = f_nom + d_hat
    return -kappa1 * innovation + d_dot_hat + error, -kappa2 * innovation


@register_jitable
def step_mean_disturbance_kernel(x0, f0, x1, f1, dt_s):
    """The lumped disturbance ``dx/dt - f_nom`` averaged over a step from the samples at its two
    ends: ``(x1 - x0) / dt - (f0 + f1) / 2`` (exact for x, the trapezoid rule for f_nom)."""
    return (x1 - x0) / dt_s - 0.5 * (f0 + f1)


@register_jitable
def do_step_kernel(xi, x0, f0, x1, f1, gain, dt_s, coef):
    """xi at the end of a step (module docstring, "Discretisation"): the estimate's dynamics
    ``d(d_hat)/dt = Lambda (m - d_hat)`` integrated exactly with m held at its step mean;
    ``coef`` = ``zoh1_coefficients_kernel(gain, dt_s)``."""
    m = step_mean_disturbance_kernel(x0, f0, x1, f1, dt_s)
    d_hat = coef[0] * do_estimate_kernel(xi, x0, gain) + coef[1] * gain * m
    return d_hat - gain * x1


@register_jitable
def sodo_coefficients_kernel(kappa1, kappa2, dt_s):
    """``blocks.discretise`` coefficients of the SODO's estimate dynamics, ``A = [[-kappa1, 1],
    [-kappa2, 0]]``, over ``dt_s``."""
    return zoh2_coefficients_kernel(-kappa1, 1.0, -kappa2, 0.0, dt_s)


@register_jitable
def sodo_step_kernel(zeta1, zeta2, x0, f0, x1, f1, error, kappa1, kappa2, dt_s, coef):
    """(zeta1, zeta2) at the end of a step (module docstring, "Discretisation"): the estimates'
    dynamics ``d/dt (d_hat, d_dot_hat) = A (d_hat, d_dot_hat) + (kappa1 m + e, kappa2 m)``
    integrated exactly with m held at its step mean and e at ``error``; ``coef`` =
    ``sodo_coefficients_kernel(kappa1, kappa2, dt_s)``."""
    m = step_mean_disturbance_kernel(x0, f0, x1, f1, dt_s)
    y1, y2 = sodo_estimates_kernel(zeta1, zeta2, x0, kappa1, kappa2)
    y1, y2 = zoh2_step_kernel(y1, y2, kappa1 * m + error, kappa2 * m, coef[0], coef[1])
    return y1 - kappa1 * x1, y2 - kappa2 * x1


def sodo_coefficients(kappa1, kappa2, dt_s: float):
    """:func:`sodo_coefficients_kernel` elementwise over gain arrays: (Phi, Gamma0), each of shape
    ``(4,) + broadcast shape`` (``blocks.discretise.zoh2_coefficients``)."""
    kappa1, kappa2 = np.asarray(kappa1, dtype=float), np.asarray(kappa2, dtype=float)
    return zoh2_coefficients(-kappa1, 1.0, -kappa2, 0.0, dt_s)


def do_estimate(xi, x, gain):
    """First-order DO estimate ``d_hat = xi + Lambda x``.

    Parameters
    ----------
    xi : array_like, shape (..., n)
        Observer state [unit of dx/dt].
    x : array_like, shape (..., n)
        Measured state.
    gain : float or array_like, broadcastable to (..., n)
        Lambda (> 0) [1/s].

    Returns
    -------
    ndarray, shape (..., n)
        d_hat [unit of dx/dt].
    """
    return do_estimate_kernel(np.asarray(xi, dtype=float), np.asarray(x, dtype=float), gain)


def do_rate(xi, x, f_nom, gain):
    """First-order DO state derivative ``dxi/dt = -Lambda (f_nom + d_hat)``.

    Parameters
    ----------
    xi, x : array_like, shape (..., n)
        Observer state and measured state.
    f_nom : array_like, shape (..., n)
        Nominal dynamics f_nom(x, u) with the applied input [unit of dx/dt].
    gain : float or array_like, broadcastable to (..., n)
        Lambda (> 0) [1/s].

    Returns
    -------
    ndarray, shape (..., n)
        dxi/dt.
    """
    return do_rate_kernel(np.asarray(xi, dtype=float), np.asarray(x, dtype=float),
                          np.asarray(f_nom, dtype=float), gain)


def sodo_estimates(zeta1, zeta2, x, kappa1, kappa2):
    """SODO estimates ``d_hat = zeta1 + kappa1 x`` and ``d_dot_hat = zeta2 + kappa2 x``.

    Parameters
    ----------
    zeta1, zeta2 : array_like, shape (..., n)
        Observer states.
    x : array_like, shape (..., n)
        Measured state.
    kappa1, kappa2 : float or array_like, broadcastable to (..., n)
        Observer gains (> 0) [1/s] and [1/s^2].

    Returns
    -------
    tuple of ndarray, each shape (..., n)
        (d_hat [unit of dx/dt], d_dot_hat [unit of dx/dt per s]).
    """
    return sodo_estimates_kernel(np.asarray(zeta1, dtype=float), np.asarray(zeta2, dtype=float),
                                 np.asarray(x, dtype=float), kappa1, kappa2)


def sodo_rates(zeta1, zeta2, x, f_nom, error, kappa1, kappa2):
    """SODO state derivatives (see the module docstring).

    Parameters
    ----------
    zeta1, zeta2, x : array_like, shape (..., n)
        Observer states and measured state.
    f_nom : array_like, shape (..., n)
        Nominal dynamics with the applied input [unit of dx/dt].
    error : array_like, broadcastable to (..., n)
        Tracking error e of the loop (e2, e4 or e5 in the paper); 0 gives the plain SODO.
    kappa1, kappa2 : float or array_like, broadcastable to (..., n)
        Observer gains (> 0).

    Returns
    -------
    tuple of ndarray, each shape (..., n)
        (dzeta1/dt, dzeta2/dt).
    """
    return sodo_rates_kernel(np.asarray(zeta1, dtype=float), np.asarray(zeta2, dtype=float),
                             np.asarray(x, dtype=float), np.asarray(f_nom, dtype=float),
                             np.asarray(error, dtype=float), kappa1, kappa2)


def _coefficient_cache(compute):
    """Memoise the step coefficients per dt (a control loop's dt rarely changes)."""
    cache: dict = {}

    def get(dt_s: float):
        if dt_s not in cache:
            if len(cache) > 8:
                cache.clear()
            cache[dt_s] = compute(dt_s)
        return cache[dt_s]
    return get


def _step_inputs(dt_s, shape, x0, f_nom0, x1, f_nom1):
    """Checked step arguments: dt_s > 0, the samples finite, x0 and x1 of the state's shape
    (f_nom may broadcast to it; the result's shape is checked after the step)."""
    dt_s = float(_validate.positive("dt_s", dt_s))
    x0 = _validate.same_shape("x0", _validate.finite("x0", x0), shape)
    x1 = _validate.same_shape("x1", _validate.finite("x1", x1), shape)
    return dt_s, x0, _validate.finite("f_nom0", f_nom0), x1, _validate.finite("f_nom1", f_nom1)


class DisturbanceObserver:
    """First-order nonlinear disturbance observer, stepped exactly (module docstring).

    Parameters
    ----------
    gain : float or array_like, broadcastable to (..., n)
        Lambda (> 0) [1/s], diagonal.
    """

    def __init__(self, gain):
        self.gain = _validate.positive("gain", gain)
        self._xi: np.ndarray | None = None
        self._coef = _coefficient_cache(lambda dt_s: zoh1_coefficients(self.gain, dt_s))

    @property
    def xi(self) -> np.ndarray:
        """Observer state, shape (..., n) (a copy). Raises RuntimeError before :meth:`reset`."""
        return self._state().copy()

    def reset(self, x0) -> None:
        """Start from a zero estimate at state ``x0`` (shape (..., n), finite): xi = -Lambda x0."""
        x0 = _validate.finite("x0", x0)
        shape = np.broadcast_shapes(x0.shape, self.gain.shape)
        self._xi = np.broadcast_to(-self.gain * x0, shape).copy()

    def estimate(self, x) -> np.ndarray:
        """Disturbance estimate d_hat at the measured state ``x`` (finite, shape set at reset)."""
        xi = self._state()
        x = _validate.same_shape("x", _validate.finite("x", x), xi.shape)
        return do_estimate(xi, x, self.gain)

    def step(self, dt_s: float, x0, f_nom0, x1, f_nom1) -> None:
        """Advance xi from the sample t0 to the sample t1 = t0 + dt_s.

        Parameters
        ----------
        dt_s : float
            Step [s]; finite and > 0.
        x0, x1 : array_like, shape (..., n)
            Measured state at t0 and at t1.
        f_nom0, f_nom1 : array_like, shape (..., n)
            Nominal dynamics at x0 and at x1, both with the input applied over the step.

        Raises
        ------
        ValueError
            On non-finite inputs, dt_s <= 0 or a shape other than the one given at reset.
        RuntimeError
            Before :meth:`reset`.
        """
        xi = self._state()
        dt_s, x0, f0, x1, f1 = _step_inputs(dt_s, xi.shape, x0, f_nom0, x1, f_nom1)
        xi_new = do_step_kernel(xi, x0, f0, x1, f1, self.gain, dt_s, self._coef(dt_s))
        self._xi = _validate.same_shape("xi", np.asarray(xi_new, dtype=float), xi.shape)

    def _state(self) -> np.ndarray:
        if self._xi is None:
            raise RuntimeError("DisturbanceObserver used before reset(x0)")
        return self._xi


class SecondOrderDisturbanceObserver:
    """Second-order disturbance observer (SODO) with the tracking-error term, stepped exactly
    (module docstring).

    Parameters
    ----------
    kappa1 : float or array_like, broadcastable to (..., n)
        Gain of the d estimate (> 0) [1/s], diagonal.
    kappa2 : float or array_like, broadcastable to (..., n)
        Gain of the d_dot estimate (> 0) [1/s^2], diagonal. kappa1 = 2 w, kappa2 = w^2 puts a
        double pole at -w.
    """

    def __init__(self, kappa1, kappa2):
        self.kappa1 = _validate.positive("kappa1", kappa1)
        self.kappa2 = _validate.positive("kappa2", kappa2)
        self._zeta: tuple[np.ndarray, np.ndarray] | None = None
        self._coef = _coefficient_cache(
            lambda dt_s: sodo_coefficients(self.kappa1, self.kappa2, dt_s))

    @property
    def zeta(self) -> tuple[np.ndarray, np.ndarray]:
        """Observer states (zeta1, zeta2), each shape (..., n) (copies)."""
        z1, z2 = self._state()
        return z1.copy(), z2.copy()

    def reset(self, x0) -> None:
        """Start from zero estimates at ``x0``: zeta1 = -kappa1 x0, zeta2 = -kappa2 x0."""
        x0 = _validate.finite("x0", x0)
        shape = np.broadcast_shapes(x0.shape, self.kappa1.shape, self.kappa2.shape)
        self._zeta = (np.broadcast_to(-self.kappa1 * x0, shape).copy(),
                      np.broadcast_to(-self.kappa2 * x0, shape).copy())

    def estimate(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Estimates (d_hat, d_dot_hat) at the measured state ``x`` (finite, shape set at reset)."""
        z1, z2 = self._state()
        x = _validate.same_shape("x", _validate.finite("x", x), z1.shape)
        return sodo_estimates(z1, z2, x, self.kappa1, self.kappa2)

    def step(self, dt_s: float, x0, f_nom0, x1, f_nom1, error=0.0) -> None:
        """Advance (zeta1, zeta2) from the sample t0 to the sample t1 = t0 + dt_s.

        Parameters
        ----------
        dt_s : float
            Step [s]; finite and > 0.
        x0, x1 : array_like, shape (..., n)
            Measured state at t0 and at t1.
        f_nom0, f_nom1 : array_like, shape (..., n)
            Nominal dynamics at x0 and at x1, both with the input applied over the step.
        error : array_like, broadcastable to (..., n)
            Tracking error e of the loop over the step (Remark 6 term), e.g. the mean of its
            values at t0 and t1; default 0.

        Raises
        ------
        ValueError
            On non-finite inputs, dt_s <= 0 or a shape other than the one given at reset.
        RuntimeError
            Before :meth:`reset`.
        """
        z1, z2 = self._state()
        dt_s, x0, f0, x1, f1 = _step_inputs(dt_s, z1.shape, x0, f_nom0, x1, f_nom1)
        error = _validate.finite("error", error)
        z1n, z2n = sodo_step_kernel(z1, z2, x0, f0, x1, f1, error, self.kappa1, self.kappa2,
                                    dt_s, self._coef(dt_s))
        self._zeta = (_validate.same_shape("zeta1", np.asarray(z1n, dtype=float), z1.shape),
                      _validate.same_shape("zeta2", np.asarray(z2n, dtype=float), z2.shape))

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        if self._zeta is None:
            raise RuntimeError("SecondOrderDisturbanceObserver used before reset(x0)")
        return self._zeta
