"""In-process closed loop: a model and any controller meeting the contract, no sockets.

The loop is the SITL's without the network: at each control instant the controller sees the
plant's state in NED/FRD and the reference, returns a command, and the plant integrates one
control period under it (zero-order hold). The result carries every sample and an exit status.
Batch-aware: a plant with a batch state steps all members, and the controller sees the batch.

``python -m sitl_plant.closed_loop`` runs a scenario this way from the command line (``main``):
it prints a summary and writes the run to an ``.npz`` file.

One file (about 550 lines): the Python loop and the compiled loop are two ways of flying the
same loop and must give the same records, so they sit beside the record type they both fill.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Callable

import numba
import numpy as np
from numba.extending import register_jitable

from autopilot.control import kernels as cp
from autopilot.control.kernels import jit
from autopilot.control.base import Controller, Reference, VehicleState
from autopilot.guidance.compiled_reference import pack_trajectory, reference_rows
from autopilot.guidance.reference import Trajectory
from autopilot.mavlink.signals import REF_CHANNELS

from .files import write_atomic
from .integrate import substep_times_s
from .plant import Plant


class ExitStatus(Enum):
    COMPLETED = "completed: the run reached its duration"
    NONFINITE_STATE = "stopped: the state became non-finite"
    ATTITUDE_LIMIT = "stopped: roll or pitch reached 90 deg (Euler kinematics singular)"
    CONTROLLER_ERROR = "stopped: the controller raised an error"
    BAD_COMMAND = "stopped: the controller returned a non-finite or mis-shaped command"


VEHICLE_CHANNELS = {  # bound / reference channel -> (VehicleState field, index)
    "pos_n_m": ("pos_ned_m", 0), "pos_e_m": ("pos_ned_m", 1), "pos_d_m": ("pos_ned_m", 2),
    "phi_rad": ("euler_rad", 0), "theta_rad": ("euler_rad", 1), "psi_rad": ("euler_rad", 2),
    "flap_a_rad": ("flap_rad", 0), "flap_b_rad": ("flap_rad", 1),
}


@dataclass
class RunResult:
    """Every sample of a closed-loop run, at the control instants ``t_s`` (K,).

    ``x`` (K, [B,] n) is the state when the command was computed, ``u_cmd`` / ``u_applied``
    (K, [B,] m) the command and the actuator positions over the following period, ``ref``
    the reference channels (K, 6), ``bounds_lo/hi`` (K, nb) over ``bound_names``, ``dist``
    (K, nd) the true disturbance, ``diag`` the controller's internals (K, ...).
    """

    scenario: str
    controller: str
    seed: int
    t_s: np.ndarray
    x: np.ndarray
    x_final: np.ndarray
    u_cmd: np.ndarray
    u_applied: np.ndarray
    ref: np.ndarray
    bound_names: tuple[str, ...]
    bounds_lo: np.ndarray
    bounds_hi: np.ndarray
    dist: np.ndarray
    diag: dict[str, np.ndarray]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    dist_names: tuple[str, ...]
    ned: dict[str, np.ndarray]
    exit: ExitStatus
    message: str = ""
    wall_s: float = 0.0
    ref_names: tuple[str, ...] = REF_CHANNELS

    @property
    def sim_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) > 1 else 0.0

    def vehicle(self, channel: str) -> np.ndarray:
        """A NED/FRD channel (``"pos_d_m"``, ``"phi_rad"``, ``"flap_a_rad"``...), (K, [B])."""
        fld, i = VEHICLE_CHANNELS[channel]
        return self.ned[fld][..., i]

    def constraint_margins(self) -> dict[str, dict[str, float]]:
        """Per bounded channel: the smallest distance to the nearer bound (negative = violated),
        its time, and the total time spent outside the bounds."""
        out = {}
        dt = np.diff(self.t_s, append=self.t_s[-1] + (self.t_s[-1] - self.t_s[-2]
                                                      if len(self.t_s) > 1 else 0.0))
        for i, name in enumerate(self.bound_names):
            v = self.vehicle(name)
            lo, hi = self.bounds_lo[:, i], self.bounds_hi[:, i]
            if v.ndim > 1:
                lo, hi, dt_b = lo[:, None], hi[:, None], dt[:, None]
            else:
                dt_b = dt
            margin = np.minimum(v - lo, hi - v)
            k = int(np.unravel_index(np.argmin(margin), margin.shape)[0])
            out[name] = {"min_margin": float(np.min(margin)), "at_s": float(self.t_s[k]),
                         "violated_s": float(np.sum(dt_b * (margin < 0)))}
        return out

    def save_npz(self, path: str | Path) -> Path:
        """Write every array to ``path`` atomically (a crash leaves the old file or none)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {"t_s": self.t_s, "x": self.x, "x_final": self.x_final, "u_cmd": self.u_cmd,
                  "u_applied": self.u_applied, "ref": self.ref, "bounds_lo": self.bounds_lo,
                  "bounds_hi": self.bounds_hi, "dist": self.dist,
                  "state_names": np.array(self.state_names),
                  "input_names": np.array(self.input_names),
                  "dist_names": np.array(self.dist_names),
                  "ref_names": np.array(self.ref_names),
                  "bound_names": np.array(self.bound_names, dtype=str),
                  "exit": np.array(self.exit.name), "message": np.array(self.message),
                  "scenario": np.array(self.scenario), "controller": np.array(self.controller),
                  "seed": np.array(self.seed)}
        arrays.update({f"diag/{k}": v for k, v in self.diag.items()})
        return write_atomic(path, lambda f: np.savez_compressed(f, **arrays))


