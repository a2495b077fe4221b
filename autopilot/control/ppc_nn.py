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
  sent, held over the step) and the measured flapping, xi(0) = -Lambda x(0). The network outputs
  W^T S are reported (``nn_vr_mps2_radps2``, ``nn_pq_radps2``, ``nn_ab_radps``), so that
  d_hat + W^T S can be compared with d + Delta.
* dx2d/dt and dx3d/dt: first-order command filters, tau_c = 0.01 s, x2c(0) = x2d(0),
  x3c(0) = x3d(0) (RECONSTRUCTED, spec 4.2).

Discretisation (OURS, the spec integrated the controller continuously with RK4): the controller
runs at its caller's rate with zero-order hold; dt comes from successive ``t_s``, clipped to
[1e-4, 0.05] s, and the first update after ``reset`` integrates nothing. The command filters
use the blocks' exact exponential step. The observers and the NN weight laws are stepped with
``blocks.discretise``'s exact discretisation of their linear parts: each DO integrates its
estimate's dynamics ``d(d_hat)/dt = Lambda (m - d_hat)`` exactly, with the lumped disturbance
``m = dx/dt - f_nom - W^T S`` held at its step mean, ``(x_k - x_{k-1}) / dt`` (exact) minus the
trapezoid mean of the nominal dynamics at the last sample and here (both under the command held
over the period, the network output at its own sample); each weight law integrates the leakage
exactly and holds ``Gamma S e^T`` at its trapezoid mean. Each network and observer is advanced
just before its output is used, once this sample's loop error, basis and network output are
known (W_Vr, DO_Vr after e_Vr; W_pq, DO_pq after e_pq; W_ab, DO_ab after nu). Why: the explicit
Euler step used before, with the last sample's rates, biased the estimates by about (dt/2) times
the rate of change of f_nom, which the cyclic spikes after each square-wave switch make large:
measured against the continuous-time observers driven by the true lumped term, the Euler DOs
deviated by up to 3.9x (1 kHz) and 16x (250 Hz) a band of 5 % of that term's peak (rms 6 % and
27 % of its rms value, pq loop); this step keeps the deviation below 0.5x (1 kHz) and 2x
(250 Hz) of the band, what is left being the plant's cyclic slew limit (OURS) that the spikes
reach within a period while the observers take the command as applied.

Convention: the interface is NED/FRD; ``_z_up`` converts altitude, vertical velocity and the
reference's vertical channel to the paper's z-up once, at this edge. Angles, body rates and
flapping are the same in both. Guards (OURS): |vartheta / rho| is clipped at 1 - 1e-6 by the
transform and |e3| at ``BLF_CLIP`` of its barrier before the barrier terms; both are reported
(``ppf_clipped``, ``blf_clipped``) and never acted in the scenario's runs.

Batch-aware: every state and reference field may carry leading batch axes ``(..., k)``; the
batch shape is fixed at ``reset`` by the state. The nominal model is the flight software's own
copy; its defaults equal the plant's defaults (spec section 2, RECONSTRUCTED).

Compiled (OURS, implementation): the per-tick math above is written once, in the member that
``make_ppc_member`` makes, a numba-compiled function of one helicopter over flat float64 arrays
(the blocks' jit-callable kernels do the blocks' math); a batch runs it on each member in a
``prange`` loop, so a batch member equals the single controller bit for bit.
``PpcNnController`` is the thin wrapper that keeps the contract (checks, packing, ``Diag``:
``_compiled.CompiledController``, the one wrapper of every compiled controller).
The member has two seams, loop 1's bound and a look at the inputs' saturation excess: this
controller's ``ppc_member`` passes the paper's rho(t) unchanged and ignores the excess, so its
arithmetic is the paper's laws above and nothing else; the variant ``ppc_nn_sat`` (OURS, its own
file) passes its saturation-widened bound through the same seams.

One file (about 580 lines) because it is one paper's controller and its baseline, which share
the cascade; its blocks live in ``blocks/``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from . import _compiled as cp
from ._jit_cache import jit
from ._compiled import R_EUL, R_EUL_RATE, R_POS, R_VEL, X_EUL, X_FLAP, X_OMEGA, X_POS, X_VEL
from .gain_params import PpcNnGainParams, Retunable, shift_estimate
from .nominal import FlappingNominalModel
from .blocks.barrier import barrier_kernel, barrier_margin_kernel
from .blocks.filters import dsc_filter
from .blocks.discretise import zoh1_coefficients_kernel
from .blocks.observer import do_estimate_kernel, do_step_kernel
from .blocks.prescribed import performance_bound, performance_bound_kernel, transform_error_kernel
from .blocks.rbf import (diagonal_centres, rbf_basis_into, rbf_output_into,
                         sigma_modification_step_kernel, weight_norm_kernel)
