"""Fly a batch of campaign samples, compiled a block of control periods per call, and their
metrics.

The in-process closed loop (``sitl_plant.closed_loop``) steps one plant whose members share
parameters and disturbance and records every sample. A campaign needs neither: here each member
has its own true parameters, actuator limits (they follow the mass) and disturbance profile, and
only the metrics are accumulated, online, so memory does not grow with the horizon, and each
member may fly its own reference and bounds (a campaign's reshaped caves; members that share
one are evaluated once). The loop is the same as ``run_closed_loop``'s (command from the
state, check, record, step under the held command); a member that stops is frozen at its last
state and recorded no more, the others go on. A member stops when the aircraft is lost
(``LOSS_STATUSES``): a non-finite state, roll or pitch at 90 deg, a bad command, the
controller raising, and the campaign's ``Loss`` criteria (``LossCheck``: roll or pitch beyond
60 deg, the ground reached in flight); its row says why and when.

Every member is evaluated through the same compiled functions as a run alone (the plant's RK4
step per member, the controller's member function), and the metrics are element-wise, so a
sample's row does not depend on which batch, process or machine it ran in: ``simulate`` of a
batch equals ``simulate`` of each member alone, bit for bit. A controller that raises for the
batch makes ``evaluate`` fly each member alone, so that only the member at fault records it.

Two ways fly that loop: for a controller that offers its compiled update (``compiled_loop``,
the papers' controllers) ``_fly_compiled`` runs it in ``compiled``'s loop, every member a block
of periods per call on both cores, the reference evaluated in compiled code; any other
controller (and ``simulate(..., compiled=False)``) runs ``_fly_python``, one numpy/numba call
per period. Both give the same rows (a test compares them).
"""

from __future__ import annotations

import time
from functools import lru_cache
from typing import Callable

import numba
import numpy as np

from autopilot.control import kernels as cp
from autopilot.control.base import Bounds, Reference, VehicleState
from autopilot.control.registry import make_controller
from autopilot.guidance.compiled_reference import (pack_trajectories, pack_trajectory,
                                                   reference_rows)

from ..closed_loop import (STOP_ATTITUDE, STOP_BAD_COMMAND, STOP_NONE, STOP_NONFINITE,
                           STOP_REFUSED, VEHICLE_CHANNELS, ExitStatus, RunResult,
                           vehicle_index_map)
from ..ground import HOP_M, GroundContact
from ..integrate import compile_stepper, substep_times_s
from ..scenario import Scenario
from .compiled import (STOP_GROUND, STOP_TILT, compile_campaign_loop, diag_ratio_indices,
                       pack_metrics, record_array, unpack_metrics)
from .spec import Loss

DIST_BLOCK = 250  # control periods of disturbance samples computed per profile call
DEFAULT_BAND = {"pos_n_m": 0.5, "pos_e_m": 0.5, "pos_d_m": 0.5, "phi_rad": 0.05,
                "theta_rad": 0.05, "psi_rad": 0.05}
TILT_LIMIT, GROUND_CONTACT = "TILT_LIMIT", "GROUND_CONTACT"  # statuses of the Loss criteria
LOSS_STATUSES = frozenset({ExitStatus.NONFINITE_STATE.name, ExitStatus.ATTITUDE_LIMIT.name,
                           ExitStatus.CONTROLLER_ERROR.name, ExitStatus.BAD_COMMAND.name,
                           TILT_LIMIT, GROUND_CONTACT})
"""Row statuses that mean the aircraft was lost (a campaign's P(loss))."""


