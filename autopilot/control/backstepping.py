"""Plain ("general") backstepping baseline of the 2018 flapping-constraint paper.

Paper: R. Li, M. Chen, Q. Wu, "Robust control for an unmanned helicopter with constrained
flapping dynamics", Chinese Journal of Aeronautics 31(11), 2018, Section 5, Figs. 11-15. FOUND:
only that a general backstepping design was simulated for comparison and that its flapping angle
"can easily violate the state constraints". RECONSTRUCTED (spec
``shared/spec/paper-cja2018-flapping-ppc.md`` Section 6): the same nominal model, command
filters and gains (K_A, K_Vr, K_pq, k_a, k_b) as the proposed controller
(:mod:`autopilot.control.ppc_nn`), with no prescribed performance, no saturation, no BLF, no
NN and no disturbance observer::

    x2d  = H^-1 (dx1d/dt - K_A vartheta),                 c = H^T vartheta
    [dcol; dped] = G_Vr^-1 (-F_Vr - K_Vr e_Vr + dx2d/dt|(v,r) - c_Vr)
    x3d  = B_pq^-1 (-K_pq e_pq + dx2d/dt|(p,q) - c_pq)
    [dlat; dlon] = B_ab^-1 (-f3 - K_ab e3 + dx3d/dt - B_pq^T e_pq)

dx2d/dt and dx3d/dt come from first-order command filters (tau_c = 0.01 s, RECONSTRUCTED),
discretised with the blocks' exact exponential step; dt from successive ``t_s``, clipped to
[1e-4, 0.05] s, the first update after ``reset`` integrates nothing (x2c(0) = x2d(0)).

Convention: NED/FRD at the interface; altitude, vertical velocity and the reference's vertical
channel are converted to the paper's z-up once, by ``ppc_nn.paper_frame``.
Batch-aware: leading batch axes on every state and reference field, fixed at ``reset``.

Compiled (OURS, implementation): the law is written once, in ``backstepping_member``, compiled
with numba for one helicopter and run per member (``prange``) for a batch, through the wrapper
``_compiled.CompiledController`` it shares with the proposed controller (and every compiled
controller).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from . import _compiled as cp
from .blocks.barrier import barrier_margin_kernel
from .blocks.filters import dsc_filter
from .gain_params import BacksteppingGainParams, Retunable
from .nominal import FlappingNominalModel
from .ppc_nn import (INPUT_NAMES, NominalMatrices, check_positive, h_inv, h_t, paper_frame,
                     tracking_error)

_T = BacksteppingGainParams().changes()  # the gains' defaults: the parameter table's (BS_*)


@dataclass(frozen=True)
class BacksteppingGains(FlappingNominalModel):
    """Gains of spec section 6 (= the proposed controller's, section 4.5, RECONSTRUCTED) on top
    of the nominal model. ``flap_bound_rad`` only sets the reported margin ``blf_margin_rad``
    (the proposed design's alpha_b = beta_b); the law does not use it."""

    k_a_ps: tuple[float, float, float, float] = _T["k_a_ps"]  # K_A (z, phi, theta, psi)
    k_vr_ps: tuple[float, float] = _T["k_vr_ps"]  # K_Vr
    k_pq_ps: tuple[float, float] = _T["k_pq_ps"]  # K_pq
    k_ab_ps: tuple[float, float] = _T["k_ab_ps"]  # k_a, k_b
    cmd_filter_tau_s: float = _T["cmd_filter_tau_s"]  # tau_c
    flap_bound_rad: tuple[float, float] = (0.2, 0.2)


DIAG = cp.DiagLayout([
    ("err_z_m", 0), ("err_phi_rad", 0), ("err_theta_rad", 0), ("err_psi_rad", 0),
    ("vel_d_up_mps", 0), ("omega_d_frd_radps", 3), ("err_vel_up_mps", 0),
    ("err_omega_frd_radps", 3), ("flap_d_rad", 2), ("flap_err_rad", 2), ("blf_margin_rad", 2),
])
_D = DIAG.index
D_ERR, D_VEL_D, D_OMEGA_D = _D["err_z_m"], _D["vel_d_up_mps"], _D["omega_d_frd_radps"].start
D_E_VEL, D_E_OMEGA = _D["err_vel_up_mps"], _D["err_omega_frd_radps"].start
D_FLAP_D, D_FLAP_E, D_BLF_M = (_D["flap_d_rad"].start, _D["flap_err_rad"].start,
                               _D["blf_margin_rad"].start)
N_STATE = 12  # command filters x2c (4), x3c (2); scratch x2d_dot (4), x3d_dot (2)


@register_jitable
def backstepping_member(t_rel_s, dt_s, first, xin, ref, bnd, p, aux, z, u, d):
    """One update of one helicopter (the module docstring's laws); arguments as
    ``ppc_nn.ppc_member`` (``bnd``, ``aux`` unused, ``z`` = [x2c, x3c, scratch])."""
    x1, x2, x3, x1d, dx1d = paper_frame(xin, ref)
    err = tracking_error(x1, x1d)
    sphi, cphi = np.sin(x1[1]), np.cos(x1[1])
    sth, cth = np.sin(x1[2]), np.cos(x1[2])
    k_a = p.k_a_ps
    x2d = h_inv(sphi, cphi, sth, cth, (dx1d[0] - k_a[0] * err[0], dx1d[1] - k_a[1] * err[1],
                                       dx1d[2] - k_a[2] * err[2], dx1d[3] - k_a[3] * err[3]))
    coupling = h_t(sphi, cphi, sth, cth, err)  # c = H^T vartheta
    x2d_dot = z[6:10]  # scratch (no allocation per update)
    dsc_filter(z, 0, x2d, p.filter_gain_per_s, dt_s, first, x2d_dot)  # x2c in z[0:4]
    e2 = (x2[0] - x2d[0], x2[1] - x2d[1], x2[2] - x2d[2], x2[3] - x2d[3])

    w_v = p.nom_g_mps2 - p.k_vr_ps[0] * e2[0] + x2d_dot[0] - coupling[0]
    w_r = -0.0 - p.k_vr_ps[1] * e2[3] + x2d_dot[3] - coupling[3]
    d_col = w_v / (p.nom_zcol_per_mass * cphi * cth)
    d_ped = (w_r - p.nom_n_col * d_col) / p.nom_n_ped

    e_pq = (e2[1], e2[2])
    v_pq = (-p.k_pq_ps[0] * e_pq[0] + x2d_dot[1] - coupling[1],
            -p.k_pq_ps[1] * e_pq[1] + x2d_dot[2] - coupling[2])
    bpi = p.nom_b_pq_inv
    x3d = (v_pq[0] * bpi[0, 0] + v_pq[1] * bpi[0, 1], v_pq[0] * bpi[1, 0] + v_pq[1] * bpi[1, 1])
    x3d_dot = z[10:12]
    dsc_filter(z, 4, x3d, p.filter_gain_per_s, dt_s, first, x3d_dot)  # x3c in z[4:6]

    e3 = (x3[0] - x3d[0], x3[1] - x3d[1])
    f3 = (-x2[2] - p.nom_inv_tau * x3[0], -x2[1] - p.nom_inv_tau * x3[1])
    bpq = p.nom_b_pq
    bt = (e_pq[0] * bpq[0, 0] + e_pq[1] * bpq[1, 0], e_pq[0] * bpq[0, 1] + e_pq[1] * bpq[1, 1])
    v_ab = (-f3[0] - p.k_ab_ps[0] * e3[0] + x3d_dot[0] - bt[0],
            -f3[1] - p.k_ab_ps[1] * e3[1] + x3d_dot[1] - bt[1])
    bai = p.nom_b_ab_inv
    u[0] = v_ab[0] * bai[0, 0] + v_ab[1] * bai[0, 1]
    u[1] = v_ab[0] * bai[1, 0] + v_ab[1] * bai[1, 1]
    u[2], u[3] = d_col, d_ped

    for i in range(4):
        d[D_ERR + i] = err[i]
    d[D_VEL_D] = x2d[0]
    d[D_E_VEL] = e2[0]
    for i in range(3):
        d[D_OMEGA_D + i] = x2d[1 + i]
        d[D_E_OMEGA + i] = e2[1 + i]
    for i in range(2):
        d[D_FLAP_D + i] = x3d[i]
        d[D_FLAP_E + i] = e3[i]
        d[D_BLF_M + i] = barrier_margin_kernel(e3[i], p.flap_bound_rad[i])


class BacksteppingController(Retunable, cp.CompiledController):
    """Plain backstepping with command filters (spec section 6); see the module docstring.

    Parameters
    ----------
    gains : BacksteppingGains, optional
        Gains and nominal model (defaults: spec sections 6, 4.5 and 2).
    """

    input_names = INPUT_NAMES
    _who = "BacksteppingController"
    gain_view = BacksteppingGainParams  # BS_* parameters, live (gain_params.Retunable)

    def __init__(self, gains: BacksteppingGains | None = None):
        self.gains = g = gains or BacksteppingGains()
        check_positive("BacksteppingGains", g, ("mass_kg", "flap_tau_s", "z_col_n_per_rad",
                                                "k_a_ps", "k_vr_ps", "k_pq_ps", "k_ab_ps",
                                                "cmd_filter_tau_s", "flap_bound_rad"))
        values = cp.dataclass_values(g)
        values.update(filter_gain_per_s=1.0 / g.cmd_filter_tau_s,
                      **NominalMatrices(g).record_values())
        self._setup(cp.compiled(backstepping_member), cp.gains_record(values), DIAG,
                    aux=np.zeros((1, 4)))

    def _initial_state(self, xin: np.ndarray) -> np.ndarray:
        """The command filters start at their first inputs (set by the first update)."""
        return np.zeros(xin.shape[:-1] + (N_STATE,))
