"""The plumbing of the compiled controllers: flat input vectors, gain records, diagnostic layouts.

The papers' controllers write their per-tick math once, as a numba-compiled function of one
helicopter over flat float64 arrays (state vector, measured state, reference, a gains record);
a batch runs the same compiled function on each member in a ``prange`` loop, exactly as the
plant's ``sitl_plant.integrate`` does, so a batch member equals the single controller bit for
bit. The controller classes are thin subclasses of one wrapper, ``CompiledController``, that
keeps the ``Controller`` contract: it packs the records below, calls the compiled function, and
unpacks the command and the ``Diag``, with or without the reference's bounds.

No math lives here (OURS: implementation plumbing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, is_dataclass
from typing import Callable, NamedTuple

import numba
import numpy as np
from numba.extending import register_jitable

from ._jit_cache import jit
from .base import ActuatorCmd, Diag, Reference, VehicleState

STATE_FIELDS = ("pos_ned_m", "vel_ned_mps", "euler_rad", "omega_frd_radps", "flap_rad")
REF_FIELDS = ("pos_ned_m", "vel_ned_mps", "acc_ned_mps2", "euler_rad", "euler_rate_radps",
              "euler_acc_radps2")

# Offsets into the packed measured-state vector (14,) and reference vector (18,), NED/FRD.
X_POS, X_VEL, X_EUL, X_OMEGA, X_FLAP, N_X = 0, 3, 6, 9, 12, 14
R_POS, R_VEL, R_ACC, R_EUL, R_EUL_RATE, R_EUL_ACC, N_REF = 0, 3, 6, 9, 12, 15, 18

STATUS_OK, STATUS_BAD_STATE, STATUS_BAD_REF, STATUS_BAD_BOUNDS = 0, 1, 2, 3
STATUS_BOUNDS_ORDER, STATUS_BUFFER, STATUS_BAD_SHAPE, STATUS_BAD_REF_SHAPE = 4, 5, 6, 7
N_U = 4  # commands of every compiled controller
PARALLEL_MIN_MEMBERS = 4096
"""Smallest batch run in parallel threads. A member costs about 1 us, so a smaller batch's
update lasts about a scheduler time slice; on the shared 2-core machine a parallel region then
mostly waits for its second thread (measured under load, 1000 members: 2-8 ms per update in two
threads against 0.7-1.8 ms in one, while on a quiet moment two threads took 0.6 ms against 1.4).
Serial and parallel runs call the same compiled member function: the results are identical."""
NO_BOUNDS = np.zeros(0)


@register_jitable
def all_finite(a):
    """True if every entry of the 1-D array ``a`` is finite."""
    for v in a:
        if not np.isfinite(v):
            return False
    return True


@register_jitable
def put(dst, offset, a, n):
    """Copy the n entries of ``a`` (any shape) into ``dst[offset:]``; False if ``a`` has not n."""
    if a.size != n:
        return False
    i = offset
    for v in a.flat:
        dst[i] = v
        i += 1
    return True


@register_jitable
def check_finite_inputs(xin, ref, bnd, p, aux):
    """The contract's refusal as a status: non-finite state, reference or bounds."""
    if not all_finite(xin):
        return STATUS_BAD_STATE
    if not all_finite(ref):
        return STATUS_BAD_REF
    if not all_finite(bnd):
        return STATUS_BAD_BOUNDS
    return STATUS_OK


@register_jitable
def clipped_dt(t_s, t_prev_s, dt_min_s, dt_max_s):
    """The step a controller integrates: the time since its last update, clipped to
    [dt_min_s, dt_max_s] (the same in the wrappers and in a compiled closed loop)."""
    return min(max(t_s - t_prev_s, dt_min_s), dt_max_s)


class Kernels(NamedTuple):
    """The compiled functions of one controller: ``one`` and ``batch`` (see
    ``compile_controller``), and the compiled ``member`` and ``check`` they call, for a caller
    that runs the member itself (``sitl_plant.closed_loop``'s compiled loop)."""

    one: Callable
    batch: Callable
    member: Callable
    check: Callable