class LossCheck:
    """The campaign's ``Loss`` criteria on a batch's states after each control period:
    ``check(ned)`` gives the members beyond ``max_tilt_deg`` in roll or pitch, and those at
    the ground in flight. The ground is ``ground.GroundContact``'s (down 0, or the start height
    if lower); a member is in flight once it was more than ``ground.HOP_M`` above it (from the
    start, for the cave; after the climb begins, for the 2018 run from z = 0)."""

    def __init__(self, scs: list[Scenario], loss: Loss):
        self.max_tilt_rad = np.radians(loss.max_tilt_deg)
        self.ground = loss.ground_contact
        if self.ground:
            i = scs[0].model.state_names.index("pos_d_m")
            self.ground_d_m = np.array([GroundContact.for_start(sc.model, sc.kernel_params(),
                                                                sc.x0).ground_d_m for sc in scs])
            self.airborne = np.array([sc.x0[i] for sc in scs]) < self.ground_d_m - HOP_M

    def check(self, ned: dict) -> tuple[np.ndarray, np.ndarray]:
        tilted = np.abs(ned["euler_rad"][:, :2]).max(axis=1) > self.max_tilt_rad
        if not self.ground:
            return tilted, np.zeros_like(tilted)
        d = ned["pos_ned_m"][:, 2]
        self.airborne |= d < self.ground_d_m - HOP_M
        return tilted, self.airborne & (d >= self.ground_d_m)

    def message(self, t_s: float, ned: dict, i: int, status: str) -> str:
        if status == TILT_LIMIT:
            phi, theta = np.degrees(ned["euler_rad"][i, :2])
            return (f"t = {t_s:.4f} s: roll {phi:.1f} deg, pitch {theta:.1f} deg (limit "
                    f"{np.degrees(self.max_tilt_rad):g} deg)")
        return (f"t = {t_s:.4f} s: down {ned['pos_ned_m'][i, 2]:.3f} m at the ground "
                f"({self.ground_d_m[i]:g} m) in flight")


def stacked_reference(trajs, t_s: float) -> Reference:
    """The references of members with their own trajectories, ``(B, ...)`` per field."""
    refs = [tr.at(t_s) for tr in trajs]
    stack = lambda obj, f: np.stack([getattr(o, f) for o in obj])  # noqa: E731
    bounds = None
    if refs[0].bounds is not None:
        bs = [r.bounds for r in refs]
        bounds = Bounds(bs[0].names, *(stack(bs, f) for f in ("lo", "hi", "lo_rate",
                                                               "hi_rate")))
    return Reference(*(stack(refs, f) for f in ("pos_ned_m", "vel_ned_mps", "acc_ned_mps2",
                                                "euler_rad", "euler_rate_radps",
                                                "euler_acc_radps2")), bounds=bounds)


@lru_cache(maxsize=None)
def member_stepper(rates: Callable, ptype: type) -> Callable:
    """``step(t0_s, x, u_cmd, u_act, lo, hi, rate, d, p, h_s, n_sub)`` over a batch whose
    member ``i`` has its own limits ``lo[i]``... and kernel parameters ``p[i]`` (a row of
    floats in ``ptype``'s field order), through the plant's compiled single-member step."""
    one = compile_stepper(rates).one
    n = len(ptype._fields)
    # the kernel reads parameters by attribute: rebuild the named tuple from a row
    namespace = {"P": ptype}
    exec("def build(a):\n    return P(" + ", ".join(f"a[{i}]" for i in range(n)) + ")\n",
         namespace)
    build = numba.njit(namespace["build"])

    @numba.njit
    def step(t0_s, x, u_cmd, u_act, lo, hi, rate, d, p, h_s, n_sub):
        x_out = np.empty_like(x)
        u_out = np.empty_like(u_act)
        for i in range(x.shape[0]):
            xi, ui = one(t0_s, x[i], u_cmd[i], u_act[i], lo[i], hi[i], rate[i], d[:, i, :],
                         build(p[i]), h_s, n_sub)
            x_out[i] = xi
            u_out[i] = ui
        return x_out, u_out

    return step