from .blocks.saturation import smooth_saturation_kernel

INPUT_NAMES = ("delta_lat_rad", "delta_lon_rad", "delta_col_rad", "delta_ped_rad")
BLF_CLIP = 0.999
"""Largest |e3| / barrier passed to the barrier terms (a guard: beyond it nu is evaluated at the
clip and ``blf_clipped`` is set)."""

_T = PpcNnGainParams().changes()  # the gains' defaults: the parameter table's (PPC_*)


@dataclass(frozen=True)
class RbfNetworkGains:
    """The constants of the (p, q) and flapping networks, laws (34) and (44), and of every
    network's basis (spec 4.4, 4.5, RECONSTRUCTED); the 6-DOF controller's networks take them
    over (``ppc_nn_6dof``)."""

    nn_gain_pq: float = _T["nn_gain_pq"]  # Gamma_pq (scalar x I)
    nn_gain_ab: float = _T["nn_gain_ab"]
    nn_sigma_pq: float = 0.5
    nn_sigma_ab: float = 0.5
    nn_nodes: int = 11
    nn_centre_lo: float = -2.0
    nn_centre_hi: float = 2.0
    nn_width: float = 2.0


@dataclass(frozen=True)
class PpcNnGains(FlappingNominalModel, RbfNetworkGains):
    """Design constants of spec section 4.5 (FOUND: rho0, rho_inf, l, beta_b; the rest
    RECONSTRUCTED) on top of the nominal model, and the networks' (``RbfNetworkGains``).
    Channel order of K_A and the PPF is (z, phi, theta, psi)."""

    rho0_z_m: float = _T["rho0_z_m"]
    rho0_att_rad: tuple[float, float, float] = _T["rho0_att_rad"]
    rho_inf_z_m: float = _T["rho_inf_z_m"]
    rho_inf_att_rad: tuple[float, float, float] = _T["rho_inf_att_rad"]
    ppf_decay_per_s: float = _T["ppf_decay_per_s"]  # l
    k_a_ps: tuple[float, float, float, float] = _T["k_a_ps"]  # K_A
    k_vr_ps: tuple[float, float] = _T["k_vr_ps"]  # K_Vr
    k_pq_ps: tuple[float, float] = _T["k_pq_ps"]  # K_pq
    k_ab_ps: tuple[float, float] = _T["k_ab_ps"]  # k_a, k_b
    flap_cmd_limit_rad: float = 0.1  # l_pq = abar = bbar
    col_limit_rad: float = 0.2  # l_col, about trim
    ped_limit_rad: float = 0.1  # l_ped, about trim
    alpha_b_rad: float = 0.2  # BLF bound on e_a
    beta_b_rad: float = 0.2  # BLF bound on e_b
    blf_weight: float = 1.0  # l_ab
    nn_gain_vr: float = _T["nn_gain_vr"]  # Gamma_Vr (scalar x I)
    nn_sigma_vr: float = 0.5
    do_gain_vr_ps: float = _T["do_gain_vr_ps"]  # Lambda_Vr (scalar x I)
    do_gain_pq_ps: float = _T["do_gain_pq_ps"]
    do_gain_ab_ps: float = _T["do_gain_ab_ps"]
    cmd_filter_tau_s: float = _T["cmd_filter_tau_s"]  # tau_c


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

    def record_values(self) -> dict:
        """The fields the compiled functions read (``nom_*``)."""
        return {"nom_g_mps2": self.g_mps2, "nom_zcol_per_mass": self.zcol_per_mass,
                "nom_n_col": self.n_col, "nom_n_ped": self.n_ped, "nom_inv_tau": self.inv_tau,
                "nom_b_pq": self.b_pq, "nom_b_pq_inv": self.b_pq_inv, "nom_b_ab": self.b_ab,
                "nom_b_ab_inv": self.b_ab_inv, "nom_col_trim_rad": self.col_trim_rad,
                "nom_ped_trim_rad": self.ped_trim_rad}