@dataclass
class LoopSpec:
    """What a compiled closed loop needs to run a controller's update itself, exactly as the
    wrapper's ``update`` would (``Controller.compiled_loop``): the kernels, the gains record,
    the auxiliary array, the state vector ``z`` (rows ``(B, k)``, updated in place: the
    controller's own), the time origin of ``t_rel_s``, the last update's time, whether the
    next update is the first after reset, the dt clip, whether the member reads the bounds,
    the diagnostic layout and its entries, and ``finish(t_last_s)``, which the loop calls
    after its last update so that the controller goes on from there."""

    kernels: Kernels
    record: np.ndarray
    aux: np.ndarray
    z: np.ndarray
    t_origin_s: float
    t_prev_s: float
    first: bool
    dt_min_s: float
    dt_max_s: float
    takes_bounds: bool
    diag: "DiagLayout"
    diag_items: tuple
    who: str
    finish: Callable[[float], None]

    def refusal(self, status: int, x: VehicleState, ref: Reference) -> ValueError:
        """The ValueError the wrapper's ``update`` raises for a refusal ``status``."""
        try:
            refuse(self.who, status, x, ref)
        except ValueError as exc:
            return exc
        raise AssertionError("refuse did not raise")


def compile_controller(member, check=check_finite_inputs) -> Kernels:
    """(one, batch, ...) compiled around ``member(t_rel_s, dt_s, first, xin, ref, bnd, p, aux, z, u,
    d)`` (one helicopter: measured state, reference, bounds, gains record, auxiliary array, state
    vector updated in place, command and diagnostics written) and ``check(xin, ref, bnd, p,
    aux) -> status``. ``one(t_rel_s, dt_s, first, <the 5 VehicleState arrays>, <the 6
    Reference arrays>, <the 4 Bounds arrays, empty if none>, p, aux, z, out)`` takes one
    helicopter's record fields as they are (passing them is cheaper than packing them in
    Python), packs them, checks, updates, writes ``out = [u (4), d]`` and returns the status;
    ``batch`` takes rows ``(B, k)`` of every per-member array, checks every member first
    (nothing changes on a refusal), then runs ``member`` on each row, in parallel threads from
    ``PARALLEL_MIN_MEMBERS`` members on."""
    member_c, check_c = jit(member), jit(check)

    def one(t_rel_s, dt_s, first, x_pos, x_vel, x_eul, x_omega, x_flap, r_pos, r_vel, r_acc,
            r_eul, r_eul_rate, r_eul_acc, b_lo, b_hi, b_lo_rate, b_hi_rate, p, aux, z, out):
        nb = b_lo.size
        inp = np.empty(N_X + N_REF + 4 * nb)
        ok = (put(inp, X_POS, x_pos, 3) and put(inp, X_VEL, x_vel, 3)
              and put(inp, X_EUL, x_eul, 3) and put(inp, X_OMEGA, x_omega, 3)
              and put(inp, X_FLAP, x_flap, 2))
        if not ok:
            return STATUS_BAD_SHAPE
        o = N_X
        ok = (put(inp, o + R_POS, r_pos, 3) and put(inp, o + R_VEL, r_vel, 3)
              and put(inp, o + R_ACC, r_acc, 3) and put(inp, o + R_EUL, r_eul, 3)
              and put(inp, o + R_EUL_RATE, r_eul_rate, 3)
              and put(inp, o + R_EUL_ACC, r_eul_acc, 3))
        o = N_X + N_REF
        if not (ok and put(inp, o, b_lo, nb) and put(inp, o + nb, b_hi, nb)
                and put(inp, o + 2 * nb, b_lo_rate, nb) and put(inp, o + 3 * nb, b_hi_rate, nb)):
            return STATUS_BAD_REF_SHAPE
        xin, ref, bnd = inp[:N_X], inp[N_X:N_X + N_REF], inp[N_X + N_REF:]
        status = check_c(xin, ref, bnd, p[0], aux)
        if status == STATUS_OK:
            member_c(t_rel_s, dt_s, first, xin, ref, bnd, p[0], aux, z, out[:N_U], out[N_U:])
        return status

    @jit
    def check_all(xin, ref, bnd, p, aux):
        for i in range(xin.shape[0]):
            status = check_c(xin[i], ref[i], bnd[i], p[0], aux)
            if status != STATUS_OK:
                return status
        return STATUS_OK

    def run_all(t_rel_s, dt_s, first, xin, ref, bnd, p, aux, z, u, d):
        status = check_all(xin, ref, bnd, p, aux)
        if status == STATUS_OK:
            for i in numba.prange(xin.shape[0]):  # members are independent: one thread each
                member_c(t_rel_s, dt_s, first, xin[i], ref[i], bnd[i], p[0], aux, z[i], u[i],
                         d[i])
        return status

    one_c = jit(one)
    serial_c = jit(run_all)  # compiled without parallel=True, prange is a plain range loop
    parallel_c = jit(run_all, parallel=True)

    def batch_dispatch(t_rel_s, dt_s, first, xin, ref, bnd, p, aux, z, u, d):
        fn = parallel_c if xin.shape[0] >= PARALLEL_MIN_MEMBERS else serial_c
        return fn(t_rel_s, dt_s, first, xin, ref, bnd, p, aux, z, u, d)

    return Kernels(one_c, batch_dispatch, member_c, check_c)