class Metrics:
    """Online metrics of a batch over the control instants (every array is per member).

    Per bounded channel: the smallest margin to the nearer bound (negative: violated) and the
    time outside; the largest |x - centre| / half-width over the bounded channels (1 = on a
    bound); per referenced channel: RMS and max |error| after ``transient_s``, and the settling
    time (first instant after which |error| stays inside its band; NaN if it never does); per
    input: RMS of the command's deviation from the trim; where the controller reports prescribed
    performance errors and bounds (``err_*``, ``rho_*``), the largest |err| / rho; the largest
    roll or pitch (the margin to a tilt loss). The reference and bounds may be per member.
    """

    def __init__(self, batch: int, bound_names, ref_names, input_names, u_trim: np.ndarray,
                 period_s: float, transient_s: float, bands: dict[str, float]):
        self.bound_names, self.ref_names, self.input_names = bound_names, ref_names, input_names
        self.ref_idx = [REF_INDEX[n] for n in ref_names]
        self.bound_ch = [VEHICLE_CHANNELS[n] for n in bound_names]
        self.ref_ch = [VEHICLE_CHANNELS[n] for n in ref_names]
        self.band = np.array([bands.get(n, DEFAULT_BAND[n]) for n in ref_names])
        self.u_trim, self.dt, self.transient_s = u_trim, period_s, transient_s
        nb, nr, m = len(bound_names), len(ref_names), len(input_names)
        self.min_margin = np.full((batch, nb), np.inf)
        self.violated_s_ch = np.zeros((batch, nb))
        self.violated_s = np.zeros(batch)
        self.bound_ratio = np.zeros(batch)
        self.sum_sq = np.zeros((batch, nr))
        self.max_abs = np.zeros((batch, nr))
        self.n_late = np.zeros(batch)
        self.settle = np.zeros((batch, nr))
        self.effort = np.zeros((batch, m))
        self.steps = np.zeros(batch)
        self.err_rho = np.full(batch, np.nan)
        self.max_tilt = np.zeros(batch)

    def update(self, t_s: float, ned: dict, ref, u: np.ndarray, diag: dict,
               active: np.ndarray) -> None:
        a = active
        if self.bound_names:
            b = ref.bounds
            v = np.stack([ned[f][:, i] for f, i in self.bound_ch], axis=1)
            margin = np.minimum(v - b.lo, b.hi - v)
            self.min_margin[a] = np.minimum(self.min_margin[a], margin[a])
            out = margin < 0.0
            self.violated_s_ch[a] += self.dt * out[a]
            self.violated_s[a] += self.dt * out[a].any(axis=1)
            ratio = np.abs(v - 0.5 * (b.lo + b.hi)) / (0.5 * (b.hi - b.lo))
            self.bound_ratio[a] = np.maximum(self.bound_ratio[a], ratio[a].max(axis=1))
        if self.ref_names:
            refv = np.concatenate([ref.pos_ned_m, ref.euler_rad], axis=-1)[..., self.ref_idx]
            err = np.abs(np.stack([ned[f][:, i] for f, i in self.ref_ch], axis=1) - refv)
            if t_s >= self.transient_s:
                self.sum_sq[a] += err[a] ** 2
                self.max_abs[a] = np.maximum(self.max_abs[a], err[a])
                self.n_late[a] += 1
            outside = err > self.band
            s = self.settle[a]
            s[outside[a]] = np.nan
            s[~outside[a] & np.isnan(s)] = t_s
            self.settle[a] = s
        self.effort[a] += (u[a] - self.u_trim[a]) ** 2
        self.steps[a] += 1
        tilt = np.abs(ned["euler_rad"][:, :2]).max(axis=1)
        self.max_tilt[a] = np.maximum(self.max_tilt[a], tilt[a])
        ratios = [np.abs(v) / diag[f"rho_{k[4:]}"] for k, v in diag.items()
                  if k.startswith("err_") and f"rho_{k[4:]}" in diag]
        if ratios:  # diag values here are (B, k)
            r = np.concatenate(ratios, axis=1).max(axis=1)
            self.err_rho[a] = np.fmax(self.err_rho[a], r[a])

    def rows(self) -> list[dict]:
        out = []
        for i in range(len(self.steps)):
            row = {"sim_s": self.steps[i] * self.dt}
            mm = self.min_margin[i]
            row["violated"] = bool(np.any(mm < 0.0))
            row["max_violation"] = float(max(0.0, -mm.min())) if len(mm) else 0.0
            row["violated_s"] = float(self.violated_s[i])
            row["max_bound_ratio"] = float(self.bound_ratio[i]) if len(mm) else np.nan
            for j, n in enumerate(self.bound_names):
                row[f"min_margin_{n}"] = float(mm[j])
                row[f"violated_s_{n}"] = float(self.violated_s_ch[i, j])
            late = self.n_late[i]
            for j, n in enumerate(self.ref_names):
                row[f"rms_err_{n}"] = float(np.sqrt(self.sum_sq[i, j] / late)) if late else np.nan
                row[f"max_err_{n}"] = float(self.max_abs[i, j]) if late else np.nan
                row[f"settling_s_{n}"] = float(self.settle[i, j])
            for j, n in enumerate(self.input_names):
                row[f"effort_rms_{n}"] = float(np.sqrt(self.effort[i, j] / max(self.steps[i], 1)))
            row["max_err_rho_ratio"] = float(self.err_rho[i])
            row["max_tilt_deg"] = float(np.degrees(self.max_tilt[i]))
            out.append(row)
        return out