# -- the paper's frame (z up) and H(phi, theta), shared with the backstepping baseline ----------
@register_jitable
def paper_frame(xin, ref):
    """x1 = [z, phi, theta, psi], x2 = [v, p, q, r], x3 = [a, b], x1d, dx1d (z up: ``-down``,
    the controller's one conversion) from the packed NED state and reference."""
    x1 = (-xin[X_POS + 2], xin[X_EUL], xin[X_EUL + 1], xin[X_EUL + 2])
    x2 = (-xin[X_VEL + 2], xin[X_OMEGA], xin[X_OMEGA + 1], xin[X_OMEGA + 2])
    x3 = (xin[X_FLAP], xin[X_FLAP + 1])
    x1d = (-ref[R_POS + 2], ref[R_EUL], ref[R_EUL + 1], ref[R_EUL + 2])
    dx1d = (-ref[R_VEL + 2], ref[R_EUL_RATE], ref[R_EUL_RATE + 1], ref[R_EUL_RATE + 2])
    return x1, x2, x3, x1d, dx1d


@register_jitable
def tracking_error(x1, x1d):
    """vartheta = x1 - x1d, the yaw error wrapped to [-pi, pi)."""
    return (x1[0] - x1d[0], x1[1] - x1d[1], x1[2] - x1d[2],
            np.remainder(x1[3] - x1d[3] + np.pi, 2.0 * np.pi) - np.pi)


@register_jitable
def h_inv(sphi, cphi, sth, cth, y):
    """H^-1 y = [y_v, W^-1(phi, theta) y_euler]: Euler rates -> body rates."""
    return (y[0], y[1] - sth * y[3], cphi * y[2] + sphi * cth * y[3],
            -sphi * y[2] + cphi * cth * y[3])


@register_jitable
def h_t(sphi, cphi, sth, cth, y):
    """H^T y = [y_v, W(phi, theta)^T y_euler] (the loop-1 coupling vector)."""
    tth = sth / cth
    return (y[0], y[1], sphi * tth * y[1] + cphi * y[2] + sphi / cth * y[3],
            cphi * tth * y[1] - sphi * y[2] + cphi / cth * y[3])


# -- per-member state vector of the compiled controller ----------------------------------------
N_TMP = 24  # scratch of ppc_member: y, rv, x2d_dot (4 each), nn (6), nu, gap, x3d_dot (2 each)


@register_jitable
def state_layout(n_nodes):
    """Offsets in the state vector (o_w, o_drive, o_xi, o_x0, o_f0, o_u, o_x2c, o_x3c, o_s,
    o_tmp, size): W (3, N, 2) [vr, pq, ab]; each law's drive S e^T at the last update (3, N, 2);
    the observers xi (6) [vr, pq, ab], their observed states and nominal dynamics (inputs as
    sent) at the last update (6 each); the last command (4); the command filters x2c (4), x3c
    (2); and scratch: the bases S (3, N) and ``N_TMP`` temporaries (no allocation per
    update). The last-update values start the next step's trapezoid (``blocks.discretise``)."""
    w = 6 * n_nodes
    o_xi = 2 * w
    o_s = o_xi + 28
    return (0, w, o_xi, o_xi + 6, o_xi + 12, o_xi + 18, o_xi + 22, o_xi + 26, o_s,
            o_s + 3 * n_nodes, o_s + 3 * n_nodes + N_TMP)


DIAG = cp.DiagLayout([
    ("err_z_m", 0), ("err_phi_rad", 0), ("err_theta_rad", 0), ("err_psi_rad", 0),
    ("rho_z_m", 0), ("rho_phi_rad", 0), ("rho_theta_rad", 0), ("rho_psi_rad", 0),
    ("ratio_z", 0), ("ratio_phi", 0), ("ratio_theta", 0), ("ratio_psi", 0),
    ("varpi", 4), ("ppf_clipped", 0),
    ("vel_d_up_mps", 0), ("omega_d_frd_radps", 3), ("err_vel_up_mps", 0),
    ("err_omega_frd_radps", 3),
    ("col_unsat_rad", 0), ("ped_unsat_rad", 0),
    ("flap_d_unsat_rad", 2), ("flap_d_rad", 2), ("flap_err_rad", 2),
    ("blf_margin_rad", 2), ("blf_clipped", 0),
    ("nn_norm_vr", 0), ("nn_norm_pq", 0), ("nn_norm_ab", 0),
    ("dhat_vr_mps2_radps2", 2), ("dhat_pq_radps2", 2), ("dhat_ab_radps", 2),
    ("nn_vr_mps2_radps2", 2), ("nn_pq_radps2", 2), ("nn_ab_radps", 2),
], kinds={"ppf_clipped": bool, "blf_clipped": bool})
_D = {k: (v.start if isinstance(v, slice) else v) for k, v in DIAG.index.items()}
D_ERR, D_RHO, D_RATIO, D_VARPI = _D["err_z_m"], _D["rho_z_m"], _D["ratio_z"], _D["varpi"]
D_PPF_CLIP, D_VEL_D, D_OMEGA_D = _D["ppf_clipped"], _D["vel_d_up_mps"], _D["omega_d_frd_radps"]
D_E_VEL, D_E_OMEGA = _D["err_vel_up_mps"], _D["err_omega_frd_radps"]
D_COL_U, D_PED_U, D_FLAP_DU = _D["col_unsat_rad"], _D["ped_unsat_rad"], _D["flap_d_unsat_rad"]
D_FLAP_D, D_FLAP_E, D_BLF_M = _D["flap_d_rad"], _D["flap_err_rad"], _D["blf_margin_rad"]
D_BLF_CLIP, D_NN_NORM = _D["blf_clipped"], _D["nn_norm_vr"]  # nn norms: vr, pq, ab
D_DHAT = _D["dhat_vr_mps2_radps2"]  # vr (2), pq (2), ab (2), contiguous
D_NN = _D["nn_vr_mps2_radps2"]  # W^T S of vr (2), pq (2), ab (2), contiguous
N_DIAG = DIAG.size