_COMPILED: dict = {}


def compiled(member, check=check_finite_inputs) -> Kernels:
    """The kernels of ``member``, compiled at first use, once per process."""
    key = (member, check)
    if key not in _COMPILED:
        _COMPILED[key] = compile_controller(member, check)
    return _COMPILED[key]


def batch_shape_of(who: str, x: VehicleState) -> tuple[int, ...]:
    """The state's batch shape; ValueError if its fields disagree."""
    shapes = {np.shape(getattr(x, f))[:-1] for f in STATE_FIELDS}
    if len(shapes) != 1:
        raise ValueError(f"{who}: state fields have different batch shapes {sorted(shapes)}")
    return shapes.pop()


def pack_state(x: VehicleState) -> np.ndarray:
    """The measured state as one float64 vector ``(..., 14)`` in ``STATE_FIELDS`` order."""
    return np.concatenate([x.pos_ned_m, x.vel_ned_mps, x.euler_rad, x.omega_frd_radps,
                           x.flap_rad], -1).astype(float, copy=False)


def pack_reference(ref: Reference) -> np.ndarray:
    """The reference as one float64 vector ``(..., 18)`` in ``REF_FIELDS`` order."""
    return np.concatenate([ref.pos_ned_m, ref.vel_ned_mps, ref.acc_ned_mps2, ref.euler_rad,
                           ref.euler_rate_radps, ref.euler_acc_radps2],
                          -1).astype(float, copy=False)


def as_rows(who: str, what: str, a: np.ndarray, batch: tuple[int, ...]) -> np.ndarray:
    """``a (..., k)`` broadcast to ``batch + (k,)`` and flattened to C-contiguous rows ``(B, k)``;
    ValueError if it does not broadcast."""
    try:
        a = np.broadcast_to(a, batch + a.shape[-1:])
    except ValueError:
        raise ValueError(f"{who}: {what} batch {a.shape[:-1]} does not broadcast to the state's "
                         f"{batch}") from None
    return np.ascontiguousarray(a.reshape(-1, a.shape[-1]))


def check_state_batch(who: str, x: VehicleState, batch: tuple[int, ...]) -> np.ndarray:
    """The packed state ``batch + (14,)``; ValueError if its batch shape is not ``batch`` (the
    one set at reset)."""
    xin = pack_state(x)
    if xin.shape[:-1] != batch:
        raise ValueError(f"{who}: state batch shape {xin.shape[:-1]}, expected {batch} (set at "
                         f"reset)")
    return xin


