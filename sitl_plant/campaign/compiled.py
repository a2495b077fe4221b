"""The campaign's batch flown in compiled code: a block of control periods of every member per
call, controller, reference, metrics and loss checks included (OURS: the loop of
``simulate._simulate_python`` moved into numba, no new math).

Each member flies alone through the block, in ``_simulate_python``'s order within a period:
pack the measured state, evaluate its reference (``autopilot.guidance.compiled_reference``,
the trajectory's own term functions), check and update the controller (its compiled member
function, as ``closed_loop``'s compiled loop runs it), stop on a bad command, update the
metrics, step the plant (the plant's compiled RK4 step with the member's own parameters,
limits and disturbance), then stop on a non-finite state, 90 deg roll or pitch, the tilt limit
or the ground in flight. Members are independent, so a batch runs them in parallel threads
(``prange``) and a member's row does not depend on its batch. The metrics update
(``_metrics_update``) is ``simulate.Metrics.update`` for one member, element for element; a
test compares the two paths' rows for equality.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from autopilot.control import kernels as cp
from autopilot.control.kernels import jit
from autopilot.guidance.compiled_reference import fill_reference

from ..closed_loop import (ATTITUDE_LIMIT_RAD, STOP_ATTITUDE, STOP_BAD_COMMAND, STOP_NONE,
                           STOP_NONFINITE, STOP_REFUSED, _pack_state)

STOP_TILT, STOP_GROUND = 5, 6
"""The campaign's own stop reasons (``simulate.LossCheck``), tested after the others."""
PARALLEL_MIN_MEMBERS = 2
"""Smallest batch flown in parallel threads: a member flies a whole block (hundreds of
periods of milliseconds each), so two threads pay off from two members on."""


def metric_layout(nb: int, nr: int, m: int) -> list[tuple[str, int]]:
    """The ``Metrics`` arrays packed side by side in one row per member: (name, width), width
    0 for a scalar per member; ``_metrics_update`` reads its columns in this order."""
    return [("min_margin", nb), ("violated_s_ch", nb), ("violated_s", 0), ("bound_ratio", 0),
            ("sum_sq", nr), ("max_abs", nr), ("n_late", 0), ("settle", nr), ("effort", m),
            ("steps", 0), ("err_rho", 0), ("max_tilt", 0)]


def pack_metrics(acc) -> np.ndarray:
    """The metrics' arrays as one array (B, width) in ``metric_layout`` order."""
    lay = metric_layout(len(acc.bound_names), len(acc.ref_names), len(acc.input_names))
    cols = [getattr(acc, n).reshape(len(acc.steps), -1) for n, _ in lay]
    return np.ascontiguousarray(np.concatenate(cols, axis=1))


def unpack_metrics(acc, packed: np.ndarray) -> None:
    """Write ``packed`` (from ``pack_metrics``, updated) back into the metrics' arrays."""
    lay = metric_layout(len(acc.bound_names), len(acc.ref_names), len(acc.input_names))
    o = 0
    for name, w in lay:
        n = max(w, 1)
        getattr(acc, name)[...] = packed[:, o:o + n].reshape(getattr(acc, name).shape)
        o += n


@jit
def _minimum(a, b):  # np.minimum: NaN if either is NaN
    return a if (a < b or a != a) else b


@jit
def _maximum(a, b):  # np.maximum
    return a if (a > b or a != a) else b


@jit
def _fmax(a, b):  # np.fmax: the other if one is NaN
    if b != b:
        return a
    if a != a:
        return b
    return a if a >= b else b


@jit
def _divide(a, b):  # numpy's a / b: inf or NaN for b == 0 (numba's default would raise)
    if b == 0.0:
        return np.nan if (a == 0.0 or a != a) else math.copysign(np.inf, a) * math.copysign(1.0, b)
    return a / b


