"""Exact discretisation of the linear parts of the observers and weight laws (OURS: a choice).

The papers' disturbance observers (R. Li, M. Chen, Q. Wu, Chin. J. Aeronaut. 31(11), 2018,
observers (35), (36), (45); H. Ma, M. Chen, Q. Wu, IEEE/CAA J. Autom. Sinica 2023, SODOs (31),
(51), (65)) and sigma-modification weight laws (2018, laws (33), (34), (44)) are continuous-time
laws, and both specs' reference simulations integrate them inside the plant's RK4 step. A
controller that runs once per control period has to choose how to step them; this module is the
choice, shared by every observer and weight law (the Python block classes and the compiled
controllers call the same kernels). Each law is linear in its own state::

    dy/dt = A y + g(t)          A: the observer gains or the leakage, constant

and is stepped from one control sample to the next as

    y_{k+1} = Phi y_k + Gamma0 g_bar,   Phi = exp(A T),   Gamma0 = int_0^T exp(A s) ds,

with g_bar the mean of the driving term over the elapsed period: the homogeneous part is exact
(stable and overshoot-free for any gain x T, the observers' poles kept wherever they sit), and
the driving term is held at its step mean, which the caller forms from the samples at the two
ends of the period. For the observers the driving term is the lumped disturbance
``m = dx/dt - f_nom``; its step mean is ``(x_{k+1} - x_k) / T`` (exact) minus the trapezoid mean of
f_nom, whose end value is the nominal dynamics at the new measured state under the command just
held (the controller's own), so nothing is extrapolated. For the weight laws it is the trapezoid
mean of ``Gamma S e^T``.

Why this and not a higher-order step of the original form: the observers' state (zeta, xi) is
driven by x and f_nom separately, both of which change fast within a period when the inputs
spike (the cyclic spikes at the 2023 SPA's case switches); explicit Euler held their start values
and biased the estimate by about (T/2) d f_nom/dt, which at 250 Hz gave 7-14 % rms error in the
2023 SODO-2/3 against the spec's 0.16-0.27 % (spec ``paper-ma2023-spa-sodo.md`` section 12). In
the estimate's own coordinates the driving term is the lumped disturbance, which is smooth (the
papers' Assumption 2: bounded derivative) even when x and f_nom are not, so holding its exact
step mean leaves an error of order T^2 times the disturbance's rate, and the f_nom spikes enter
only through the trapezoid rule. A fixed-step Runge-Kutta step would need f_nom inside the
period, which a sampled controller does not have.

Kernels: ``zoh1`` is the scalar ``dy/dt = -a y + g`` (a >= 0), ``zoh2`` any 2x2 ``A`` (row-major
4-tuples); ``*_coefficients_kernel`` gives (Phi, Gamma0) for a gain and a step, computed once per
step and used for every channel with that gain; ``zoh2_step_kernel`` applies them elementwise.
All jit-callable. ``zoh1_coefficients`` and ``zoh2_coefficients`` apply the kernels elementwise to
numpy gain arrays (the block classes' per-channel gains).
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

_SERIES_Z = 0.5  # |a T| (scalar) or ||A h||_1 (2x2) below which the Taylor series are used
_SERIES_TERMS = 18  # 0.5^18 / 18! ~ 6e-22: the series are exact to rounding
_SERIES_TOL = 1e-18  # a term this small no longer changes a sum of order 1


@register_jitable
def zoh1_coefficients_kernel(a_ps, dt_s):
    """(Phi, Gamma0) of ``dy/dt = -a y + g`` over ``dt_s``: ``exp(-a T)`` and
    ``int_0^T exp(-a s) ds``; a >= 0 [1/s] (a = 0: pure integration, (1, T))."""
    z = -a_ps * dt_s
    if abs(z) < _SERIES_Z:  # phi_1(z) = sum z^n / (n + 1)!: no cancellation near z = 0
        phi1, term = 0.0, 1.0
        for n in range(_SERIES_TERMS):
            phi1 += term
            term *= z / (n + 2)
            if abs(term) < _SERIES_TOL:  # the rest is below rounding (phi1 >= 0.7 here)
                break
        return np.exp(z), dt_s * phi1
    em1 = np.expm1(z)
    return np.exp(z), dt_s * em1 / z


@register_jitable
def _mat2(a, b):
    """Row-major 2x2 product a b."""
    return (a[0] * b[0] + a[1] * b[2], a[0] * b[1] + a[1] * b[3],
            a[2] * b[0] + a[3] * b[2], a[2] * b[1] + a[3] * b[3])


@register_jitable
def zoh2_coefficients_kernel(a11, a12, a21, a22, dt_s):
    """(Phi, Gamma0), each a row-major 4-tuple, of ``dy/dt = A y + g`` over ``dt_s``:
    ``exp(A T)`` and ``int_0^T exp(A s) ds``, for any 2x2 A. Taylor series on a step
    ``h = T / 2^s`` with ``||A h||_1 <= 1/2`` (exact to rounding, no cancellation), then s
    doublings ``Gamma0 <- (I + Phi) Gamma0``, ``Phi <- Phi^2``."""
    norm = max(abs(a11) + abs(a21), abs(a12) + abs(a22))
    h, doublings = dt_s, 0
    while norm * h > _SERIES_Z and doublings < 60:
        h *= 0.5
        doublings += 1
    ah = (a11 * h, a12 * h, a21 * h, a22 * h)
    power = (1.0, 0.0, 0.0, 1.0)  # (A h)^n / n!
    phi = (0.0, 0.0, 0.0, 0.0)
    s0 = (0.0, 0.0, 0.0, 0.0)  # sum (A h)^n / (n + 1)!
    for n in range(_SERIES_TERMS):
        c = 1.0 / (n + 1)
        phi = (phi[0] + power[0], phi[1] + power[1], phi[2] + power[2], phi[3] + power[3])
        s0 = (s0[0] + c * power[0], s0[1] + c * power[1], s0[2] + c * power[2],
              s0[3] + c * power[3])
        power = _mat2(power, ah)
        power = (power[0] * c, power[1] * c, power[2] * c, power[3] * c)
        if max(abs(power[0]) + abs(power[2]), abs(power[1]) + abs(power[3])) < _SERIES_TOL:
            break  # the rest is below rounding (the sums' norms are >= 0.5 here)
    gamma0 = (h * s0[0], h * s0[1], h * s0[2], h * s0[3])
    for _ in range(doublings):  # int_0^2h = (I + Phi(h)) int_0^h; Phi(2h) = Phi(h)^2
        gamma0 = _mat2((1.0 + phi[0], phi[1], phi[2], 1.0 + phi[3]), gamma0)
        phi = _mat2(phi, phi)
    return phi, gamma0


@register_jitable
def zoh2_step_kernel(y1, y2, g1, g2, phi, gamma0):
    """(y1, y2) at the end of the step, ``Phi y + Gamma0 g``, with g the driving term's step
    mean; scalars or arrays, elementwise."""
    return (phi[0] * y1 + phi[1] * y2 + gamma0[0] * g1 + gamma0[1] * g2,
            phi[2] * y1 + phi[3] * y2 + gamma0[2] * g1 + gamma0[3] * g2)


def zoh1_coefficients(a_ps, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`zoh1_coefficients_kernel` elementwise over an array of ``a`` (same shape out)."""
    a = np.asarray(a_ps, dtype=float)
    phi, gamma0 = np.empty(a.shape), np.empty(a.shape)
    for idx in np.ndindex(a.shape):
        phi[idx], gamma0[idx] = zoh1_coefficients_kernel(float(a[idx]), float(dt_s))
    return phi, gamma0


def zoh2_coefficients(a11, a12, a21, a22, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`zoh2_coefficients_kernel` elementwise over broadcast arrays of the entries of A:
    (Phi, Gamma0), each of shape ``(4,) + broadcast shape`` (row-major entries first), as
    :func:`zoh2_step_kernel` reads them."""
    entries = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (a11, a12, a21, a22)))
    shape = entries[0].shape
    phi, gamma0 = np.empty((4,) + shape), np.empty((4,) + shape)
    for idx in np.ndindex(shape):
        p, g = zoh2_coefficients_kernel(*(float(e[idx]) for e in entries), float(dt_s))
        for r in range(4):
            phi[(r,) + idx], gamma0[(r,) + idx] = p[r], g[r]
    return phi, gamma0