REF_INDEX = {n: i for i, n in enumerate(("pos_n_m", "pos_e_m", "pos_d_m", "phi_rad",
                                         "theta_rad", "psi_rad"))}


def _disturbance_block(scs: list[Scenario], t_us: int, period_us: int, h_s: float, n_sub: int,
                       n_steps: int) -> np.ndarray:
    """Each member's disturbance at the RK4 sample instants of the next ``n_steps`` control
    periods, ``(n_steps, 2 n_sub + 1, B, nd)``; the instants are the plant's own."""
    t0 = (t_us + period_us * np.arange(n_steps)) * 1e-6
    times = (t0[:, None] + substep_times_s(0.0, h_s, n_sub)[None, :]).ravel()
    d = np.stack([sc.disturbance.sample(times) for sc in scs], axis=1)
    return np.ascontiguousarray(d.reshape(n_steps, 2 * n_sub + 1, len(scs), -1))


def simulate(scs: list[Scenario], controller: str, duration_s: float, transient_s: float,
             bands: dict[str, float], loss: Loss | None = None, compiled: bool = True
             ) -> list[dict]:
    """Fly ``scs`` (one scenario per member, same model and rates; references and bounds
    shared or each its own) as one batch under a fresh ``controller``; a row of metrics per
    member, with its exit status. A controller that cannot be made, or raises, raises
    ``ControllerFailure`` (see ``evaluate``).
    Over 80 lines: the batch's set-up, its loop over control periods and its rows are one sequence
    over shared arrays."""
    sc0 = scs[0]
    model, traj = sc0.model, sc0.trajectory
    trajs = [sc.trajectory for sc in scs]
    shared = all(tr == traj for tr in trajs[1:])
    period_us, dt_us = sc0.control_period_us, sc0.plant_dt_us
    n_sub, h_s = period_us // dt_us, dt_us * 1e-6
    kp0 = sc0.kernel_params()
    p = np.array([tuple(sc.kernel_params()) for sc in scs], dtype=float)
    lo = np.stack([sc.limits.lo for sc in scs])
    hi = np.stack([sc.limits.hi for sc in scs])
    rate = np.stack([sc.limits.rate_per_s for sc in scs])
    x = np.stack([sc.x0 for sc in scs]).astype(float)
    u_trim = np.stack([np.broadcast_to(sc.u0, (model.n_input,)) for sc in scs]).astype(float)
    u_act = np.clip(u_trim, lo, hi)
    step = member_stepper(model.rates, type(kp0))
    B = len(scs)
    n_steps = int(round(duration_s * 1e6 / period_us))
    acc = Metrics(B, tuple(traj.bounds), tuple(traj.channels), model.input_names, u_trim,
                  period_us * 1e-6, transient_s, bands)
    lost = LossCheck(scs, loss or Loss())
    status = [ExitStatus.COMPLETED.name] * B
    message = [""] * B
    stop_s = np.full(B, np.nan)
    ned = model.to_vehicle_ned(x)
    try:
        ctrl = make_controller(controller, model.name)
        ctrl.reset(0.0, VehicleState(**ned))
    except Exception as exc:
        raise ControllerFailure(f"t = 0 s: {controller} could not start: {exc!r}") from exc
    state = dict(scs=scs, model=model, B=B, n_steps=n_steps, period_us=period_us, n_sub=n_sub,
                 h_s=h_s, x=x, u_act=u_act, lo=lo, hi=hi, rate=rate, acc=acc, lost=lost,
                 status=status, message=message, stop_s=stop_s)
    vmap = vehicle_index_map(model) if compiled else None
    if vmap is not None and hasattr(ctrl, "compiled_loop"):
        _fly_compiled(ctrl.compiled_loop(tuple(traj.bounds)), vmap, trajs, shared, u_trim,
                      [sc.kernel_params() for sc in scs], **state)
    else:
        _fly_python(ctrl, ned, traj, trajs, shared, step, p, **state)
    rows = acc.rows()
    for i, row in enumerate(rows):
        row["status"], row["message"] = status[i], message[i]
        row["lost"], row["stop_s"] = status[i] in LOSS_STATUSES, float(stop_s[i])
    return rows


