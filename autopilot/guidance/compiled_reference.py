"""A ``Trajectory``'s reference and bounds evaluated in compiled code, for compiled closed loops
(OURS: plumbing, no math of its own).

The math is ``autopilot.mavlink.signals``' term functions (``TERM_MATH``), compiled here as
they are: a trajectory is packed once into a table of term codes and parameters
(``pack_trajectory``), and ``fill_reference`` evaluates it at one instant into the flat
reference and bounds vectors the compiled controllers read (``autopilot.control.kernels``'
layout), summing each channel's terms in the order ``SignalSum.eval`` does. A test compares it
bit for bit with ``Trajectory.at``.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np

from autopilot.control.base import Bounds, Reference
from autopilot.control.kernels import (N_REF, R_ACC, R_EUL, R_EUL_ACC, R_EUL_RATE, R_POS,
                                       R_VEL, jit)
from autopilot.mavlink.signals import REF_CHANNELS, TERM_MATH, SignalSum

from .reference import Trajectory

N_PARAMS = 4  # the most parameters of a term kind (a sine's)
_CODE = {cls: code for code, (cls, _) in enumerate(TERM_MATH)}
_constant, _sine, _gaussian, _ramp, _square = (jit(f) for _, f in TERM_MATH)


@jit
def _term(code, q, t_s):
    if code == 0:
        return _constant(t_s, q[0])
    if code == 1:
        return _sine(t_s, q[0], q[1], q[2], q[3])
    if code == 2:
        return _gaussian(t_s, q[0], q[1], q[2])
    if code == 3:
        return _ramp(t_s, q[0], q[1])
    return _square(t_s, q[0], q[1], q[2])


@jit
def _signal(codes, params, t_s):
    """``SignalSum.eval`` of one packed signal (codes (T,), -1 past its last term)."""
    y = yd = ydd = 0.0
    for j in range(codes.size):
        if codes[j] < 0:
            break
        a, b, c = _term(codes[j], params[j], t_s)
        y += a
        yd += b
        ydd += c
    return y, yd, ydd


@jit
def fill_reference(codes, params, t_s, ref, bnd):
    """The reference at ``t_s`` into ``ref`` (``N_REF``,) and, if ``bnd`` is not empty, its
    bounds [lo, hi, lo rate, hi rate] into ``bnd`` (4 nb,), from a packed trajectory."""
    for j in range(6):
        y, yd, ydd = _signal(codes[j], params[j], t_s)
        if j < 3:
            ref[R_POS + j], ref[R_VEL + j], ref[R_ACC + j] = y, yd, ydd
        else:
            ref[R_EUL + j - 3], ref[R_EUL_RATE + j - 3], ref[R_EUL_ACC + j - 3] = y, yd, ydd
    if bnd.size == 0:
        return
    nb = (codes.shape[0] - 6) // 2
    for b in range(nb):
        lo, lo_rate, _ = _signal(codes[6 + 2 * b], params[6 + 2 * b], t_s)
        hi, hi_rate, _ = _signal(codes[7 + 2 * b], params[7 + 2 * b], t_s)
        bnd[b], bnd[nb + b], bnd[2 * nb + b], bnd[3 * nb + b] = lo, hi, lo_rate, hi_rate


@jit
def reference_rows(codes, params, t_s, with_bounds):
    """``fill_reference`` at each of the instants ``t_s`` (K,): (K, N_REF) and (K, 4 nb), or
    (K, 0) without ``with_bounds``."""
    nb = (codes.shape[0] - 6) // 2
    refs = np.empty((t_s.size, N_REF))
    bnds = np.empty((t_s.size, 4 * nb if with_bounds else 0))
    for k in range(t_s.size):
        fill_reference(codes, params, t_s[k], refs[k], bnds[k])
    return refs, bnds


def pack_trajectory(traj: Trajectory, n_terms: int | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The trajectory as term codes (S, T) int64 and parameters (S, T, ``N_PARAMS``): rows
    the ``REF_CHANNELS`` (a missing one has no terms), then each bound's lo and hi in
    ``traj.bounds`` order; T the most terms of a signal, or ``n_terms`` (to stack several)."""
    zero = SignalSum(())
    signals = [traj.channels.get(n, zero) for n in REF_CHANNELS]
    for lo, hi in traj.bounds.values():
        signals += [lo, hi]
    t = max([len(s.terms) for s in signals] + [1]) if n_terms is None else n_terms
    codes = np.full((len(signals), t), -1, dtype=np.int64)
    params = np.zeros((len(signals), t, N_PARAMS))
    for i, s in enumerate(signals):
        if len(s.terms) > t:
            raise ValueError(f"a signal has {len(s.terms)} terms, more than {t}")
        for j, term in enumerate(s.terms):
            codes[i, j] = _CODE[type(term)]
            values = [getattr(term, f.name) for f in fields(term)]
            params[i, j, :len(values)] = values
    return codes, params


def pack_trajectories(trajs: list[Trajectory]) -> tuple[np.ndarray, np.ndarray]:
    """Several trajectories with the same bound channels, stacked: (B, S, T) and
    (B, S, T, ``N_PARAMS``)."""
    names = {tuple(tr.bounds) for tr in trajs}
    if len(names) != 1:
        raise ValueError(f"trajectories bound different channels: {sorted(names)}")
    t = max(max([len(s.terms) for s in tr.channels.values()]
                + [len(s.terms) for lh in tr.bounds.values() for s in lh] + [1])
            for tr in trajs)
    packed = [pack_trajectory(tr, t) for tr in trajs]
    return (np.stack([c for c, _ in packed]), np.stack([p for _, p in packed]))


class CompiledTrajectory:
    """A ``Trajectory`` whose ``at`` and ``bounds_at`` run through ``fill_reference`` (one
    compiled call in place of a Python sum per channel): what the vehicle evaluates every
    tick, its bounds and the ALT_ATT attitude reference. Same values as the trajectory's own,
    bit for bit (tested); ``trajectory`` is the one it packs."""

    def __init__(self, trajectory: Trajectory):
        self.trajectory = trajectory
        self.channels, self.bounds = trajectory.channels, trajectory.bounds
        self._codes, self._params = pack_trajectory(trajectory)
        self._names = tuple(trajectory.bounds)

    def _fill(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        ref, bnd = np.empty(N_REF), np.empty(4 * len(self._names))
        fill_reference(self._codes, self._params, float(t_s), ref, bnd)
        return ref, bnd

    def _bounds(self, bnd: np.ndarray) -> Bounds | None:
        nb = len(self._names)
        if nb == 0:
            return None
        return Bounds(names=self._names, lo=bnd[:nb], hi=bnd[nb:2 * nb],
                      lo_rate=bnd[2 * nb:3 * nb], hi_rate=bnd[3 * nb:])

    def at(self, t_s: float) -> Reference:
        """``Trajectory.at``."""
        ref, bnd = self._fill(t_s)
        return Reference(pos_ned_m=ref[R_POS:R_POS + 3], vel_ned_mps=ref[R_VEL:R_VEL + 3],
                         acc_ned_mps2=ref[R_ACC:R_ACC + 3], euler_rad=ref[R_EUL:R_EUL + 3],
                         euler_rate_radps=ref[R_EUL_RATE:R_EUL_RATE + 3],
                         euler_acc_radps2=ref[R_EUL_ACC:R_EUL_ACC + 3],
                         bounds=self._bounds(bnd))

    def bounds_at(self, t_s: float) -> Bounds | None:
        """``Trajectory.bounds_at``."""
        return self._bounds(self._fill(t_s)[1]) if self._names else None