def batch_rows(who: str, x: VehicleState, ref: Reference, batch: tuple[int, ...]
               ) -> tuple[int, np.ndarray, np.ndarray]:
    """A batch's state and reference as C-contiguous rows: ``(B, state rows, reference rows)``;
    ValueError if the state's batch shape is not ``batch`` or the reference does not broadcast."""
    xin = check_state_batch(who, x, batch)
    rows = int(np.prod(batch))
    return (rows, np.ascontiguousarray(xin.reshape(rows, xin.shape[-1])),
            as_rows(who, "reference", pack_reference(ref), batch))


def require_finite_time(who: str, t_s: float) -> float:
    t = float(t_s)
    if not math.isfinite(t):
        raise ValueError(f"{who}: time: non-finite value {t_s!r}")
    return t


def refuse(who: str, status: int, x: VehicleState, ref: Reference | None) -> None:
    """The contract's ValueError for a non-finite state, reference or bound, or impossible bounds
    or shapes (``status`` from the compiled check), naming the fields."""
    if status == STATUS_BAD_STATE:
        raise ValueError(f"{who}: state {STATE_FIELDS}: non-finite value in "
                         f"{[f for f in STATE_FIELDS if not np.all(np.isfinite(getattr(x, f)))]}")
    if status == STATUS_BAD_REF:
        raise ValueError(f"{who}: reference {REF_FIELDS}: non-finite value in "
                         f"{[f for f in REF_FIELDS if not np.all(np.isfinite(getattr(ref, f)))]}")
    if status == STATUS_BAD_BOUNDS:
        raise ValueError(f"{who}: reference bounds: non-finite value")
    if status == STATUS_BOUNDS_ORDER:
        raise ValueError(f"{who}: reference bounds: need lo < hi on every constrained channel")
    if status == STATUS_BAD_SHAPE:
        raise ValueError(f"{who}: state fields must have lengths (3, 3, 3, 3, 2) for one "
                         f"helicopter (batch shape () set at reset)")
    if status == STATUS_BAD_REF_SHAPE:
        raise ValueError(f"{who}: reference or bounds batch does not broadcast to the state's ()")
    if status == STATUS_BUFFER:
        raise ValueError(f"{who}: RBP buffer too large: need 2 * buffer <= hi - lo")
    raise RuntimeError(f"{who}: unknown status {status}")


def gains_record(values: dict) -> np.ndarray:
    """A one-element structured float64 array from ``name -> float or array``: the compiled
    functions read it by attribute (``p.k_a_ps[1]``) and it costs one array to pass."""
    arrays = {k: np.asarray(v, dtype=float) for k, v in values.items()}
    rec = np.zeros(1, dtype=[(k, "f8", a.shape) if a.shape else (k, "f8")
                             for k, a in arrays.items()])
    for k, a in arrays.items():
        rec[0][k] = a
    return rec


def dataclass_values(obj) -> dict:
    """name -> value of a (gains) dataclass's numeric fields."""
    assert is_dataclass(obj)
    return {f.name: getattr(obj, f.name) for f in fields(obj)
            if not isinstance(getattr(obj, f.name), str)}


class DiagLayout:
    """Where each named diagnostic lives in the flat diagnostic vector the compiled function
    writes: ``entries`` is a sequence of (name, width), width 0 for one scalar per member;
    ``kinds`` maps a flag's name to ``bool`` (stored as 0 / 1, returned as bool)."""

    def __init__(self, entries, kinds=None):
        self.index, self.size = {}, 0
        self.kinds = dict(kinds or {})
        for name, width in entries:
            if width == 0:
                self.index[name] = self.size
                self.size += 1
            else:
                self.index[name] = slice(self.size, self.size + width)
                self.size += width

    def __getitem__(self, name):
        return self.index[name]

    def items(self, skip=()) -> tuple:
        """The (plain, flags) entry lists of :meth:`values`, without the names in ``skip``
        (computed once per skip set by the caller)."""
        plain = tuple((k, w) for k, w in self.index.items()
                      if k not in skip and self.kinds.get(k) is not bool)
        flags = tuple((k, w) for k, w in self.index.items()
                      if k not in skip and self.kinds.get(k) is bool)
        return plain, flags

    def values(self, d: np.ndarray, items=None) -> dict:
        """name -> entry of the diagnostic array ``d (..., size)``: for one helicopter a view
        (a scalar entry is a numpy float64, the cheapest to make), for a batch a contiguous
        array ``batch + (width,)``; flags are compared with 0. ``items`` from :meth:`items`
        (default: every entry)."""
        plain, flags = items or self._all
        if d.ndim == 1:
            out = {name: d[where] for name, where in plain}
            for name, where in flags:
                out[name] = d[where] != 0.0
        else:  # a contiguous copy per entry: column views of d are slow to record and stack
            out = {name: np.ascontiguousarray(d[..., where]) for name, where in plain}
            for name, where in flags:
                out[name] = d[..., where] != 0.0
        return out

    @property
    def _all(self):
        if not hasattr(self, "_all_items"):
            self._all_items = self.items()
        return self._all_items