def _fly_python(ctrl, ned, traj, trajs, shared, step, p, *, scs, model, B, n_steps, period_us,
                n_sub, h_s, x, u_act, lo, hi, rate, acc, lost, status, message, stop_s):
    """``simulate``'s loop in Python, one numpy/numba call per control period: any
    controller (``Controller.update`` on the batch). Fills ``acc``, ``status``, ``message``
    and ``stop_s``. Over 80 lines: one period's sequence of checks, as the compiled loop's."""
    active = np.ones(B, dtype=bool)
    t_us = 0
    dist = None
    for k in range(n_steps):
        if k % DIST_BLOCK == 0:
            dist = _disturbance_block(scs, t_us, period_us, h_s, n_sub,
                                      min(DIST_BLOCK, n_steps - k))
        t_s = t_us * 1e-6
        ref = traj.at(t_s) if shared else stacked_reference(trajs, t_s)
        try:
            cmd, diag = ctrl.update(t_s, VehicleState(**ned), ref)
            u = np.asarray(cmd.u, dtype=float).reshape(B, model.n_input)
        except Exception as exc:
            raise ControllerFailure(f"t = {t_s:.4f} s: {exc!r}") from exc
        bad = active & ~np.isfinite(u).all(axis=1)
        for i in np.nonzero(bad)[0]:
            status[i] = ExitStatus.BAD_COMMAND.name
            message[i] = f"t = {t_s:.4f} s: command {u[i]!r}"
            stop_s[i] = t_s
        active &= ~bad
        acc.update(t_s, ned, ref, u, {n: np.reshape(v, (B, -1)) for n, v in diag.values.items()
                                      if n.startswith(("err_", "rho_"))}, active)
        u_hold = np.where(active[:, None], u, u_act)
        x_new, u_new = step(t_s, x, u_hold, u_act, lo, hi, rate, dist[k % DIST_BLOCK], p, h_s,
                            n_sub)
        t_us += period_us
        t_new = t_us * 1e-6
        finite = np.isfinite(x_new).all(axis=1)
        ned_new = model.to_vehicle_ned(np.where(finite[:, None], x_new, x))
        euler = ned_new["euler_rad"][:, :2]
        singular = finite & (np.abs(euler).max(axis=1) >= 0.5 * np.pi - 1e-3)
        tilted, grounded = lost.check(ned_new)
        tilted &= finite & ~singular
        grounded &= finite & ~singular & ~tilted
        for mask, name in ((~finite, ExitStatus.NONFINITE_STATE.name),
                           (singular, ExitStatus.ATTITUDE_LIMIT.name), (tilted, TILT_LIMIT),
                           (grounded, GROUND_CONTACT)):
            for i in np.nonzero(active & mask)[0]:
                status[i], stop_s[i] = name, t_new
                message[i] = (lost.message(t_new, ned_new, i, name)
                              if name in (TILT_LIMIT, GROUND_CONTACT) else f"t = {t_new:.4f} s")
        active &= finite & ~singular & ~tilted & ~grounded
        x = np.where(active[:, None], x_new, x)
        u_act = np.where(active[:, None], u_new, u_act)
        ned = model.to_vehicle_ned(x)
        if not active.any():
            break


