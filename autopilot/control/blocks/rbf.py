"""Gaussian RBF network ``W^T S(Z)`` and its sigma-modification adaptation law.

Source: R. Li, M. Chen, Q. Wu, "Robust control for an unmanned helicopter with constrained
flapping dynamics", Chin. J. Aeronaut. 31(11), 2018, NN weight laws (33), (34), (44), as
reconstructed in ``spec/paper-cja2018-flapping-ppc.md`` Sections 4.2-4.4.

* Basis ``S_j(Z) = exp(-||Z - c_j||^2 / b_w^2)``, N = 11 nodes, centres on the diagonal
  ``c_j = cbar_j [1, ..., 1]`` with cbar_j evenly spaced on [-2, 2], width b_w = 2, W(0) = 0:
  RECONSTRUCTED (typical of the group's papers).
* ``dW/dt = Gamma (S e^T - sigma W)``: FOUND (sigma-modification, Eqs. 33-34, 44); ``e`` is the
  loop error (e_Vr, e_pq) or, in the BLF loop, ``nu`` of :mod:`barrier`.
* Discretisation (OURS, ``blocks.discretise``): one step from a sample to the next integrates the
  leakage ``-Gamma sigma W`` exactly and holds the drive ``Gamma S e^T`` at its trapezoid mean over
  the step (its values at the two samples), ``sigma_modification_step_kernel``; the compiled 2018
  controller and :class:`AdaptiveRbf` both use it. Stable for any dt, and the weights stay
  inside max(|W0|, max|S e| / sigma) (a convex combination of W and S e / sigma each step).

Shapes: inputs Z (..., q), basis S (..., N), weights W (..., N, m), errors and outputs (..., m).
A diagonal Gamma is the array ``gamma[:, None]`` (shape (N, 1)); a scalar is Gamma = gain I.

Compiled controllers call the jit-callable kernels: ``rbf_node_kernel`` and
``sigma_modification_step_kernel`` are the elementwise math the public functions and
:class:`AdaptiveRbf` use too (``sigma_modification_kernel`` is the law's continuous-time rate);
``rbf_basis_into`` and ``rbf_output_into`` are the loop forms (one member, into given buffers) of
the squared distance and of ``W^T S``, which the numpy functions write as einsum (a unit test
compares both to 1e-12); ``weight_norm_kernel`` is the weights' norm the members report.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from autopilot.control.blocks import _validate
from autopilot.control.blocks.discretise import zoh1_coefficients


@register_jitable
def rbf_node_kernel(dist2, width):
    """``exp(-||Z - c_j||^2 / b_w^2)`` from the squared distance, unchecked; scalars or arrays."""
    return np.exp(-dist2 / width**2)


@register_jitable
def sigma_modification_kernel(weights, basis, error, gain, sigma):
    """``Gamma (S_j e_m - sigma W_jm)``, elementwise, unchecked; scalars or broadcast arrays."""
    return gain * (basis * error - sigma * weights)


@register_jitable
def sigma_modification_step_kernel(weights, drive0, drive1, gain, coef):
    """W at the end of a step of ``dW/dt = Gamma (S e^T - sigma W)``: the leakage integrated
    exactly and the drive ``S e^T`` held at its step mean, the average of its values ``drive0``
    at the start and ``drive1`` at the end (``blocks.discretise``); ``coef`` =
    ``zoh1_coefficients_kernel(Gamma sigma, dt_s)``. Elementwise, unchecked."""
    return coef[0] * weights + coef[1] * gain * (0.5 * (drive0 + drive1))


@register_jitable
def rbf_basis_into(z, centres, width, out):
    """S(z) of one member into ``out`` (N,), for z (q,) and centres (N, q); the loop form of
    :func:`rbf_basis` (unchecked, no overflow guard needed for finite z)."""
    for j in range(centres.shape[0]):
        dist2 = 0.0
        for i in range(centres.shape[1]):
            d = z[i] - centres[j, i]
            dist2 += d * d
        out[j] = rbf_node_kernel(dist2, width)


@register_jitable
def rbf_output_into(weights, basis, out):
    """W^T S of one member into ``out`` (m,), for W (N, m), S (N,); the loop form of
    :func:`rbf_output`."""
    for m in range(weights.shape[1]):
        acc = 0.0
        for j in range(weights.shape[0]):
            acc += weights[j, m] * basis[j]
        out[m] = acc


@register_jitable
def weight_norm_kernel(weights):
    """The Frobenius norm ``||W||`` of one network's weights W (N, m) (the compiled members'
    ``nn_norm_*`` diagnostics), summed over the nodes, then the outputs."""
    norm2 = 0.0
    for j in range(weights.shape[0]):
        for m in range(weights.shape[1]):
            norm2 += weights[j, m] * weights[j, m]
    return np.sqrt(norm2)


def diagonal_centres(n_nodes: int = 11, n_inputs: int = 1, lo: float = -2.0, hi: float = 2.0):
    """Centres ``c_j = cbar_j [1, ..., 1]`` with ``cbar_j`` evenly spaced on [lo, hi].

    Parameters
    ----------
    n_nodes : int
        Number of nodes N (>= 1; a single node sits at (lo + hi) / 2).
    n_inputs : int
        Input dimension q (>= 1).
    lo, hi : float
        First and last diagonal coordinate (lo < hi) [unit of Z].

    Returns
    -------
    ndarray, shape (N, q)
        Row j is the centre c_j.
    """
    if n_nodes < 1 or n_inputs < 1:
        raise ValueError(f"need n_nodes >= 1 and n_inputs >= 1, got {n_nodes}, {n_inputs}")
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(f"need finite lo < hi, got {lo!r}, {hi!r}")
    cbar = np.linspace(lo, hi, n_nodes) if n_nodes > 1 else np.array([0.5 * (lo + hi)])
    return np.repeat(cbar[:, None], n_inputs, axis=1)


def rbf_basis(z, centres, width=2.0):
    """Gaussian basis vector ``S_j(Z) = exp(-||Z - c_j||^2 / b_w^2)``.

    Parameters
    ----------
    z : array_like, shape (..., q)
        Network input [unit of the centres].
    centres : array_like, shape (N, q)
        Node centres, e.g. from :func:`diagonal_centres`.
    width : float
        Width b_w (> 0) [unit of Z].

    Returns
    -------
    ndarray, shape (..., N)
        Values in [0, 1]; exactly 0.0 far from every centre (no NaN for large finite Z).
    """
    width = _validate.positive("width", width)
    diff = np.asarray(z, dtype=float)[..., None, :] - np.asarray(centres, dtype=float)
    with np.errstate(over="ignore"):  # |Z| ~ 1e200: squared distance -> inf -> basis exactly 0
        dist2 = np.einsum("...jq,...jq->...j", diff, diff)
    return rbf_node_kernel(dist2, width)


def rbf_output(weights, basis):
    """Network output ``W^T S``.

    Parameters
    ----------
    weights : array_like, shape (..., N, m)
        Weight matrix W.
    basis : array_like, shape (..., N)
        Basis vector S from :func:`rbf_basis`.

    Returns
    -------
    ndarray, shape (..., m)
        W^T S; exactly 0 when W = 0 and S is finite.
    """
    weights, basis = np.asarray(weights, dtype=float), np.asarray(basis, dtype=float)
    return np.einsum("...jm,...j->...m", weights, basis)


def sigma_modification_rate(weights, basis, error, gain, sigma):
    """Weight derivative of the sigma-modification law, ``dW/dt = Gamma (S e^T - sigma W)``.

    Parameters
    ----------
    weights : array_like, shape (..., N, m)
        Current weights W.
    basis : array_like, shape (..., N)
        Basis vector S at the current input.
    error : array_like, shape (..., m)
        Error driving the adaptation (loop error, or nu in the BLF loop).
    gain : float or array_like, broadcastable to (..., N, m)
        Gamma (> 0, not checked here), applied elementwise.
    sigma : float or array_like, broadcastable to (..., N, m)
        Leakage sigma (>= 0, not checked here) [1/s per unit gain].

    Returns
    -------
    ndarray, broadcast shape of ``weights`` and ``S e^T``
        dW/dt.
    """
    basis = np.asarray(basis, dtype=float)
    error = np.asarray(error, dtype=float)
    weights = np.asarray(weights, dtype=float)
    return sigma_modification_kernel(weights, basis[..., :, None], error[..., None, :], gain,
                                     sigma)


class AdaptiveRbf:
    """RBF network with weights adapted by the sigma-modification law, stepped exactly in the
    leakage (module docstring).

    Parameters
    ----------
    n_inputs : int
        Input dimension q.
    n_outputs : int
        Output dimension m.
    gain : float or array_like, broadcastable to (N, m)
        Adaptation gain Gamma (> 0).
    sigma : float or array_like, broadcastable to (N, m)
        Leakage sigma (>= 0; 0 is the plain gradient law with no boundedness guarantee).
    n_nodes : int
        Number of nodes N (default 11).
    centre_lo, centre_hi : float
        Diagonal centre span (default -2, 2).
    width : float
        Basis width b_w (default 2).
    batch_shape : tuple of int
        Leading batch axes of the weights, which are ``batch_shape + (N, m)``.
    """

    def __init__(self, n_inputs: int, n_outputs: int, *, gain, sigma, n_nodes: int = 11,
                 centre_lo: float = -2.0, centre_hi: float = 2.0, width: float = 2.0,
                 batch_shape: tuple[int, ...] = ()):
        self.centres = diagonal_centres(n_nodes, n_inputs, centre_lo, centre_hi)
        self.width = float(_validate.positive("width", width))
        self.gain = _validate.positive("gain", gain)
        self.sigma = _validate.nonnegative("sigma", sigma)
        self._shape = tuple(batch_shape) + (n_nodes, n_outputs)
        np.broadcast_shapes(self.gain.shape, self.sigma.shape, self._shape[-2:])
        self._weights = np.zeros(self._shape)

    @property
    def weights(self) -> np.ndarray:
        """Current weights, shape ``batch_shape + (N, m)`` (a copy)."""
        return self._weights.copy()

    def reset(self, weights=None) -> None:
        """Set the weights to zero (the papers' W(0) = 0) or to ``weights`` (finite, same shape)."""
        if weights is None:
            self._weights = np.zeros(self._shape)
        else:
            w = _validate.finite("weights", weights)
            self._weights = _validate.same_shape("weights", w, self._shape).copy()

    def basis(self, z) -> np.ndarray:
        """Basis vector S(z), shape (..., N), for an input z of shape (..., q)."""
        return rbf_basis(z, self.centres, self.width)

    def output(self, z) -> np.ndarray:
        """Network output ``W^T S(z)``, shape (..., m), for z of shape (..., q)."""
        return rbf_output(self._weights, self.basis(z))

    def step(self, dt_s: float, z0, error0, z1, error1) -> None:
        """Advance the weights from the sample t0 to the sample t1 = t0 + dt_s.

        Parameters
        ----------
        dt_s : float
            Step [s]; finite and > 0.
        z0, z1 : array_like, shape ``batch_shape + (q,)``
            Network input at t0 and at t1.
        error0, error1 : array_like, shape ``batch_shape + (m,)``
            Adaptation error at t0 and at t1.

        Raises
        ------
        ValueError
            On a non-finite or non-positive ``dt_s``, non-finite inputs or errors, or shapes
            that would change the weight shape.
        """
        dt_s = float(_validate.positive("dt_s", dt_s))
        drives = []
        for zn, en, z, e in (("z0", "error0", z0, error0), ("z1", "error1", z1, error1)):
            basis = self.basis(_validate.finite(zn, z))
            e = _validate.finite(en, e)
            drives.append(basis[..., :, None] * e[..., None, :])  # S e^T
        phi, gamma0 = zoh1_coefficients(np.broadcast_to(self.gain * self.sigma, self._shape[-2:]),
                                        dt_s)
        w = sigma_modification_step_kernel(self._weights, drives[0], drives[1], self.gain,
                                           (phi, gamma0))
        self._weights = _validate.same_shape("W", np.asarray(w, dtype=float), self._shape)
