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
channel are converted to the paper's z-up once, by ``ppc_nn._z_up`` inside ``PaperFrame``.
Batch-aware: leading batch axes on every state and reference field, fixed at ``reset``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import ActuatorCmd, Diag, Reference, VehicleState
from .blocks.barrier import barrier_margin
from .blocks.filters import filter_step
from .nominal import FlappingNominalModel
from .ppc_nn import (DT_MAX_S, DT_MIN_S, INPUT_NAMES, PaperFrame,
                     NominalMatrices, batch_shape_of, check_inputs, check_positive,
                     stack_last)

_VR = [0, 3]
_PQ = slice(1, 3)


@dataclass(frozen=True)
class BacksteppingGains(FlappingNominalModel):
    """Gains of spec section 6 (= the proposed controller's, section 4.5, RECONSTRUCTED) on top
    of the nominal model. ``flap_bound_rad`` only sets the reported margin ``blf_margin_rad``
    (the proposed design's alpha_b = beta_b); the law does not use it."""

    k_a_ps: tuple[float, float, float, float] = (2.0, 3.0, 3.0, 2.0)  # K_A (z, phi, theta, psi)
    k_vr_ps: tuple[float, float] = (3.0, 5.0)  # K_Vr
    k_pq_ps: tuple[float, float] = (10.0, 10.0)  # K_pq
    k_ab_ps: tuple[float, float] = (20.0, 20.0)  # k_a, k_b
    cmd_filter_tau_s: float = 0.01  # tau_c
    flap_bound_rad: tuple[float, float] = (0.2, 0.2)


class BacksteppingController:
    """Plain backstepping with command filters (spec section 6); see the module docstring.

    Parameters
    ----------
    gains : BacksteppingGains, optional
        Gains and nominal model (defaults: spec sections 6, 4.5 and 2).
    """

    input_names = INPUT_NAMES

    def __init__(self, gains: BacksteppingGains | None = None):
        self.gains = g = gains or BacksteppingGains()
        check_positive("BacksteppingGains", g, ("mass_kg", "flap_tau_s", "z_col_n_per_rad",
                                                "k_a_ps", "k_vr_ps", "k_pq_ps", "k_ab_ps",
                                                "cmd_filter_tau_s", "flap_bound_rad"))
        self._nom = NominalMatrices(g)
        self._k_a = np.array(g.k_a_ps, dtype=float)
        self._k_vr = np.array(g.k_vr_ps, dtype=float)
        self._k_pq = np.array(g.k_pq_ps, dtype=float)
        self._k_ab = np.array(g.k_ab_ps, dtype=float)
        self._flap_bound = np.array(g.flap_bound_rad, dtype=float)
        self._filter_gain_per_s = 1.0 / g.cmd_filter_tau_s
        self._f_vr = np.array([-g.g_mps2, 0.0])
        self._t_prev_s: float | None = None

    def reset(self, t_s: float, x: VehicleState) -> None:
        """Start a run at ``t_s``; the command filters start at their first inputs."""
        batch = batch_shape_of("BacksteppingController.reset", x)
        check_inputs("BacksteppingController.reset", t_s, x)
        self._batch = batch
        self._t_prev_s = float(t_s)
        self._x2c = self._x3c = None

    def update(self, t_s: float, x: VehicleState, ref: Reference) -> tuple[ActuatorCmd, Diag]:
        """Command ``(..., 4)`` in ``input_names`` order and the diagnostics at ``t_s``."""
        who = "BacksteppingController.update"
        if self._t_prev_s is None:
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
        nom = self._nom
        first = self._x2c is None
        dt_s = min(max(t_s - self._t_prev_s, DT_MIN_S), DT_MAX_S)
        self._t_prev_s = float(t_s)

        x2d = fr.h_inv(fr.dx1d - self._k_a * err)
        coupling = fr.h_t(err)  # c = H^T vartheta
        if first:
            self._x2c, x2d_dot = x2d, np.zeros_like(x2d)
        else:
            self._x2c, x2d_dot = filter_step(self._x2c, x2d, self._filter_gain_per_s, dt_s)
        e2 = x2 - x2d

        w_vr = -self._f_vr - self._k_vr * e2[..., _VR] + x2d_dot[..., _VR] - coupling[..., _VR]
        d_col = w_vr[..., 0] / (nom.zcol_per_mass * fr.cphi * fr.cth)
        d_ped = (w_vr[..., 1] - nom.n_col * d_col) / nom.n_ped

        e_pq = e2[..., _PQ]
        x3d = (-self._k_pq * e_pq + x2d_dot[..., _PQ] - coupling[..., _PQ]) @ nom.b_pq_inv.T
        if first:
            self._x3c, x3d_dot = x3d, np.zeros_like(x3d)
        else:
            self._x3c, x3d_dot = filter_step(self._x3c, x3d, self._filter_gain_per_s, dt_s)

        e3 = x3 - x3d
        f3 = stack_last(-x2[..., 2] - nom.inv_tau * x3[..., 0],
                        -x2[..., 1] - nom.inv_tau * x3[..., 1])
        cyc = (-f3 - self._k_ab * e3 + x3d_dot - e_pq @ nom.b_pq) @ nom.b_ab_inv.T

        u = stack_last(cyc[..., 0], cyc[..., 1], d_col, d_ped)
        diag = Diag({
            "err_z_m": err[..., 0], "err_phi_rad": err[..., 1], "err_theta_rad": err[..., 2],
            "err_psi_rad": err[..., 3],
            "vel_d_up_mps": x2d[..., 0], "omega_d_frd_radps": x2d[..., 1:],
            "err_vel_up_mps": e2[..., 0], "err_omega_frd_radps": e2[..., 1:],
            "flap_d_rad": x3d, "flap_err_rad": e3,
            "blf_margin_rad": barrier_margin(e3, self._flap_bound),
        })
        return ActuatorCmd(u, self.input_names), diag