_FIELD_AT = {"pos_ned_m": cp.X_POS, "euler_rad": cp.X_EUL, "flap_rad": cp.X_FLAP}
_STOP_NAMES = {STOP_BAD_COMMAND: ExitStatus.BAD_COMMAND.name,
               STOP_NONFINITE: ExitStatus.NONFINITE_STATE.name,
               STOP_ATTITUDE: ExitStatus.ATTITUDE_LIMIT.name, STOP_TILT: TILT_LIMIT,
               STOP_GROUND: GROUND_CONTACT}


def _fly_compiled(spec: cp.LoopSpec, vmap, trajs, shared, u_trim, kernel_params, *, scs, model,
                  B, n_steps, period_us, n_sub, h_s, x, u_act, lo, hi, rate, acc, lost, status,
                  message, stop_s):
    """``_fly_python``'s loop compiled (``compiled.compile_campaign_loop``), a block of
    ``DIST_BLOCK`` periods of every member per call, for a controller that offers its
    compiled update; the same ``acc``, ``status``, ``message`` and ``stop_s``. A refusal
    raises ``ControllerFailure`` for the batch, as ``Controller.update`` does."""
    fly = compile_campaign_loop(spec.kernels.member, spec.kernels.check,
                                compile_stepper(model.rates).one)
    traj = trajs[0]
    nb = len(traj.bounds)
    codes, params = (pack_trajectory(traj) if shared else pack_trajectories(trajs))
    if shared:
        codes, params = codes[None], params[None]
    rows = pack_metrics(acc)
    bidx = np.array([_FIELD_AT[f] + i for f, i in acc.bound_ch], dtype=np.int64)
    ridx = np.array([_FIELD_AT[f] + i for f, i in acc.ref_ch], dtype=np.int64)
    rref = np.array([cp.R_POS + i if i < 3 else cp.R_EUL + i - 3 for i in acc.ref_idx],
                    dtype=np.int64)
    err_idx, rho_idx = diag_ratio_indices(spec.diag, spec.diag_items)
    loss = np.array([lost.max_tilt_rad, HOP_M, 1.0 if lost.ground else 0.0])
    ground_d = lost.ground_d_m.astype(float) if lost.ground else np.zeros(B)
    airborne = lost.airborne.copy() if lost.ground else np.zeros(B, dtype=bool)
    prec = record_array(kernel_params)
    x, u_act = np.ascontiguousarray(x), np.ascontiguousarray(u_act)
    active = np.ones(B, dtype=bool)
    x_last, u_last = np.empty_like(x), np.empty_like(u_act)
    first, t_prev = spec.first, spec.t_prev_s
    ctrl_nb4 = 4 * nb if spec.takes_bounds else 0
    for k0 in range(0, n_steps, DIST_BLOCK):
        n = min(DIST_BLOCK, n_steps - k0)
        t0_us = k0 * period_us
        dists = _disturbance_block(scs, t0_us, period_us, h_s, n_sub, n)
        t_s = (t0_us + period_us * np.arange(n, dtype=np.int64)) * 1e-6
        refs, bnds = (reference_rows(codes[0], params[0], t_s, True) if shared
                      else (np.empty((1, cp.N_REF)), np.empty((1, 4 * nb))))
        clock = np.array([spec.t_origin_s, t_prev, spec.dt_min_s, spec.dt_max_s])
        k_stop, why, st = fly(n, t0_us, period_us, first, clock, active, x, u_act, lo, hi, rate,
                              prec, h_s, n_sub, vmap, shared, refs, bnds, codes, params, dists,
                              spec.record, spec.aux, spec.z, spec.diag.size, acc.dt,
                              acc.transient_s, bidx, ridx, rref, acc.band, u_trim, err_idx,
                              rho_idx, loss, ground_d, airborne, rows, x_last, u_last, ctrl_nb4)
        first, t_prev = False, float(t_s[-1])
        stopped = np.nonzero(active & (why != STOP_NONE))[0]
        for i in stopped[why[stopped] == STOP_REFUSED]:
            t_fail = float(t_s[k_stop[i]])
            ref = trajs[i].at(t_fail)
            exc = spec.refusal(int(st[i]), VehicleState(**model.to_vehicle_ned(x[i:i + 1])),
                               ref)
            raise ControllerFailure(f"t = {t_fail:.4f} s: {exc!r}") from exc
        if len(stopped):
            ned_last = model.to_vehicle_ned(x_last)
        for i in stopped:
            name = _STOP_NAMES[int(why[i])]
            t_at = float(t_s[k_stop[i]])
            if name == ExitStatus.BAD_COMMAND.name:
                message[i] = f"t = {t_at:.4f} s: command {u_last[i]!r}"
            else:
                t_at = (t0_us + (int(k_stop[i]) + 1) * period_us) * 1e-6
                message[i] = (lost.message(t_at, ned_last, i, name)
                              if name in (TILT_LIMIT, GROUND_CONTACT) else f"t = {t_at:.4f} s")
            status[i], stop_s[i] = name, t_at
        active[stopped] = False
        if not active.any():
            break
    unpack_metrics(acc, rows)


