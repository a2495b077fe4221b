"""Prescribed-performance adaptive RBF-NN controller with a barrier-Lyapunov flapping constraint.

Paper: R. Li, M. Chen, Q. Wu, "Robust control for an unmanned helicopter with constrained
flapping dynamics", Chinese Journal of Aeronautics 31(11), 2018, Section 3 and Theorem 1, as
reconstructed in ``shared/spec/paper-cja2018-flapping-ppc.md`` (Sections 1-4). The paper's copy
lost every equation, so each law below is the spec's RECONSTRUCTED form; FOUND are the signal
flow (controls (22), (31), (32), (43); adaptation laws (33), (34), (44); observers (35), (36),
(45)), the gain and constant names, the performance function and its values, the log-type BLF and
beta_b = 0.2 rad.

* Loop 1, Eq. (22) (spec 4.1): errors vartheta = x1 - x1d, x1 = [z, phi, theta, psi] (z up),
  bound rho(t) = (rho0 - rho_inf) exp(-l t) + rho_inf with t counted from ``reset``, transform
  varpi = atanh(vartheta / rho), d varpi/dt = M1 x2 + N1 with M1 = R H, and the virtual law
  x2d = M1^-1 (-K_A varpi - N1) = H^-1 (dx1d/dt + vartheta rho_dot / rho - R^-1 K_A varpi).
  The coupling vector c = M1^T varpi = H^T R varpi is cancelled in loop 2 (RECONSTRUCTED).
* Loop 2a, Eq. (31) (spec 4.2 a): (v, r) -> collective and pedal by inverting the lower
  triangular G_Vr, each smoothly saturated about hover trim, Tr_l(x) = l tanh(x / l), with
  l_Vr = [0.2, 0.1] rad; the pedal row uses the applied (saturated) collective (RECONSTRUCTED).
* Loop 2b, Eq. (32) (spec 4.2 b): (p, q) -> desired flapping x3d = Tr_lpq(B_pq^-1 (...)),
  |a_d|, |b_d| < abar = bbar = l_pq = 0.1 rad (RECONSTRUCTED reading of l_pq).
* Loop 3, Eq. (43) (spec 4.3): cyclic = B_ab^-1 (-f3 - K_ab e3 - W_ab^T S - dhat_ab + dx3d/dt
  - D B_pq^T e_pq / l_ab) with the log-type BLF on e3 = x3 - x3d, |e_a| < alpha_b,
  |e_b| < beta_b, D = diag(k^2 - e^2), nu = e / (k^2 - e^2). The factor D is what keeps the
  actual flapping inside abar + alpha_b (spec 4.3, ablation 7.3). l_ab (spec: 1) is read as a
  weight on the BLF part of V_ab, which puts l_ab on nu in (44) and 1 / l_ab on the coupling
  term (RECONSTRUCTED; at the default 1 both are the identity).
* NN laws (33), (34), (44) (sigma-modification, FOUND); RBF basis, 11 diagonal centres on
  [-2, 2], width 2, W(0) = 0, inputs Z_Vr = [v, r], Z_pq = [p, q, r], Z_ab = [a, b, p, q]
  (RECONSTRUCTED, spec 4.4).
* Observers (35), (36), (45) (spec 4.2, 4.3; form RECONSTRUCTED): first-order nonlinear DOs of
  the lumped term d + (Delta - W^T S), driven by the applied inputs (the command this controller
  sent, held over the step) and the measured flapping, xi(0) = -Lambda x(0).
* dx2d/dt and dx3d/dt: first-order command filters, tau_c = 0.01 s, x2c(0) = x2d(0),
  x3c(0) = x3d(0) (RECONSTRUCTED, spec 4.2).

Discretisation (OURS, the spec integrated the controller continuously with RK4): the controller
runs at its caller's rate with zero-order hold; dt comes from successive ``t_s``, clipped to
[1e-4, 0.05] s, and the first update after ``reset`` integrates nothing. The command filters
use the blocks' exact exponential step; NN weights and observer states take one explicit Euler
step per update, from the previous instant's values to the current one (the blocks' order
"estimate -> law -> step", with the step deferred until dt is known).

Convention: the interface is NED/FRD; ``_z_up`` converts altitude, vertical velocity and the
reference's vertical channel to the paper's z-up once, at this edge. Angles, body rates and
flapping are the same in both. Guards (OURS): |vartheta / rho| is clipped at 1 - 1e-6 by the
transform and |e3| at ``BLF_CLIP`` of its barrier before the barrier terms; both are reported
(``ppf_clipped``, ``blf_clipped``) and never acted in the scenario's runs.

Batch-aware: every state and reference field may carry leading batch axes ``(..., k)``; the
batch shape is fixed at ``reset`` by the state. The nominal model is the flight software's own
copy; its defaults equal the plant's defaults (spec section 2, RECONSTRUCTED).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import ActuatorCmd, Diag, Reference, VehicleState, require_finite
from .nominal import FlappingNominalModel
from .blocks.barrier import barrier_margin, barrier_terms
from .blocks.filters import filter_step
from .blocks.observer import do_estimate, do_rate
from .blocks.prescribed import performance_bound, transform_error
from .blocks.rbf import diagonal_centres, rbf_basis, rbf_output, sigma_modification_rate
from .blocks.saturation import smooth_saturation

INPUT_NAMES = ("delta_lat_rad", "delta_lon_rad", "delta_col_rad", "delta_ped_rad")
DT_MIN_S, DT_MAX_S = 1e-4, 0.05
BLF_CLIP = 0.999
"""Largest |e3| / barrier passed to the barrier terms (a guard: beyond it nu is evaluated at the
clip and ``blf_clipped`` is set)."""

_VR = [0, 3]  # (v, r) columns of x2 = [v, p, q, r]
_PQ = slice(1, 3)  # (p, q) columns of x2


@dataclass(frozen=True)
class PpcNnGains(FlappingNominalModel):
    """Design constants of spec section 4.5 (FOUND: rho0, rho_inf, l, beta_b; the rest
    RECONSTRUCTED) on top of the nominal model. Channel order of K_A and the PPF is
    (z, phi, theta, psi)."""

    rho0_z_m: float = 15.0
    rho0_att_rad: tuple[float, float, float] = (15.0, 15.0, 15.0)
    rho_inf_z_m: float = 1.0
    rho_inf_att_rad: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ppf_decay_per_s: float = 1.0  # l
    k_a_ps: tuple[float, float, float, float] = (2.0, 3.0, 3.0, 2.0)  # K_A
    k_vr_ps: tuple[float, float] = (3.0, 5.0)  # K_Vr
    k_pq_ps: tuple[float, float] = (10.0, 10.0)  # K_pq
    k_ab_ps: tuple[float, float] = (20.0, 20.0)  # k_a, k_b
    flap_cmd_limit_rad: float = 0.1  # l_pq = abar = bbar
    col_limit_rad: float = 0.2  # l_col, about trim
    ped_limit_rad: float = 0.1  # l_ped, about trim
    alpha_b_rad: float = 0.2  # BLF bound on e_a
    beta_b_rad: float = 0.2  # BLF bound on e_b
    blf_weight: float = 1.0  # l_ab
    nn_gain_vr: float = 2.0  # Gamma_Vr (scalar x I)
    nn_gain_pq: float = 2.0
    nn_gain_ab: float = 0.5
    nn_sigma_vr: float = 0.5
    nn_sigma_pq: float = 0.5
    nn_sigma_ab: float = 0.5
    nn_nodes: int = 11
    nn_centre_lo: float = -2.0
    nn_centre_hi: float = 2.0
    nn_width: float = 2.0
    do_gain_vr_ps: float = 10.0  # Lambda_Vr (scalar x I)
    do_gain_pq_ps: float = 10.0
    do_gain_ab_ps: float = 20.0
    cmd_filter_tau_s: float = 0.01  # tau_c


def stack_last(*cols):
    """Stack same-shaped channel arrays ``(...)`` into ``(..., k)`` (np.stack(cols, -1) without
    its per-call overhead, which matters at one helicopter)."""
    out = np.empty(np.shape(cols[0]) + (len(cols),))
    for i, c in enumerate(cols):
        out[..., i] = c
    return out


def _z_up(down):
    """NED down -> the paper's z-up altitude (and back): the controller's one conversion."""
    return -down


class NominalMatrices:
    """Matrices of the nominal model, inverted once (no np.linalg per update)."""

    def __init__(self, m: FlappingNominalModel):
        self.g_mps2 = m.g_mps2
        self.zcol_per_mass = m.z_col_n_per_rad / m.mass_kg
        self.n_col, self.n_ped = m.n_col_radps2_per_rad, m.n_ped_radps2_per_rad
        self.inv_tau = 1.0 / m.flap_tau_s
        self.b_pq = np.array([[m.l_a_ps2, m.l_b_ps2], [m.m_a_ps2, m.m_b_ps2]])
        self.b_pq_inv = np.linalg.inv(self.b_pq)
        self.b_ab = np.array([[m.a_lat, m.a_lon], [m.b_lat, m.b_lon]]) / m.flap_tau_s
        self.b_ab_inv = np.linalg.inv(self.b_ab)
        self.col_trim_rad = m.mass_kg * m.g_mps2 / m.z_col_n_per_rad
        self.ped_trim_rad = -self.n_col * self.col_trim_rad / self.n_ped


class PaperFrame:
    """The measured state and the loop-1 reference in the paper's frame (z up), ``(..., k)``.

    x1 = [z, phi, theta, psi], x2 = [v, p, q, r], x3 = [a, b], x1d, dx1d = dx1d/dt, and the
    Euler trigonometry H(phi, theta) needs.
    """

    __slots__ = ("x1", "x2", "x3", "x1d", "dx1d", "sphi", "cphi", "sth", "cth", "tth")

    def __init__(self, x: VehicleState, ref: Reference):
        self.x1 = np.concatenate([_z_up(x.pos_ned_m[..., 2:3]), x.euler_rad], -1)
        self.x2 = np.concatenate([_z_up(x.vel_ned_mps[..., 2:3]), x.omega_frd_radps], -1)
        self.x3 = np.asarray(x.flap_rad, dtype=float)
        self.x1d = np.concatenate([_z_up(ref.pos_ned_m[..., 2:3]), ref.euler_rad], -1)
        self.dx1d = np.concatenate([_z_up(ref.vel_ned_mps[..., 2:3]), ref.euler_rate_radps], -1)
        phi, theta = self.x1[..., 1], self.x1[..., 2]
        self.sphi, self.cphi = np.sin(phi), np.cos(phi)
        self.sth, self.cth = np.sin(theta), np.cos(theta)
        self.tth = self.sth / self.cth

    def tracking_error(self):
        """vartheta = x1 - x1d, the yaw error wrapped to [-pi, pi), (..., 4)."""
        err = self.x1 - self.x1d
        err[..., 3] = np.remainder(err[..., 3] + np.pi, 2.0 * np.pi) - np.pi
        return err

    def h_inv(self, y):
        """H^-1 y = [y_v, W^-1 (phi, theta) y_euler] for y (..., 4): Euler rates -> body rates."""
        y0, y1, y2, y3 = y[..., 0], y[..., 1], y[..., 2], y[..., 3]
        return stack_last(y0, y1 - self.sth * y3,
                          self.cphi * y2 + self.sphi * self.cth * y3,
                          -self.sphi * y2 + self.cphi * self.cth * y3)

    def h_t(self, y):
        """H^T y = [y_v, W(phi, theta)^T y_euler] for y (..., 4) (the loop-1 coupling vector)."""
        y0, y1, y2, y3 = y[..., 0], y[..., 1], y[..., 2], y[..., 3]
        sphi, cphi, tth, cth = self.sphi, self.cphi, self.tth, self.cth
        return stack_last(y0, y1,
                          sphi * tth * y1 + cphi * y2 + sphi / cth * y3,
                          cphi * tth * y1 - sphi * y2 + cphi / cth * y3)


_STATE_FIELDS = ("pos_ned_m", "vel_ned_mps", "euler_rad", "omega_frd_radps", "flap_rad")
_REF_FIELDS = ("pos_ned_m", "vel_ned_mps", "acc_ned_mps2", "euler_rad", "euler_rate_radps",
               "euler_acc_radps2")


def check_inputs(who: str, t_s: float, x: VehicleState, ref: Reference | None = None) -> None:
    """ValueError for a non-finite time, state or reference (the contract's refusal); every
    field is checked, used or not, in one check per record."""
    require_finite(f"{who}: time", t_s)
    require_finite(f"{who}: state {_STATE_FIELDS}",
                   np.concatenate([getattr(x, f) for f in _STATE_FIELDS], -1))
    if ref is not None:
        require_finite(f"{who}: reference {_REF_FIELDS}",
                       np.concatenate([getattr(ref, f) for f in _REF_FIELDS], -1))


def check_positive(who: str, gains, names: tuple[str, ...], allow_zero: tuple[str, ...] = ()):
    """ValueError unless each named gains field (a number or tuple) is finite and > 0 (>= 0 for
    the names in ``allow_zero``)."""
    for name in names:
        v = np.asarray(getattr(gains, name), dtype=float)
        ok = np.all(np.isfinite(v)) and np.all(v >= 0.0 if name in allow_zero else v > 0.0)
        if not ok:
            rule = ">= 0" if name in allow_zero else "> 0"
            raise ValueError(f"{who}: {name} must be finite and {rule}, got {v!r}")


def batch_shape_of(who: str, x: VehicleState) -> tuple[int, ...]:
    """The state's batch shape; ValueError if its fields disagree."""
    shapes = {x.pos_ned_m.shape[:-1], x.vel_ned_mps.shape[:-1], x.euler_rad.shape[:-1],
              x.omega_frd_radps.shape[:-1], x.flap_rad.shape[:-1]}
    if len(shapes) != 1:
        raise ValueError(f"{who}: state fields have different batch shapes {sorted(shapes)}")
    return shapes.pop()


class PpcNnController:
    """Prescribed-performance NN/DO backstepping with a BLF flapping loop (paper Eqs. (22), (31)
    -(36), (43)-(45)); see the module docstring.

    Parameters
    ----------
    gains : PpcNnGains, optional
        Design constants and nominal model (defaults: spec section 4.5 and section 2).
    """

    input_names = INPUT_NAMES

    def __init__(self, gains: PpcNnGains | None = None):
        self.gains = g = gains or PpcNnGains()
        # NN and observer gains may be 0 (switches the network / observer off, for ablations)
        check_positive("PpcNnGains", g, (
            "mass_kg", "flap_tau_s", "z_col_n_per_rad", "k_a_ps", "k_vr_ps", "k_pq_ps",
            "k_ab_ps", "flap_cmd_limit_rad", "col_limit_rad", "ped_limit_rad", "alpha_b_rad",
            "beta_b_rad", "blf_weight", "nn_nodes", "nn_width", "cmd_filter_tau_s",
            "nn_gain_vr", "nn_gain_pq", "nn_gain_ab", "nn_sigma_vr", "nn_sigma_pq",
            "nn_sigma_ab", "do_gain_vr_ps", "do_gain_pq_ps", "do_gain_ab_ps"),
            allow_zero=("nn_gain_vr", "nn_gain_pq", "nn_gain_ab", "nn_sigma_vr", "nn_sigma_pq",
                        "nn_sigma_ab", "do_gain_vr_ps", "do_gain_pq_ps", "do_gain_ab_ps"))
        self._nom = NominalMatrices(g)
        self._rho0 = np.array([g.rho0_z_m, *g.rho0_att_rad])
        self._rho_inf = np.array([g.rho_inf_z_m, *g.rho_inf_att_rad])
        performance_bound(0.0, self._rho0, self._rho_inf, g.ppf_decay_per_s)  # checks values
        self._k_a = np.array(g.k_a_ps, dtype=float)
        self._k_vr = np.array(g.k_vr_ps, dtype=float)
        self._k_pq = np.array(g.k_pq_ps, dtype=float)
        self._k_ab = np.array(g.k_ab_ps, dtype=float)
        self._blf_bound = np.array([g.alpha_b_rad, g.beta_b_rad])
        self._filter_gain_per_s = 1.0 / g.cmd_filter_tau_s
        self._f_vr = np.array([-g.g_mps2, 0.0])  # F_Vr, z up
        self._centres = {n: diagonal_centres(g.nn_nodes, n, g.nn_centre_lo, g.nn_centre_hi)
                         for n in (2, 3, 4)}
        self._t_reset_s: float | None = None

    # -- lifecycle ----------------------------------------------------------------------------
    def reset(self, t_s: float, x: VehicleState) -> None:
        """Start a run at ``t_s`` (the PPF's time origin): W = 0, zero observer estimates."""
        batch = batch_shape_of("PpcNnController.reset", x)
        check_inputs("PpcNnController.reset", t_s, x)
        g = self.gains
        self._batch = batch
        self._t_reset_s = self._t_prev_s = float(t_s)
        n = g.nn_nodes
        self._w_vr = np.zeros(self._batch + (n, 2))
        self._w_pq = np.zeros(self._batch + (n, 2))
        self._w_ab = np.zeros(self._batch + (n, 2))
        x2 = np.concatenate([_z_up(x.vel_ned_mps[..., 2:3]), x.omega_frd_radps], -1)
        self._xi_vr = -g.do_gain_vr_ps * x2[..., _VR]
        self._xi_pq = -g.do_gain_pq_ps * x2[..., _PQ]
        self._xi_ab = -g.do_gain_ab_ps * np.asarray(x.flap_rad, dtype=float)
        self._x2c = self._x3c = None  # command filters start at their inputs (first update)
        self._pending = None  # what the next update integrates over its dt

    def _integrate(self, dt_s: float) -> None:
        """One explicit Euler step of the NN weights and observers from the previous update."""
        g, p = self.gains, self._pending
        self._w_vr = self._w_vr + dt_s * sigma_modification_rate(
            self._w_vr, p["s_vr"], p["e_vr"], g.nn_gain_vr, g.nn_sigma_vr)
        self._w_pq = self._w_pq + dt_s * sigma_modification_rate(
            self._w_pq, p["s_pq"], p["e_pq"], g.nn_gain_pq, g.nn_sigma_pq)
        self._w_ab = self._w_ab + dt_s * sigma_modification_rate(
            self._w_ab, p["s_ab"], p["e_ab"], g.nn_gain_ab, g.nn_sigma_ab)
        self._xi_vr = self._xi_vr + dt_s * do_rate(self._xi_vr, p["x_vr"], p["f_vr"],
                                                   g.do_gain_vr_ps)
        self._xi_pq = self._xi_pq + dt_s * do_rate(self._xi_pq, p["x_pq"], p["f_pq"],
                                                   g.do_gain_pq_ps)
        self._xi_ab = self._xi_ab + dt_s * do_rate(self._xi_ab, p["x_ab"], p["f_ab"],
                                                   g.do_gain_ab_ps)

    # -- one control instant ------------------------------------------------------------------
    def update(self, t_s: float, x: VehicleState, ref: Reference) -> tuple[ActuatorCmd, Diag]:
        """Command ``(..., 4)`` in ``input_names`` order and the diagnostics at ``t_s``."""
        who = "PpcNnController.update"
        if self._t_reset_s is None:
            raise RuntimeError(f"{who} called before reset")
        batch = batch_shape_of(who, x)
        if batch != self._batch:
            raise ValueError(f"{who}: state batch shape {batch}, expected {self._batch} (set at "
                             f"reset)")
        check_inputs(who, t_s, x, ref)
        fr = PaperFrame(x, ref)
        x2, x3 = fr.x2, fr.x3
        err = fr.tracking_error()
        if err.shape != self._batch + (4,):
            raise ValueError(f"{who}: reference batch does not broadcast to the state's "
                             f"{self._batch}")
        g, nom = self.gains, self._nom
        first = self._pending is None
        dt_s = min(max(t_s - self._t_prev_s, DT_MIN_S), DT_MAX_S)
        self._t_prev_s = float(t_s)
        if not first:  # advance NN weights and observers from the previous update to t_s
            self._integrate(dt_s)

        # loop 1: prescribed performance, virtual law (22)
        bound = performance_bound(t_s - self._t_reset_s, self._rho0, self._rho_inf,
                                  g.ppf_decay_per_s)
        tr = transform_error(err, bound.rho)
        varpi, r_fac = tr.varpi, tr.r
        x2d = fr.h_inv(fr.dx1d + err * (bound.rho_dot / bound.rho) - self._k_a * varpi / r_fac)
        coupling = fr.h_t(r_fac * varpi)  # c = M1^T varpi = H^T R varpi

        # command filter for dx2d/dt
        if first:
            self._x2c, x2d_dot = x2d, np.zeros_like(x2d)
        else:
            self._x2c, x2d_dot = filter_step(self._x2c, x2d, self._filter_gain_per_s, dt_s)
        e2 = x2 - x2d

        # loop 2a: (v, r) -> collective, pedal (31), saturated about trim
        z_vr = x2[..., _VR]
        e_vr = e2[..., _VR]
        s_vr = rbf_basis(z_vr, self._centres[2], g.nn_width)
        nn_vr = rbf_output(self._w_vr, s_vr)
        dhat_vr = do_estimate(self._xi_vr, z_vr, g.do_gain_vr_ps)
        w_vr = (-self._f_vr - self._k_vr * e_vr - nn_vr - dhat_vr + x2d_dot[..., _VR]
                - coupling[..., _VR])
        g_v = nom.zcol_per_mass * fr.cphi * fr.cth
        u_col = w_vr[..., 0] / g_v
        d_col = nom.col_trim_rad + smooth_saturation(u_col - nom.col_trim_rad, g.col_limit_rad)
        u_ped = (w_vr[..., 1] - nom.n_col * d_col) / nom.n_ped
        d_ped = nom.ped_trim_rad + smooth_saturation(u_ped - nom.ped_trim_rad, g.ped_limit_rad)

        # loop 2b: (p, q) -> desired flapping (32), tanh-saturated to abar = bbar
        pq = x2[..., _PQ]
        e_pq = e2[..., _PQ]
        s_pq = rbf_basis(x2[..., 1:4], self._centres[3], g.nn_width)
        nn_pq = rbf_output(self._w_pq, s_pq)
        dhat_pq = do_estimate(self._xi_pq, pq, g.do_gain_pq_ps)
        u_pq = (-self._k_pq * e_pq - nn_pq - dhat_pq + x2d_dot[..., _PQ]
                - coupling[..., _PQ]) @ nom.b_pq_inv.T
        x3d = smooth_saturation(u_pq, g.flap_cmd_limit_rad)

        # command filter for dx3d/dt
        if first:
            self._x3c, x3d_dot = x3d, np.zeros_like(x3d)
        else:
            self._x3c, x3d_dot = filter_step(self._x3c, x3d, self._filter_gain_per_s, dt_s)

        # loop 3: flapping with the log-type BLF (43)
        e3 = x3 - x3d
        lim = BLF_CLIP * self._blf_bound
        blf = barrier_terms(np.clip(e3, -lim, lim), self._blf_bound)
        z_ab = np.concatenate([x3, pq], -1)
        s_ab = rbf_basis(z_ab, self._centres[4], g.nn_width)
        nn_ab = rbf_output(self._w_ab, s_ab)
        dhat_ab = do_estimate(self._xi_ab, x3, g.do_gain_ab_ps)
        f3 = stack_last(-x2[..., 2] - nom.inv_tau * x3[..., 0],
                        -x2[..., 1] - nom.inv_tau * x3[..., 1])
        cyc = (-f3 - self._k_ab * e3 - nn_ab - dhat_ab + x3d_dot
               - blf.gap * (e_pq @ nom.b_pq) / g.blf_weight) @ nom.b_ab_inv.T

        # what the next update integrates (inputs as sent, held over the step)
        self._pending = {
            "s_vr": s_vr, "e_vr": e_vr, "s_pq": s_pq, "e_pq": e_pq,
            "s_ab": s_ab, "e_ab": g.blf_weight * blf.nu,
            "x_vr": z_vr, "x_pq": pq, "x_ab": x3,
            "f_vr": stack_last(-nom.g_mps2 + g_v * d_col,
                               nom.n_col * d_col + nom.n_ped * d_ped) + nn_vr,
            "f_pq": x3 @ nom.b_pq.T + nn_pq,
            "f_ab": f3 + cyc @ nom.b_ab.T + nn_ab,
        }

        u = stack_last(cyc[..., 0], cyc[..., 1], d_col, d_ped)
        ratio = np.abs(err) / bound.rho
        rho = np.broadcast_to(bound.rho, err.shape)
        diag = Diag({
            "err_z_m": err[..., 0], "err_phi_rad": err[..., 1], "err_theta_rad": err[..., 2],
            "err_psi_rad": err[..., 3],
            "rho_z_m": rho[..., 0], "rho_phi_rad": rho[..., 1], "rho_theta_rad": rho[..., 2],
            "rho_psi_rad": rho[..., 3],
            "ratio_z": ratio[..., 0], "ratio_phi": ratio[..., 1], "ratio_theta": ratio[..., 2],
            "ratio_psi": ratio[..., 3],
            "varpi": varpi, "ppf_clipped": tr.clipped.any(-1),
            "vel_d_up_mps": x2d[..., 0], "omega_d_frd_radps": x2d[..., 1:],
            "err_vel_up_mps": e2[..., 0], "err_omega_frd_radps": e2[..., 1:],
            "col_unsat_rad": u_col, "ped_unsat_rad": u_ped,
            "flap_d_unsat_rad": u_pq, "flap_d_rad": x3d, "flap_err_rad": e3,
            "blf_margin_rad": barrier_margin(e3, self._blf_bound),
            "blf_clipped": (np.abs(e3) > lim).any(-1),
            "nn_norm_vr": np.sqrt(np.einsum("...ij,...ij->...", self._w_vr, self._w_vr)),
            "nn_norm_pq": np.sqrt(np.einsum("...ij,...ij->...", self._w_pq, self._w_pq)),
            "nn_norm_ab": np.sqrt(np.einsum("...ij,...ij->...", self._w_ab, self._w_ab)),
            "dhat_vr_mps2_radps2": dhat_vr, "dhat_pq_radps2": dhat_pq,
            "dhat_ab_radps": dhat_ab,
        })
        return ActuatorCmd(u, self.input_names), diag