def run_closed_loop(plant: Plant, controller: Controller, trajectory: Trajectory,
                    duration_s: float, control_period_us: int, *, scenario: str = "",
                    controller_name: str = "", seed: int = 0,
                    progress: Callable[[float], None] | None = None,
                    compiled: bool = True) -> RunResult:
    """Run ``controller`` on ``plant`` for ``duration_s`` at one command per control period.

    The run stops early, with its exit status and a message, when the state becomes
    non-finite, roll or pitch reaches 90 deg, or the controller raises or returns a bad
    command; the samples up to then are kept.

    A controller that offers its compiled update (``compiled_loop``, the papers' controllers)
    is run by a compiled loop, plant and controller together, a block of control periods per
    call (``_run_compiled``); ``compiled=False`` (or any other controller) runs the Python loop
    over ``Controller.update`` and ``Plant.step``. Both give the same run (a test compares
    them).
    """
    if control_period_us % plant.plant_dt_us:
        raise ValueError(f"control period {control_period_us} us is not a multiple of the "
                         f"plant step {plant.plant_dt_us} us")
    n_steps = int(round(duration_s * 1e6 / control_period_us))
    wall0 = time.perf_counter()
    state = plant.vehicle_state()
    controller.reset(plant.t_s, state)
    spec = None
    vmap = vehicle_index_map(plant.model) if compiled else None
    if vmap is not None and hasattr(controller, "compiled_loop"):
        spec = controller.compiled_loop(tuple(trajectory.bounds))
    if spec is not None:
        rec = _run_compiled(plant, spec, vmap, trajectory, n_steps, control_period_us, progress)
    else:
        rec = _run_python(plant, controller, trajectory, n_steps, control_period_us, progress,
                          state)
    if progress is not None:
        progress(1.0)
    model = plant.model
    n = len(rec["t_s"])
    shape_u = plant.batch_shape + (model.n_input,)
    x = rec["x"]
    return RunResult(
        scenario=scenario, controller=controller_name, seed=seed, t_s=rec["t_s"], x=x,
        x_final=plant.x.copy(), u_cmd=rec["u_cmd"].reshape((n,) + shape_u),
        u_applied=rec["u_applied"].reshape((n,) + shape_u),
        ref=rec["ref"].reshape(n, len(REF_CHANNELS)), bound_names=tuple(trajectory.bounds),
        bounds_lo=rec["bounds_lo"], bounds_hi=rec["bounds_hi"],
        dist=rec["dist"].reshape(n, model.n_dist), diag=rec["diag"],
        state_names=model.state_names, input_names=model.input_names,
        dist_names=model.dist_names, ned=model.to_vehicle_ned(x), exit=rec["exit"],
        message=rec["message"], wall_s=time.perf_counter() - wall0)