def metrics_of_run(res: RunResult, sc: Scenario, transient_s: float,
                   bands: dict[str, float], loss: Loss | None = None) -> dict:
    """The same metrics for a recorded single run of ``run_closed_loop`` (e.g. a worst sample
    replayed with every signal), fed sample by sample as ``simulate`` does, and stopped where
    ``simulate`` would stop it by the ``Loss`` criteria."""
    traj = sc.trajectory
    acc = Metrics(1, tuple(traj.bounds), tuple(traj.channels), sc.model.input_names,
                  np.broadcast_to(sc.u0, (1, sc.model.n_input)), sc.control_period_us * 1e-6,
                  transient_s, bands)
    lost = LossCheck([sc], loss or Loss())
    active = np.ones(1, dtype=bool)
    keys = [k for k in res.diag if k.startswith(("err_", "rho_"))]
    status, message, stop_s = res.exit.name, res.message, np.nan
    for k in range(len(res.t_s)):
        ned = {f: v[k][None] for f, v in res.ned.items()}
        t_s = float(res.t_s[k])
        if k > 0:
            tilted, grounded = lost.check(ned)
            name = TILT_LIMIT if tilted[0] else GROUND_CONTACT if grounded[0] else None
            if name is not None:
                status, message, stop_s = name, lost.message(t_s, ned, 0, name), t_s
                break
        acc.update(t_s, ned, traj.at(t_s), res.u_cmd[k][None],
                   {n: np.reshape(res.diag[n][k], (1, -1)) for n in keys}, active)
    row = acc.rows()[0]
    row["status"], row["message"] = status, message
    row["lost"], row["stop_s"] = status in LOSS_STATUSES, float(stop_s)
    return row


class ControllerFailure(RuntimeError):
    """The controller raised during ``simulate``: the message has the time and its error."""


def evaluate(scs: list[Scenario], controller: str, duration_s: float, transient_s: float,
             bands: dict[str, float], loss: Loss | None = None) -> list[dict]:
    """``simulate`` the batch; if the controller raises for it, fly each member alone, where
    the exception is that member's CONTROLLER_ERROR (as in ``run_closed_loop``): a lost
    aircraft, recorded in its row, not an error of the batch."""
    def alone(sc):
        try:
            return simulate([sc], controller, duration_s, transient_s, bands, loss)
        except ControllerFailure as exc:
            return [{"status": ExitStatus.CONTROLLER_ERROR.name, "message": str(exc),
                     "lost": True}]

    wall0 = time.perf_counter()
    if len(scs) == 1:
        rows = alone(scs[0])
    else:
        try:
            rows = simulate(scs, controller, duration_s, transient_s, bands, loss)
        except ControllerFailure:
            rows = [row for sc in scs for row in alone(sc)]
    wall = (time.perf_counter() - wall0) / len(scs)
    for row in rows:
        row["wall_s"] = wall
    return rows