@jit
def _metrics_update(t_s, dt, transient_s, xin, ref, bnd, u, d, bidx, ridx, rref, band,
                    u_trim, err_idx, rho_idx, row):
    """``Metrics.update`` of one active member at control instant ``t_s`` (state ``xin``,
    reference ``ref``, bounds ``bnd``, command ``u``, diagnostics ``d``) on its packed row."""
    nb, nr, m = bidx.size, ridx.size, u.size
    o_viol_ch, o_viol, o_ratio = nb, 2 * nb, 2 * nb + 1
    o_sq = 2 * nb + 2
    o_max, o_late = o_sq + nr, o_sq + 2 * nr
    o_settle = o_late + 1
    o_eff = o_settle + nr
    o_steps = o_eff + m
    o_rho, o_tilt = o_steps + 1, o_steps + 2
    if nb:
        any_out = False
        worst = 0.0
        for j in range(nb):
            v = xin[bidx[j]]
            lo, hi = bnd[j], bnd[nb + j]
            margin = _minimum(v - lo, hi - v)
            row[j] = _minimum(row[j], margin)
            out = margin < 0.0
            any_out = any_out or out
            row[o_viol_ch + j] += dt * (1.0 if out else 0.0)
            ratio = _divide(abs(v - 0.5 * (lo + hi)), 0.5 * (hi - lo))
            worst = ratio if j == 0 else _maximum(worst, ratio)
        row[o_viol] += dt * (1.0 if any_out else 0.0)
        row[o_ratio] = _maximum(row[o_ratio], worst)
    if nr:
        late = t_s >= transient_s
        for j in range(nr):
            err = abs(xin[ridx[j]] - ref[rref[j]])
            if late:
                row[o_sq + j] += err * err
                row[o_max + j] = _maximum(row[o_max + j], err)
            if err > band[j]:
                row[o_settle + j] = np.nan
            elif row[o_settle + j] != row[o_settle + j]:
                row[o_settle + j] = t_s
        if late:
            row[o_late] += 1
    for j in range(m):
        e = u[j] - u_trim[j]
        row[o_eff + j] += e * e
    row[o_steps] += 1
    tilt = _maximum(abs(xin[cp.X_EUL]), abs(xin[cp.X_EUL + 1]))
    row[o_tilt] = _maximum(row[o_tilt], tilt)
    if err_idx.size:
        r = 0.0
        for j in range(err_idx.size):
            ratio = _divide(abs(d[err_idx[j]]), d[rho_idx[j]])
            r = ratio if j == 0 else _maximum(r, ratio)
        row[o_rho] = _fmax(row[o_rho], r)


_LOOPS: dict = {}