@register_jitable
def adapt_weights(w, drive0, basis, err, gain, coef, first):
    """Advance one network's weights W (N, 2) from the last update to this one (the law's exact
    step, ``rbf.sigma_modification_step_kernel``, between the drive S e^T at the last update,
    ``drive0``, and this one's, ``basis`` S (N,) times ``err`` e (2,)), then store this drive in
    ``drive0`` for the next step. The first update after reset only stores."""
    for j in range(w.shape[0]):
        for m in range(2):
            drive1 = basis[j] * err[m]
            if not first:
                w[j, m] = sigma_modification_step_kernel(w[j, m], drive0[j, m], drive1, gain,
                                                         coef)
            drive0[j, m] = drive1


@register_jitable
def advance_observer(z, o_xi, o_x0, o_f0, i, x1, f1, gain, dt_s, coef, first):
    """Advance DO channel i's xi from the last update to this one (``observer.do_step_kernel``:
    x and f_nom at the last update, stored, and now, ``x1`` and ``f1`` = f_nom at this state
    under the last command) and return its estimate d_hat here."""
    if not first:
        z[o_xi + i] = do_step_kernel(z[o_xi + i], z[o_x0 + i], z[o_f0 + i], x1, f1, gain, dt_s,
                                     coef)
    return do_estimate_kernel(z[o_xi + i], x1, gain)


@jit
def paper_bound(z, o_ext, p, d, i, rho, rho_dot, dt_s, first):
    """The bound loop 1 keeps on channel i: the paper's, rho(t) itself (spec 4.1)."""
    return rho, rho_dot


@jit
def ignore_saturation(z, o_ext, p, d, excess, g_v, sphi, cphi, sth, cth):
    """The paper's controller does nothing with its inputs' saturation excess."""
    return None