def _run_python(plant: Plant, controller: Controller, trajectory: Trajectory, n_steps: int,
                control_period_us: int, progress, state: VehicleState) -> dict:
    """The loop over ``Controller.update`` and ``Plant.step`` (any controller); the recorded
    arrays, exit status and message."""
    model = plant.model
    ts, xs, u_cmds, u_apps, refs, los, his, dists = [], [], [], [], [], [], [], []
    diags: dict[str, list] = {}
    status, message = ExitStatus.COMPLETED, ""
    shape_u = plant.batch_shape + (model.n_input,)
    for k in range(n_steps):
        t_s = plant.t_s
        ref: Reference = trajectory.at(t_s)
        try:
            cmd, diag = controller.update(t_s, state, ref)
        except Exception as exc:  # a controller's failure ends the run, with its reason
            status, message = ExitStatus.CONTROLLER_ERROR, f"t = {t_s:.4f} s: {exc!r}"
            break
        u = np.asarray(cmd.u, dtype=float)
        if u.shape != shape_u or not math.isfinite(u.sum()):
            status = ExitStatus.BAD_COMMAND
            message = f"t = {t_s:.4f} s: command {u!r}, expected finite shape {shape_u}"
            break
        ts.append(t_s)
        xs.append(plant.x)
        u_cmds.append(u)
        u_apps.append(plant.u_applied)
        refs.append((ref.pos_ned_m, ref.euler_rad))
        if ref.bounds is not None:
            los.append(ref.bounds.lo)
            his.append(ref.bounds.hi)
        for name, value in diag.values.items():
            diags.setdefault(name, []).append(np.asarray(value, dtype=float))
        plant.step(u, control_period_us)
        dists.append(plant.last_disturbance)
        if not math.isfinite(plant.x.sum()):  # any NaN or inf makes the sum non-finite
            status, message = ExitStatus.NONFINITE_STATE, f"t = {plant.t_s:.4f} s"
            break
        state = plant.vehicle_state()
        if np.abs(state.euler_rad[..., :2]).max() >= ATTITUDE_LIMIT_RAD:
            status, message = ExitStatus.ATTITUDE_LIMIT, f"t = {plant.t_s:.4f} s"
            break
        if progress is not None and k % max(1, n_steps // 100) == 0:
            progress((k + 1) / n_steps)
    n, nb = len(xs), len(trajectory.bounds)
    return {"t_s": np.array(ts), "x": np.array(xs) if n else np.empty((0,) + plant.x.shape),
            "u_cmd": np.array(u_cmds), "u_applied": np.array(u_apps),
            "ref": np.array([np.concatenate(r) for r in refs]),
            "bounds_lo": np.array(los).reshape(n, nb), "bounds_hi": np.array(his).reshape(n, nb),
            "dist": np.array(dists), "diag": {k: np.array(v) for k, v in diags.items()},
            "exit": status, "message": message}


ATTITUDE_LIMIT_RAD = 0.5 * np.pi - 1e-3
"""|roll| or |pitch| at which a run stops (Euler kinematics singular at 90 deg)."""

# ---- the compiled loop: plant and controller in one compiled call per block of periods

BLOCK_STEPS = 500
"""Control periods per compiled call: the reference and disturbance tables are built per block
(bounded memory), and a progress callback is called between blocks."""
PARALLEL_MIN_MEMBERS = 64
"""Smallest batch flown in parallel threads. Members are independent over a whole block (one
parallel region per block, not per period), so two threads pay off early."""
STOP_NONE, STOP_REFUSED, STOP_BAD_COMMAND, STOP_NONFINITE, STOP_ATTITUDE = 0, 1, 2, 3, 4
"""Why a member stopped, in the order the Python loop tests them within one period."""


def vehicle_index_map(model) -> np.ndarray | None:
    """Where each entry of the packed measured state (``cp.pack_state`` of
    ``model.to_vehicle_ned``) is in the model's state vector, -1 for an entry that is always
    zero; None if ``to_vehicle_ned`` is not such a selection (then no compiled loop). Derived
    from ``to_vehicle_ned`` itself, and checked on a random state."""
    n = model.n_state
    probe = np.arange(1.0, n + 1.0)
    packed = cp.pack_state(VehicleState(**model.to_vehicle_ned(probe)))
    if packed.shape != (cp.N_X,) or not np.all(np.isin(packed, np.arange(0.0, n + 1.0))):
        return None
    vmap = packed.astype(np.int64) - 1
    x = np.random.default_rng(0).standard_normal((2, n))
    got = cp.pack_state(VehicleState(**model.to_vehicle_ned(x)))
    want = np.where(vmap >= 0, x[:, vmap], 0.0)
    return vmap if np.array_equal(got, want) else None


@register_jitable
def _pack_state(x, vmap, inp):
    for j in range(vmap.size):
        inp[j] = x[vmap[j]] if vmap[j] >= 0 else 0.0


_LOOPS: dict = {}


def compile_loop(member, check, plant_one):
    """The compiled loop of a controller's ``member`` / ``check`` (``cp.Kernels``) and a
    plant's one-helicopter step (``integrate.Stepper.one``), once per process: ``fly(n_steps,
    ctrl_only_last, t0_us, period_us, first, t_origin_s, t_prev_s, dt_min_s, dt_max_s,
    x (B, n), u_act (B, m), lo, hi, rate, p, h_s, n_sub, vmap, refs (K, 18), bnds (K, 4 nb),
    dists (K, 2 n_sub + 1, nd), record, aux, z (B, k), xs (K + 1, B, n), u_cmds (K, B, m),
    u_apps (K + 1, B, m), diags (K, nd, B)) -> (k_stop (B,), why (B,), status (B,))``.

    Each member flies the block alone, in the Python loop's order within a period (pack the
    state, check, update, check the command, record, step, check the state); it stops at its
    first failure (``why``, ``status`` the controller's refusal, at period ``k_stop``) or
    after ``n_steps``. ``ctrl_only_last``: the last period runs the controller only. ``x``,
    ``u_act`` and ``z`` are updated in place to where each member stopped."""
    key = (member, check, plant_one)
    if key in _LOOPS:
        return _LOOPS[key]

    @jit
    def fly_member(n_steps, ctrl_only_last, t0_us, period_us, first, t_origin_s, t_prev_s,
                   dt_min_s, dt_max_s, x, u_act, lo, hi, rate, p, h_s, n_sub, vmap, refs, bnds,
                   dists, record, aux, z, xs, u_cmds, u_apps, diags):
        nb4 = bnds.shape[1]
        inp = np.empty(cp.N_X + cp.N_REF + nb4)
        xin, ref, bnd = inp[:cp.N_X], inp[cp.N_X:cp.N_X + cp.N_REF], inp[cp.N_X + cp.N_REF:]
        rec = record[0]
        for k in range(n_steps):
            t_s = (t0_us + k * period_us) * 1e-6
            _pack_state(x, vmap, xin)
            ref[:] = refs[k]
            bnd[:] = bnds[k]
            status = check(xin, ref, bnd, rec, aux)
            if status != cp.STATUS_OK:
                return k, STOP_REFUSED, status
            dt_s = cp.clipped_dt(t_s, t_prev_s, dt_min_s, dt_max_s)
            u = u_cmds[k]
            member(t_s - t_origin_s, dt_s, first, xin, ref, bnd, rec, aux, z, u, diags[k])
            first = False
            t_prev_s = t_s
            if ctrl_only_last and k == n_steps - 1:
                return k, STOP_NONE, status
            if not cp.all_finite(u):
                return k, STOP_BAD_COMMAND, status
            xs[k] = x
            u_apps[k] = u_act
            x_new, u_new = plant_one(t_s, x, u, u_act, lo, hi, rate, dists[k], p, h_s, n_sub)
            x[:] = x_new
            u_act[:] = u_new
            xs[k + 1] = x
            u_apps[k + 1] = u_act
            if not cp.all_finite(x):
                return k, STOP_NONFINITE, status
            _pack_state(x, vmap, xin)
            if max(abs(xin[cp.X_EUL]), abs(xin[cp.X_EUL + 1])) >= ATTITUDE_LIMIT_RAD:
                return k, STOP_ATTITUDE, status
        return n_steps, STOP_NONE, cp.STATUS_OK

    def fly(n_steps, ctrl_only_last, t0_us, period_us, first, t_origin_s, t_prev_s, dt_min_s,
            dt_max_s, x, u_act, lo, hi, rate, p, h_s, n_sub, vmap, refs, bnds, dists, record,
            aux, z, xs, u_cmds, u_apps, diags):
        b = x.shape[0]
        k_stop = np.empty(b, dtype=np.int64)
        why = np.empty(b, dtype=np.int64)
        status = np.empty(b, dtype=np.int64)
        for i in numba.prange(b):  # members are independent over the block
            k_stop[i], why[i], status[i] = fly_member(
                n_steps, ctrl_only_last, t0_us, period_us, first, t_origin_s, t_prev_s,
                dt_min_s, dt_max_s, x[i], u_act[i], lo, hi, rate, p, h_s, n_sub, vmap, refs,
                bnds, dists, record, aux, z[i], xs[:, i], u_cmds[:, i], u_apps[:, i],
                diags[:, :, i])
        return k_stop, why, status

    serial, parallel = jit(fly), jit(fly, parallel=True)

    def dispatch(*args):
        return (parallel if args[9].shape[0] >= PARALLEL_MIN_MEMBERS else serial)(*args)

    _LOOPS[key] = dispatch
    return dispatch


def reference_table(trajectory: Trajectory, t_s: np.ndarray, with_bounds: bool
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference at each of the times ``t_s`` (K,), packed as the compiled controllers
    read it (``cp.pack_reference``, (K, 18)), its bounds [lo, hi, lo_rate, hi_rate] (K, 4 nb),
    or (K, 0) without ``with_bounds``, and the bounds' (lo, hi) (K, 2, nb) as recorded.
    Evaluated in compiled code from the trajectory's own term functions
    (``compiled_reference``; a test checks it equals ``at`` bit for bit)."""
    codes, params = pack_trajectory(trajectory)
    t_s = np.ascontiguousarray(t_s, dtype=float)
    refs, bnds = reference_rows(codes, params, t_s, True)
    nb = len(trajectory.bounds)
    box = bnds.reshape(len(t_s), 4, nb)[:, :2]
    table = bnds if with_bounds else np.empty((len(t_s), 0))
    return refs, table, box


def _run_compiled(plant: Plant, spec: cp.LoopSpec, vmap: np.ndarray, trajectory: Trajectory,
                  n_steps: int, period_us: int, progress) -> dict:
    """The compiled loop (``compile_loop``), a block of ``BLOCK_STEPS`` periods per call; the
    same records, exit status and message as ``_run_python``. A batch member that fails stops
    the batch at that period, as in the Python loop: the block is then flown again from its
    start up to there (members fly a block independently, so the others ran past it). One
    function over 80 lines: the block loop's bookkeeping (records, exit status, replay of a
    failed block) reads as one sequence, and each piece is used only here."""
    model = plant.model
    fly = compile_loop(spec.kernels.member, spec.kernels.check, plant.stepper.one)
    batch = plant.batch_shape
    x = np.ascontiguousarray(plant.x.reshape(-1, model.n_state), dtype=float)
    u_act = np.ascontiguousarray(plant.u_applied.reshape(-1, model.n_input), dtype=float)
    b = x.shape[0]
    lim = plant.limits
    n_sub, h_s = period_us // plant.plant_dt_us, plant.plant_dt_us * 1e-6
    t0_us = plant.t_us
    xs = np.empty((n_steps + 1, b, model.n_state))
    u_cmds = np.empty((n_steps, b, model.n_input))
    u_apps = np.empty((n_steps + 1, b, model.n_input))
    diags = np.empty((n_steps, spec.diag.size, b))  # entry-major: cheap to unpack
    refs_all = np.empty((n_steps, cp.N_REF))
    box_all = np.empty((n_steps, 2, len(trajectory.bounds)))
    dist0 = np.empty((n_steps, model.n_dist))
    first, t_prev = spec.first, spec.t_prev_s
    done, why, status, last_d = 0, STOP_NONE, cp.STATUS_OK, plant.last_disturbance
    while done < n_steps and why == STOP_NONE:
        n = min(BLOCK_STEPS, n_steps - done)
        t_us = t0_us + period_us * np.arange(done, done + n, dtype=np.int64)
        t_s = t_us * 1e-6
        refs, bnds, box = reference_table(trajectory, t_s, spec.takes_bounds)
        times = (t_s[:, None] + substep_times_s(0.0, h_s, n_sub)[None, :]).ravel()
        dists = np.ascontiguousarray(plant.disturbance.sample(times).reshape(n, 2 * n_sub + 1,
                                                                               model.n_dist))
        saved = (x.copy(), u_act.copy(), spec.z.copy())
        k0 = done
        args = [t_us[0], period_us, first, spec.t_origin_s, t_prev, spec.dt_min_s,
                spec.dt_max_s, x, u_act, lim.lo, lim.hi, lim.rate_per_s, plant.kernel_params,
                h_s, n_sub, vmap, refs, bnds, dists, spec.record, spec.aux, spec.z,
                xs[k0:k0 + n + 1], u_cmds[k0:k0 + n], u_apps[k0:k0 + n + 1], diags[k0:k0 + n]]
        k_stop, whys, states = fly(n, False, *args)
        k = int(k_stop.min())
        steps = n  # periods recorded (and stepped) in this block
        if k < n:  # the batch stops at period k, for the first reason tested there
            at_k = k_stop == k
            why = int(whys[at_k].min())
            status = int(states[at_k & (whys == why)][0])
            stepped = why in (STOP_NONFINITE, STOP_ATTITUDE)
            steps = k + stepped
            if b > 1:  # fly the block again, every member up to period k
                x[:], u_act[:], spec.z[:] = saved
                ctrl_only = why == STOP_BAD_COMMAND
                if steps + ctrl_only:
                    fly(steps + ctrl_only, ctrl_only, *args)
        updates = k if why == STOP_REFUSED else min(k + 1, n)  # controller updates made
        if updates:
            first, t_prev = False, float(t_s[updates - 1])
        refs_all[k0:k0 + steps] = refs[:steps]
        box_all[k0:k0 + steps] = box[:steps]
        dist0[k0:k0 + steps] = dists[:steps, 0]
        if steps:
            last_d = dists[steps - 1, 0].copy()
        done = k0 + steps
        if progress is not None and why == STOP_NONE:
            progress(done / n_steps)
    if not first:
        spec.finish(t_prev)
    if done:  # the plant goes on from where the loop stopped
        plant.x = xs[done].reshape(batch + (model.n_state,)).copy()
        plant.u_applied = u_apps[done].reshape(batch + (model.n_input,)).copy()
    plant.t_us = t0_us + done * period_us
    plant.last_disturbance = last_d

    t_rec = (t0_us + period_us * np.arange(done, dtype=np.int64)) * 1e-6
    message, exit_status = "", ExitStatus.COMPLETED
    t_stop_s = plant.t_s  # the period that failed, or the one after the failing step
    shape_u = batch + (model.n_input,)
    if why == STOP_REFUSED:
        refs, _, _ = reference_table(trajectory, np.array([t_stop_s]), False)
        ref = Reference(*(refs[0, o:o + 3] for o in (cp.R_POS, cp.R_VEL, cp.R_ACC, cp.R_EUL,
                                                     cp.R_EUL_RATE, cp.R_EUL_ACC)))
        exc = spec.refusal(status, plant.vehicle_state(), ref)
        exit_status, message = ExitStatus.CONTROLLER_ERROR, f"t = {t_stop_s:.4f} s: {exc!r}"
    elif why == STOP_BAD_COMMAND:
        u = u_cmds[done].reshape(shape_u)
        exit_status = ExitStatus.BAD_COMMAND
        message = f"t = {t_stop_s:.4f} s: command {u!r}, expected finite shape {shape_u}"
    elif why == STOP_NONFINITE:
        exit_status, message = ExitStatus.NONFINITE_STATE, f"t = {t_stop_s:.4f} s"
    elif why == STOP_ATTITUDE:
        exit_status, message = ExitStatus.ATTITUDE_LIMIT, f"t = {t_stop_s:.4f} s"
    n = done
    x_rec = xs[:n].reshape((n,) + batch + (model.n_state,))
    plain, flags = spec.diag_items
    diag = {} if n == 0 else {
        name: np.ascontiguousarray(np.moveaxis(diags[:n, where], 1, -1) if isinstance(
            where, slice) else diags[:n, where]).reshape((n,) + batch + (
                (where.stop - where.start,) if isinstance(where, slice) else ()))
        for name, where in plain + flags}
    return {"t_s": t_rec, "x": x_rec, "u_cmd": u_cmds[:n], "u_applied": u_apps[:n],
            "ref": np.concatenate([refs_all[:n, cp.R_POS:cp.R_POS + 3],
                                   refs_all[:n, cp.R_EUL:cp.R_EUL + 3]], axis=1),
            "bounds_lo": box_all[:n, 0], "bounds_hi": box_all[:n, 1], "dist": dist0[:n],
            "diag": diag, "exit": exit_status, "message": message}


# ---- command line: python -m sitl_plant.closed_loop


def summarise(result: RunResult, channels: list[str]) -> str:
    """A short text report: exit, speed, tracking error on the referenced channels over the
    last fifth of the run, and the constraint margins."""
    lines = [f"scenario {result.scenario}, controller {result.controller}, seed {result.seed}",
             f"exit: {result.exit.value}" + (f" ({result.message})" if result.message else ""),
             f"simulated {result.sim_s:.2f} s in {result.wall_s:.2f} s wall "
             f"({result.sim_s / max(result.wall_s, 1e-9):.1f}x real time)"]
    tail = slice(int(0.8 * len(result.t_s)), None)
    for name in channels:
        err = result.vehicle(name)[tail] - result.ref[tail, result.ref_names.index(name)]
        lines.append(f"  {name:10s} rms error over the last 20 %: {np.sqrt(np.mean(err**2)):.4f}")
    for name, m in result.constraint_margins().items():
        state = "VIOLATED for %.3f s" % m["violated_s"] if m["violated_s"] > 0 else "held"
        lines.append(f"  bound {name:10s} min margin {m['min_margin']:+.4f} at t = "
                     f"{m['at_s']:.2f} s: {state}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run a scenario in-process (plant + controller, no sockets), print a summary and write
    the run to an ``.npz`` file. Exit 0 completed, 1 stopped early, 2 bad scenario/option."""
    from autopilot.control.registry import make_controller

    from autopilot.mavlink.scenario_file import scenario_names

    from .progress import make_progress
    from .scenario import ScenarioError, load_scenario

    ap = argparse.ArgumentParser(prog="python -m sitl_plant.closed_loop",
                                 description=main.__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="ma2023_cave",
                    help="scenario name or TOML path (default: ma2023_cave)")
    ap.add_argument("--controller", help="controller name (default: the scenario's)")
    ap.add_argument("--duration-s", type=float, help="run length (default: the scenario's)")
    ap.add_argument("--seed", type=int, help="seed for random disturbances (default: the file's)")
    ap.add_argument("--out", default="out", help="directory for the .npz result (default: out)")
    ap.add_argument("--list", action="store_true", help="list the scenarios and exit")
    args = ap.parse_args(argv)
    if args.list:
        print("\n".join(scenario_names()))
        return 0
    try:
        sc = load_scenario(args.scenario, seed=args.seed)
        name = args.controller or sc.controller
        controller = make_controller(name, sc.model.name)
    except (ScenarioError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    duration_s = args.duration_s if args.duration_s is not None else sc.duration_s
    print(f"{sc.name}: {sc.description}")
    result = run_closed_loop(sc.make_plant(), controller, sc.trajectory, duration_s,
                             sc.control_period_us, scenario=sc.name, controller_name=name,
                             seed=sc.seed, progress=make_progress("simulating"))
    print(summarise(result, list(sc.trajectory.channels)))
    path = result.save_npz(Path(args.out) / f"{sc.name}_{name}.npz")
    print(f"wrote {path}")
    return 0 if result.exit is ExitStatus.COMPLETED else 1


if __name__ == "__main__":
    sys.exit(main())