def compile_campaign_loop(member, check, plant_one):
    """The compiled block of a controller's ``member`` / ``check`` (``cp.Kernels``) and a
    plant's one-helicopter step, once per process: ``fly(n_steps, t0_us, period_us, first,
    clock (t_origin_s, t_prev_s, dt_min_s, dt_max_s), active (B,), x (B, n), u_act (B, m),
    lo, hi, rate (B, m), prec (B,) parameter records, h_s, n_sub, vmap, shared, refs (K, 18),
    bnds (K, 4 nb), codes, params (packed trajectories, one or one per member), dists (K,
    2 n_sub + 1, B, nd), record, aux, z (B, k), n_diag, dt, transient_s, bidx, ridx, rref,
    band, u_trim (B, m), err_idx, rho_idx, loss (max_tilt_rad, hop_m, ground on), ground_d (B,),
    airborne (B,), rows (B, w), x_last (B, n), u_last (B, m), ctrl_nb4) -> (k_stop, why,
    status)``; ``ctrl_nb4`` the bounds the controller reads (4 nb, or 0).

    ``shared``: every member flies ``refs`` / ``bnds`` (one trajectory, evaluated once per
    block), else member ``i`` evaluates its own packed trajectory ``codes[i]``. A member stops
    at its first failure (``why``, ``status`` the controller's refusal, at period ``k_stop``);
    ``x``, ``u_act``, ``z``, ``airborne`` and ``rows`` are updated in place up to there, and
    ``x_last`` / ``u_last`` hold the state after its last step and its last command (for the
    stop's message).

    Over 80 lines because it is one closure: numba compiles ``fly_member`` and ``fly`` over
    the controller's and the plant's kernels, so they are defined where those are in scope;
    the member's loop reads in the Python loop's order (state, reference, check, update,
    metrics, plant step, stop checks)."""
    key = (member, check, plant_one)
    if key in _LOOPS:
        return _LOOPS[key]

    @jit
    def fly_member(i, n_steps, t0_us, period_us, first, clock, x, u_act, lo, hi, rate, p,
                   h_s, n_sub, vmap, shared, refs, bnds, codes, params, dists, record, aux, z,
                   n_diag, dt, transient_s, bidx, ridx, rref, band, u_trim, err_idx, rho_idx,
                   loss, ground_d, airborne, row, x_last, u_last, ctrl_nb4):
        nb4 = (codes.shape[1] - 6) * 2
        inp = np.empty(cp.N_X + cp.N_REF + nb4)
        xin, ref, bnd = inp[:cp.N_X], inp[cp.N_X:cp.N_X + cp.N_REF], inp[cp.N_X + cp.N_REF:]
        d = np.empty(n_diag)
        u = np.empty(u_act.size)
        t_origin_s, t_prev_s, dt_min_s, dt_max_s = clock[0], clock[1], clock[2], clock[3]
        max_tilt_rad, hop_m, ground_on = loss[0], loss[1], loss[2] != 0.0
        cbnd = bnd[:ctrl_nb4]  # the bounds the controller reads (none, or all)
        rec = record[0]
        j = i if codes.shape[0] > 1 else 0
        for k in range(n_steps):
            t_s = (t0_us + k * period_us) * 1e-6
            _pack_state(x, vmap, xin)
            if shared:
                ref[:] = refs[k]
                bnd[:] = bnds[k]
            else:
                fill_reference(codes[j], params[j], t_s, ref, bnd)
            status = check(xin, ref, cbnd, rec, aux)
            if status != cp.STATUS_OK:
                return k, STOP_REFUSED, status
            dt_s = cp.clipped_dt(t_s, t_prev_s, dt_min_s, dt_max_s)
            member(t_s - t_origin_s, dt_s, first, xin, ref, cbnd, rec, aux, z, u, d)
            first = False
            t_prev_s = t_s
            u_last[:] = u
            if not cp.all_finite(u):
                return k, STOP_BAD_COMMAND, status
            _metrics_update(t_s, dt, transient_s, xin, ref, bnd, u, d, bidx, ridx, rref, band,
                            u_trim, err_idx, rho_idx, row)
            x_new, u_new = plant_one(t_s, x, u, u_act, lo, hi, rate, dists[k][:, i, :], p,
                                     h_s, n_sub)
            x_last[:] = x_new
            if not cp.all_finite(x_new):
                return k, STOP_NONFINITE, status
            _pack_state(x_new, vmap, xin)
            tilt = max(abs(xin[cp.X_EUL]), abs(xin[cp.X_EUL + 1]))
            if tilt >= ATTITUDE_LIMIT_RAD:
                return k, STOP_ATTITUDE, status
            if tilt > max_tilt_rad:
                return k, STOP_TILT, status
            if ground_on:
                down = xin[cp.X_POS + 2]
                airborne[0] = airborne[0] or down < ground_d - hop_m
                if airborne[0] and down >= ground_d:
                    return k, STOP_GROUND, status
            x[:] = x_new
            u_act[:] = u_new
        return n_steps, STOP_NONE, cp.STATUS_OK

    def fly(n_steps, t0_us, period_us, first, clock, active, x, u_act, lo, hi, rate, prec,
            h_s, n_sub, vmap, shared, refs, bnds, codes, params, dists, record, aux, z, n_diag,
            dt, transient_s, bidx, ridx, rref, band, u_trim, err_idx, rho_idx, loss, ground_d,
            airborne, rows, x_last, u_last, ctrl_nb4):
        b = x.shape[0]
        k_stop = np.full(b, n_steps, dtype=np.int64)
        why = np.zeros(b, dtype=np.int64)
        status = np.zeros(b, dtype=np.int64)
        for i in numba.prange(b):  # members are independent over the block
            if active[i]:
                k_stop[i], why[i], status[i] = fly_member(
                    np.int64(i), n_steps, t0_us, period_us, first, clock, x[i], u_act[i], lo[i],
                    hi[i], rate[i], prec[i], h_s, n_sub, vmap, shared, refs, bnds, codes, params,
                    dists, record, aux, z[i], n_diag, dt, transient_s, bidx, ridx, rref, band,
                    u_trim[i], err_idx, rho_idx, loss, ground_d[i], airborne[i:i + 1],
                    rows[i], x_last[i], u_last[i], ctrl_nb4)
        return k_stop, why, status

    serial, parallel = jit(fly), jit(fly, parallel=True)

    def dispatch(*args):
        return (parallel if args[6].shape[0] >= PARALLEL_MIN_MEMBERS else serial)(*args)

    _LOOPS[key] = dispatch
    return dispatch


def diag_ratio_indices(diag, items) -> tuple[np.ndarray, np.ndarray]:
    """Where ``Metrics.update`` finds each prescribed-performance error and its bound in the
    flat diagnostic vector (``err_<k>`` over ``rho_<k>``, element by element, broadcast as
    numpy does), among the entries ``items`` (``DiagLayout.items``) the wrapper reports."""
    plain, flags = items
    where = dict(plain + flags)
    cols = lambda w: (np.arange(w.start, w.stop) if isinstance(w, slice)  # noqa: E731
                      else np.array([w]))
    err, rho = [], []
    for name, w in where.items():
        partner = "rho_" + name[4:]
        if name.startswith("err_") and partner in where:
            e, r = np.broadcast_arrays(cols(w), cols(where[partner]))
            err.append(e)
            rho.append(r)
    if not err:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return (np.concatenate(err).astype(np.int64), np.concatenate(rho).astype(np.int64))


def record_array(kernel_params: list) -> np.ndarray:
    """The members' kernel parameters as a structured array (B,): the plant's compiled step
    reads a record by attribute, as it reads the named tuple."""
    names = kernel_params[0]._fields
    out = np.empty(len(kernel_params), dtype=[(n, "f8") for n in names])
    for i, kp in enumerate(kernel_params):
        out[i] = tuple(float(v) for v in kp)
    return out