def make_ppc_member(ppf_bound, on_saturation):
    """The per-tick function of one helicopter (the module docstring's laws, in their order),
    with two seams, compiled functions (``jit``), so that the saturation-aware variant
    ``ppc_nn_sat`` runs this same math (why a factory: one copy of the laws):

    * ``ppf_bound(z, o_ext, p, d, i, rho, rho_dot, dt_s, first) -> (rho_bar, rho_bar_dot)``:
      the bound loop 1's transform and virtual law (22) use on channel i, from the paper's rho(t)
      and its rate (already reported as ``rho_*``);
    * ``on_saturation(z, o_ext, p, d, excess, g_v, sphi, cphi, sth, cth)``: told this update's
      saturation excess (collective, pedal, a_d, b_d: Tr(u) - u) once the desired flapping is
      known, with g_v = Zcol cos(phi) cos(theta) / m and the attitude's sines and cosines.

    Both may keep a state of their own in ``z[o_ext:]`` (``o_ext``: the end of
    ``state_layout``) and write diagnostics after ppc_nn's. The paper's controller is
    ``ppc_member`` = this with ``paper_bound`` and ``ignore_saturation``: its arithmetic is
    that of the member before the variant shared it, bit for bit (a closed-loop test holds its
    run to numbers recorded then).
    Over 80 lines because it holds the member, whose laws are one control period in the paper's
    order."""

    @register_jitable
    def member(t_rel_s, dt_s, first, xin, ref, bnd, p, centres, z, u, d):
        """One update of one helicopter (one function of ~180 lines, as the paper's cascade:
        each loop uses the intermediate signals of the loops before it).

        t_rel_s: time since reset (the PPF's origin) [s]; dt_s: the clipped step [s]; first: the
        first update after reset (integrates nothing, filters start at their inputs); xin (14,),
        ref (18,): packed measured state and reference (NED); bnd: unused (no bounds); p: gains
        record; centres (N, 4): RBF centres (the first q columns are the q-input centres); z:
        the state vector (``state_layout``, then the seams' own), updated in place; u (4,), d
        (N_DIAG, then the seams' own): command and diagnostics, written.

        Each network and observer is advanced from the last update to this one just before its
        output is used, once the signals at this sample that drive it are known (the loop errors,
        the bases, the network outputs); its values at this sample are stored for the next step.
        Over 80 lines: one control period's laws in the order of the equations; the steps another
        controller shares are jit helpers, the rest reads as the equations it implements."""
        n = centres.shape[0]
        o_w, o_dr, o_xi, o_x0, o_f0, o_u, o_x2c, o_x3c, o_s, o_tmp, o_ext = state_layout(n)
        w = z[o_w:o_w + 6 * n].reshape((3, n, 2))
        drive = z[o_dr:o_dr + 6 * n].reshape((3, n, 2))
        s = z[o_s:o_s + 3 * n].reshape((3, n))
        tmp = z[o_tmp:o_tmp + N_TMP]
        nn_gain = (p.nn_gain_vr, p.nn_gain_pq, p.nn_gain_ab)
        nn_sigma = (p.nn_sigma_vr, p.nn_sigma_pq, p.nn_sigma_ab)
        do_gain = (p.do_gain_vr_ps, p.do_gain_pq_ps, p.do_gain_ab_ps)
        # the exact steps' coefficients (blocks.discretise), one per network and per observer
        w_coef = (zoh1_coefficients_kernel(nn_gain[0] * nn_sigma[0], dt_s),
                  zoh1_coefficients_kernel(nn_gain[1] * nn_sigma[1], dt_s),
                  zoh1_coefficients_kernel(nn_gain[2] * nn_sigma[2], dt_s))
        do_coef = (zoh1_coefficients_kernel(do_gain[0], dt_s),
                   zoh1_coefficients_kernel(do_gain[1], dt_s),
                   zoh1_coefficients_kernel(do_gain[2], dt_s))
        u_last = z[o_u:o_u + 4]  # the command held over the elapsed period (lat, lon, col, ped)

        x1, x2, x3, x1d, dx1d = paper_frame(xin, ref)
        err = tracking_error(x1, x1d)
        sphi, cphi = np.sin(x1[1]), np.cos(x1[1])
        sth, cth = np.sin(x1[2]), np.cos(x1[2])

        # loop 1: prescribed performance (the bound from ``ppf_bound``), virtual law (22)
        y, rv = tmp[0:4], tmp[4:8]
        ppf_clipped = False
        for i in range(4):
            rho, rho_dot = performance_bound_kernel(t_rel_s, p.rho0[i], p.rho_inf[i],
                                                    p.ppf_decay_per_s)
            d[D_RHO + i] = rho
            rho, rho_dot = ppf_bound(z, o_ext, p, d, i, rho, rho_dot, dt_s, first)
            varpi, r_fac, clipped = transform_error_kernel(err[i], rho)
            ppf_clipped = ppf_clipped or clipped
            y[i] = dx1d[i] + err[i] * (rho_dot / rho) - p.k_a_ps[i] * varpi / r_fac
            rv[i] = r_fac * varpi
            d[D_ERR + i] = err[i]
            d[D_RATIO + i] = np.abs(err[i]) / rho
            d[D_VARPI + i] = varpi
        x2d = h_inv(sphi, cphi, sth, cth, y)
        coupling = h_t(sphi, cphi, sth, cth, rv)  # c = M1^T varpi = H^T R varpi

        # command filter for dx2d/dt
        x2d_dot = tmp[8:12]
        dsc_filter(z, o_x2c, x2d, p.filter_gain_per_s, dt_s, first, x2d_dot)
        e2 = (x2[0] - x2d[0], x2[1] - x2d[1], x2[2] - x2d[2], x2[3] - x2d[3])

        # loop 2a: (v, r) -> collective, pedal (31), saturated about trim
        nn = tmp[12:18]  # W^T S of [vr, pq, ab]
        z_vr = (x2[0], x2[3])
        e_vr = (e2[0], e2[3])
        rbf_basis_into(z_vr, centres[:, :2], p.nn_width, s[0])
        adapt_weights(w[0], drive[0], s[0], e_vr, nn_gain[0], w_coef[0], first)  # law (33)
        rbf_output_into(w[0], s[0], nn[0:2])
        g_v = p.nom_zcol_per_mass * cphi * cth
        f1_v = -p.nom_g_mps2 + g_v * u_last[2] + nn[0]  # f_nom here under the last command
        f1_r = p.nom_n_col * u_last[2] + p.nom_n_ped * u_last[3] + nn[1]
        dhat_vr = (advance_observer(z, o_xi, o_x0, o_f0, 0, z_vr[0], f1_v, do_gain[0], dt_s,
                                    do_coef[0], first),
                   advance_observer(z, o_xi, o_x0, o_f0, 1, z_vr[1], f1_r, do_gain[0], dt_s,
                                    do_coef[0], first))  # observer (35)
        w_v = (p.nom_g_mps2 - p.k_vr_ps[0] * e_vr[0] - nn[0] - dhat_vr[0] + x2d_dot[0]
               - coupling[0])
        w_r = (-0.0 - p.k_vr_ps[1] * e_vr[1] - nn[1] - dhat_vr[1] + x2d_dot[3] - coupling[3])
        u_col = w_v / g_v
        d_col = p.nom_col_trim_rad + smooth_saturation_kernel(u_col - p.nom_col_trim_rad,
                                                              p.col_limit_rad)
        u_ped = (w_r - p.nom_n_col * d_col) / p.nom_n_ped
        d_ped = p.nom_ped_trim_rad + smooth_saturation_kernel(u_ped - p.nom_ped_trim_rad,
                                                              p.ped_limit_rad)

        # loop 2b: (p, q) -> desired flapping (32), tanh-saturated to abar = bbar
        pq = (x2[1], x2[2])
        e_pq = (e2[1], e2[2])
        rbf_basis_into((x2[1], x2[2], x2[3]), centres[:, :3], p.nn_width, s[1])
        adapt_weights(w[1], drive[1], s[1], e_pq, nn_gain[1], w_coef[1], first)  # law (34)
        rbf_output_into(w[1], s[1], nn[2:4])
        bpq = p.nom_b_pq
        f_pq = (x3[0] * bpq[0, 0] + x3[1] * bpq[0, 1] + nn[2],  # input-free: f_nom here
                x3[0] * bpq[1, 0] + x3[1] * bpq[1, 1] + nn[3])
        dhat_pq = (advance_observer(z, o_xi, o_x0, o_f0, 2, pq[0], f_pq[0], do_gain[1], dt_s,
                                    do_coef[1], first),
                   advance_observer(z, o_xi, o_x0, o_f0, 3, pq[1], f_pq[1], do_gain[1], dt_s,
                                    do_coef[1], first))  # observer (36)
        v_pq = (-p.k_pq_ps[0] * e_pq[0] - nn[2] - dhat_pq[0] + x2d_dot[1] - coupling[1],
                -p.k_pq_ps[1] * e_pq[1] - nn[3] - dhat_pq[1] + x2d_dot[2] - coupling[2])
        bpi = p.nom_b_pq_inv
        u_pq = (v_pq[0] * bpi[0, 0] + v_pq[1] * bpi[0, 1],
                v_pq[0] * bpi[1, 0] + v_pq[1] * bpi[1, 1])
        x3d = (smooth_saturation_kernel(u_pq[0], p.flap_cmd_limit_rad),
               smooth_saturation_kernel(u_pq[1], p.flap_cmd_limit_rad))
        on_saturation(z, o_ext, p, d, (d_col - u_col, d_ped - u_ped, x3d[0] - u_pq[0],
                                       x3d[1] - u_pq[1]), g_v, sphi, cphi, sth, cth)

        # command filter for dx3d/dt
        x3d_dot = tmp[22:24]
        dsc_filter(z, o_x3c, x3d, p.filter_gain_per_s, dt_s, first, x3d_dot)

        # loop 3: flapping with the log-type BLF (43)
        e3 = (x3[0] - x3d[0], x3[1] - x3d[1])
        bound = (p.alpha_b_rad, p.beta_b_rad)
        nu, gap = tmp[18:20], tmp[20:22]
        blf_clipped = False
        for i in range(2):
            lim = BLF_CLIP * bound[i]
            blf_clipped = blf_clipped or np.abs(e3[i]) > lim
            _, nu[i], gap[i], _ = barrier_kernel(np.minimum(np.maximum(e3[i], -lim), lim), bound[i])
            d[D_BLF_M + i] = barrier_margin_kernel(e3[i], bound[i])
        rbf_basis_into((x3[0], x3[1], pq[0], pq[1]), centres, p.nn_width, s[2])
        adapt_weights(w[2], drive[2], s[2], (p.blf_weight * nu[0], p.blf_weight * nu[1]),
                      nn_gain[2], w_coef[2], first)  # law (44)
        rbf_output_into(w[2], s[2], nn[4:6])
        f3 = (-x2[2] - p.nom_inv_tau * x3[0], -x2[1] - p.nom_inv_tau * x3[1])
        bab = p.nom_b_ab
        f1_ab = (f3[0] + (u_last[0] * bab[0, 0] + u_last[1] * bab[0, 1]) + nn[4],
                 f3[1] + (u_last[0] * bab[1, 0] + u_last[1] * bab[1, 1]) + nn[5])
        dhat_ab = (advance_observer(z, o_xi, o_x0, o_f0, 4, x3[0], f1_ab[0], do_gain[2], dt_s,
                                    do_coef[2], first),
                   advance_observer(z, o_xi, o_x0, o_f0, 5, x3[1], f1_ab[1], do_gain[2], dt_s,
                                    do_coef[2], first))  # observer (45)
        bt = (e_pq[0] * bpq[0, 0] + e_pq[1] * bpq[1, 0], e_pq[0] * bpq[0, 1] + e_pq[1] * bpq[1, 1])
        v_ab = (-f3[0] - p.k_ab_ps[0] * e3[0] - nn[4] - dhat_ab[0] + x3d_dot[0]
                - gap[0] * bt[0] / p.blf_weight,
                -f3[1] - p.k_ab_ps[1] * e3[1] - nn[5] - dhat_ab[1] + x3d_dot[1]
                - gap[1] * bt[1] / p.blf_weight)
        bai = p.nom_b_ab_inv
        cyc = (v_ab[0] * bai[0, 0] + v_ab[1] * bai[0, 1], v_ab[0] * bai[1, 0] + v_ab[1] * bai[1, 1])

        # the start of the observers' next step: this sample's states and f_nom under this command
        f0 = (-p.nom_g_mps2 + g_v * d_col + nn[0],
              p.nom_n_col * d_col + p.nom_n_ped * d_ped + nn[1],
              f_pq[0], f_pq[1],
              f3[0] + (cyc[0] * bab[0, 0] + cyc[1] * bab[0, 1]) + nn[4],
              f3[1] + (cyc[0] * bab[1, 0] + cyc[1] * bab[1, 1]) + nn[5])
        x_obs = (z_vr[0], z_vr[1], pq[0], pq[1], x3[0], x3[1])
        for i in range(6):
            z[o_x0 + i], z[o_f0 + i] = x_obs[i], f0[i]
        for k in range(3):
            d[D_NN_NORM + k] = weight_norm_kernel(w[k])

        u[0], u[1], u[2], u[3] = cyc[0], cyc[1], d_col, d_ped
        for i in range(4):
            u_last[i] = u[i]
        d[D_PPF_CLIP] = ppf_clipped
        d[D_VEL_D] = x2d[0]
        d[D_E_VEL] = e2[0]
        for i in range(3):
            d[D_OMEGA_D + i] = x2d[1 + i]
            d[D_E_OMEGA + i] = e2[1 + i]
        d[D_COL_U], d[D_PED_U] = u_col, u_ped
        for i in range(2):
            d[D_FLAP_DU + i] = u_pq[i]
            d[D_FLAP_D + i] = x3d[i]
            d[D_FLAP_E + i] = e3[i]
            d[D_DHAT + i] = dhat_vr[i]
            d[D_DHAT + 2 + i] = dhat_pq[i]
            d[D_DHAT + 4 + i] = dhat_ab[i]
        for i in range(6):
            d[D_NN + i] = nn[i]
        d[D_BLF_CLIP] = blf_clipped

    return member