class BoundLayout:
    """Where each of ``channels`` finds its bound in a ``Bounds.names`` tuple (``chan_idx``, -1
    where unbounded), and the diagnostic entries without the margins of the unbounded ones."""

    def __init__(self, names: tuple[str, ...] | None, channels: tuple[str, ...],
                 diag: DiagLayout):
        self.names = names
        names = names or ()
        self.chan_idx = np.array([names.index(c) if c in names else -1 for c in channels],
                                 dtype=np.int64)
        self.diag_items = diag.items(skip={f"margin_{c}" for c in channels if c not in names})


class CompiledController:
    """The one wrapper of the compiled controllers (the 2018 paper's two and its variant, the
    2023 paper's, its variants, the 2018 ideas on the 6-DOF helicopter): the ``Controller``
    contract around ``Kernels``, a gains record, a diagnostic layout and the state vector a
    subclass's ``_initial_state(xin)`` gives at reset. The member gets the time since reset
    (the time origin of a prescribed bound) and one auxiliary array: for a member that reads the
    reference's bounds over ``channels``, where each channel finds its bound (``BoundLayout``;
    ``margin_<channel>`` is reported for the bounded channels only); for one that reads no bound
    (``channels`` None), a fixed ``aux`` (the RBF centres, say), and every diagnostic entry.

    A subclass sets ``input_names`` and ``_who`` and calls ``_setup`` in its ``__init__``."""

    input_names: tuple[str, ...] = ()
    _who = "CompiledController"
    _dt_min_s, _dt_max_s = 1e-4, 0.05

    def _setup(self, kernels: Kernels, record: np.ndarray, diag: DiagLayout,
               channels: tuple[str, ...] | None = None, aux: np.ndarray | None = None) -> None:
        """The kernels, gains record and diagnostic layout; ``channels``: the bounded channels
        whose bounds the member reads, or None (it reads none and gets ``aux``)."""
        if (channels is None) == (aux is None):
            raise TypeError(f"{self._who}: give either the bounded channels or a fixed aux")
        self._kernels, self._record, self._diag, self._channels = kernels, record, diag, channels
        self._one, self._batch_fn = kernels.one, kernels.batch
        self._layout = BoundLayout(None, channels or (), diag)
        self._aux = aux
        self._z = None

    def _initial_state(self, xin: np.ndarray) -> np.ndarray:
        """The state vector ``batch + (n,)`` at reset from the packed measured state ``xin``."""
        raise NotImplementedError

    def _layout_for(self, names: tuple[str, ...] | None) -> BoundLayout:
        if names != self._layout.names:
            self._layout = BoundLayout(names, self._channels, self._diag)
        return self._layout

    def _aux_for(self, names: tuple[str, ...] | None) -> tuple[np.ndarray, tuple]:
        """The member's auxiliary array and the diagnostic entries for a reference whose bounds
        are over ``names`` (None: no bounds)."""
        if self._channels is None:
            return self._aux, self._layout.diag_items
        lay = self._layout_for(names)
        return lay.chan_idx, lay.diag_items

    def reset(self, t_s: float, x: VehicleState) -> None:
        """Start a run at ``t_s`` from the measured state ``x`` (``_initial_state``); the
        filters start at their inputs on the first update."""
        who = f"{self._who}.reset"
        t = require_finite_time(who, t_s)
        batch = batch_shape_of(who, x)
        xin = pack_state(x)
        if not np.all(np.isfinite(xin)):
            refuse(who, STATUS_BAD_STATE, x, None)
        z = self._initial_state(xin)
        self._batch = batch
        self._z = z if batch == () else np.ascontiguousarray(z.reshape(-1, z.shape[-1]))
        self._t_reset_s = self._t_prev_s = t
        self._first = True

    def update(self, t_s: float, x: VehicleState, ref: Reference):
        """Command ``(..., 4)`` in ``input_names`` order and the diagnostics at ``t_s``."""
        u, d, items = self._step(t_s, x, ref)
        diag = self._diag
        return ActuatorCmd(u, self.input_names), Diag.lazy(lambda: diag.values(d, items))

    def _step(self, t_s: float, x: VehicleState, ref: Reference):
        """The checked compiled update at ``t_s``: the command ``batch + (4,)``, the raw
        diagnostic array ``batch + (size,)`` and its entries (``DiagLayout.items``)."""
        who = f"{self._who}.update"
        t = require_finite_time(who, t_s)
        if self._z is None:
            raise RuntimeError(f"{who} called before reset")
        bounds = None if self._channels is None else ref.bounds
        aux, items = self._aux_for(None if bounds is None else tuple(bounds.names))
        batch, size = self._batch, self._diag.size
        dt_s = clipped_dt(t, self._t_prev_s, self._dt_min_s, self._dt_max_s)
        t_rel = t - self._t_reset_s
        arrays = ((NO_BOUNDS,) * 4 if bounds is None
                  else (bounds.lo, bounds.hi, bounds.lo_rate, bounds.hi_rate))
        if batch == ():
            out = np.empty(N_U + size)
            status = self._one(t_rel, dt_s, self._first, x.pos_ned_m, x.vel_ned_mps,
                               x.euler_rad, x.omega_frd_radps, x.flap_rad, ref.pos_ned_m,
                               ref.vel_ned_mps, ref.acc_ned_mps2, ref.euler_rad,
                               ref.euler_rate_radps, ref.euler_acc_radps2, *arrays,
                               self._record, aux, self._z, out)
            u, d = out[:N_U], out[N_U:]
        else:
            rows, xr, rr = batch_rows(who, x, ref, batch)
            br = (np.zeros((rows, 0)) if bounds is None
                  else as_rows(who, "bounds", np.concatenate(arrays, -1).astype(float), batch))
            u, d = np.empty((rows, N_U)), np.empty((rows, size))
            status = self._batch_fn(t_rel, dt_s, self._first, xr, rr, br, self._record, aux,
                                    self._z, u, d)
            u, d = u.reshape(batch + (N_U,)), d.reshape(batch + (size,))
        if status != STATUS_OK:
            refuse(who, status, x, ref)
        self._t_prev_s = t
        self._first = False
        return u, d, items

    def compiled_loop(self, bound_names: tuple[str, ...]) -> LoopSpec:
        """The compiled update for a loop that runs it itself (``LoopSpec``), for a reference
        whose bounds are over ``bound_names`` (empty: none; not read by a member without
        bounded channels)."""
        if self._z is None:
            raise RuntimeError(f"{self._who}.compiled_loop called before reset")
        aux, items = self._aux_for(tuple(bound_names) or None)
        z = self._z if self._batch != () else self._z.reshape(1, -1)
        return LoopSpec(self._kernels, self._record, aux, z, self._t_reset_s, self._t_prev_s,
                        self._first, self._dt_min_s, self._dt_max_s, self._channels is not None,
                        self._diag, items, f"{self._who}.update", self._loop_finished)

    def _loop_finished(self, t_last_s: float) -> None:
        self._t_prev_s = t_last_s
        self._first = False