ppc_member = make_ppc_member(paper_bound, ignore_saturation)


def check_positive(who: str, gains, names: tuple[str, ...], allow_zero: tuple[str, ...] = ()):
    """ValueError unless each named gains field (a number or tuple) is finite and > 0 (>= 0 for
    the names in ``allow_zero``)."""
    for name in names:  # plain floats: a live gain ramp builds a record every tick
        raw = getattr(gains, name)
        v = (float(raw),) if isinstance(raw, (int, float)) else tuple(map(float, np.ravel(raw)))
        lo_ok = (lambda e: e >= 0.0) if name in allow_zero else (lambda e: e > 0.0)
        if not all(math.isfinite(e) and lo_ok(e) for e in v):
            v = np.asarray(raw, dtype=float)
            rule = ">= 0" if name in allow_zero else "> 0"
            raise ValueError(f"{who}: {name} must be finite and {rule}, got {v!r}")


class PpcNnController(Retunable, cp.CompiledController):
    """Prescribed-performance NN/DO backstepping with a BLF flapping loop (paper Eqs. (22), (31)
    -(36), (43)-(45)); see the module docstring.

    Parameters
    ----------
    gains : PpcNnGains, optional
        Design constants and nominal model (defaults: spec section 4.5 and section 2).
    """

    input_names = INPUT_NAMES
    _who = "PpcNnController"
    gain_view = PpcNnGainParams  # PPC_* parameters, live (gain_params.Retunable)

    def __init__(self, gains: PpcNnGains | None = None):
        self._build(gains or PpcNnGains(), ppc_member, DIAG, {})

    def _build(self, g: PpcNnGains, member, diag: cp.DiagLayout, extra: dict) -> None:
        """Check the gains ``g``, pack them with the nominal matrices and ``extra`` (a
        variant's own record fields) into the record ``member`` reads, and set up."""
        self.gains = g
        # NN and observer gains may be 0 (switches the network / observer off, for ablations)
        check_positive(type(g).__name__, g, (
            "mass_kg", "flap_tau_s", "z_col_n_per_rad", "k_a_ps", "k_vr_ps", "k_pq_ps",
            "k_ab_ps", "flap_cmd_limit_rad", "col_limit_rad", "ped_limit_rad", "alpha_b_rad",
            "beta_b_rad", "blf_weight", "nn_nodes", "nn_width", "cmd_filter_tau_s",
            "nn_gain_vr", "nn_gain_pq", "nn_gain_ab", "nn_sigma_vr", "nn_sigma_pq",
            "nn_sigma_ab", "do_gain_vr_ps", "do_gain_pq_ps", "do_gain_ab_ps"),
            allow_zero=("nn_gain_vr", "nn_gain_pq", "nn_gain_ab", "nn_sigma_vr", "nn_sigma_pq",
                        "nn_sigma_ab", "do_gain_vr_ps", "do_gain_pq_ps", "do_gain_ab_ps"))
        rho0 = np.array([g.rho0_z_m, *g.rho0_att_rad])
        rho_inf = np.array([g.rho_inf_z_m, *g.rho_inf_att_rad])
        performance_bound(0.0, rho0, rho_inf, g.ppf_decay_per_s)  # checks values
        nom = NominalMatrices(g)
        values = cp.dataclass_values(g)
        values.update(rho0=rho0, rho_inf=rho_inf, filter_gain_per_s=1.0 / g.cmd_filter_tau_s,
                      **extra, **nom.record_values())
        self._setup(cp.compiled(member), cp.gains_record(values), diag,
                    aux=diagonal_centres(g.nn_nodes, 4, g.nn_centre_lo, g.nn_centre_hi))

    def _initial_state(self, xin: np.ndarray) -> np.ndarray:
        """W = 0, zero observer estimates (xi(0) = -Lambda x(0)); filters start at the first
        update's inputs."""
        g = self.gains
        _, _, o_xi, _, _, _, _, _, _, _, size = state_layout(g.nn_nodes)
        z = np.zeros(xin.shape[:-1] + (size,))
        xi = z[..., o_xi:o_xi + 6]
        xi[..., 0] = -g.do_gain_vr_ps * -xin[..., X_VEL + 2]  # v (z up)
        xi[..., 1] = -g.do_gain_vr_ps * xin[..., X_OMEGA + 2]  # r
        xi[..., 2:4] = -g.do_gain_pq_ps * xin[..., X_OMEGA:X_OMEGA + 2]  # p, q
        xi[..., 4:6] = -g.do_gain_ab_ps * xin[..., X_FLAP:X_FLAP + 2]  # a, b
        return z

    def _shift_observers(self, z, x_reset, old, new) -> None:
        """The DOs' xi for new Lambda (``gain_params.Retunable``): at the last update's
        observed states (stored in ``z``), or at reset's (v z-up, r, p, q, a, b)."""
        _, _, o_xi, o_x0, _, _, _, _, _, _, _ = state_layout(old.nn_nodes)
        if x_reset is None:
            x = z[..., o_x0:o_x0 + 6].copy()
        else:
            x = np.stack([-x_reset[..., X_VEL + 2], x_reset[..., X_OMEGA + 2],
                          x_reset[..., X_OMEGA], x_reset[..., X_OMEGA + 1],
                          x_reset[..., X_FLAP], x_reset[..., X_FLAP + 1]], -1)
        for i, name in enumerate(("do_gain_vr_ps", "do_gain_pq_ps", "do_gain_ab_ps")):
            shift_estimate(z, o_xi + 2 * i, x[..., 2 * i:2 * i + 2], getattr(old, name),
                           getattr(new, name))
