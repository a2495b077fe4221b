"""Saturation-aware prescribed performance for the 2018 controller: ``ppc_nn`` whose bound widens
while its inputs saturate (``ppc_nn_sat``, model ``flapping_attitude``).

Base: R. Li, M. Chen, Q. Wu, "Robust control for an unmanned helicopter with constrained flapping
dynamics", Chinese Journal of Aeronautics 31(11), 2018, Eqs. (22), (31)-(36), (43)-(45), as
``autopilot/control/ppc_nn.py`` implements them (spec ``paper-cja2018-flapping-ppc.md``): every
law of that file is kept here unchanged except loop 1's bound. Not a law of that paper: a
variant (OURS as a whole), selectable beside the paper's controller, which stays as it is.

Why: the paper's performance function rho(t) shrinks whatever the inputs can do. With the
spec's collective authority (trim + l_col, thrust <= 3 m g) a 12 m step (the paper's is 10 m)
needs more climb than the saturated collective gives: ppc_nn's height error leaves rho (ratio
1.17 for 0.74 s, its transform clipped) while the flapping bound holds.

Literature followed:

* K. Yong, M. Chen, Y. Shi, Q. Wu, "Flexible performance-based robust control for a class of
  nonlinear systems with input saturation", Automatica 122, 2020 (article 109268; volume and
  number from memory): the idea of a
  *flexible* performance function, an auxiliary system driven by the saturation excess
  Delta u = sat(u) - u that enlarges the prescribed bound while the input saturates and lets it
  return to the prescribed one afterwards. We could not read that paper (no stored copy; the
  search corpora gave only works citing the idea), so its equations are not reproduced:
  the form below is RECONSTRUCTED from that idea, not copied.
* J. A. Farrell, M. Polycarpou, M. Sharma, W. Dong, "Command filtered backstepping", IEEE
  Trans. Automatic Control 54(6), 2009, and M. Chen, S. S. Ge, B. Ren, "Adaptive tracking
  control of uncertain MIMO nonlinear systems with input constraints", Automatica 47(3), 2011
  (cited from memory, not read here): the auxiliary (compensating) system, a stable system
  driven only by the input's saturation excess, whose state measures the tracking error the
  saturation causes. Here it widens the bound instead of being subtracted from the error (the
  flexible-bound reading of Yong et al.). A first try, the full two-state copy of loops 1-2
  (double integration of the excess), widened too late: the height error still reached the
  widened bound at z_d = 12 m.
* Related, abstracts read: P. Wang, H. Wang, S. S. Ge, X. Zhang, "Balanced control between
  performance and saturation for constrained nonlinear systems", arXiv 2205.04674, 2022; Z. Shao,
  Y. Wang, H. Yang, Y. Song, "Self-adjusting prescribed performance control for nonlinear
  systems with input saturation", arXiv 2404.13714, 2024.

The modification (RECONSTRUCTED from the above; the choices marked OURS):

* Saturation excess of each input where ppc_nn saturates it (spec 4.2): collective and pedal
  ``Delta_col = delta_col - u_col``, ``Delta_ped = delta_ped - u_ped`` (the paper's Tr about the
  nominal trim, with the limits ``col_limit_rad``, ``ped_limit_rad`` of the gains and the trim of
  the nominal model: where this controller's input limits are declared; the plant's actuator
  limits of the scenario are wider, a test checks it), and the desired flapping
  ``Delta_x3d = Tr_lpq(u_pq) - u_pq``. The design does not saturate the cyclic.
  Dead zone (OURS): the Tr is smooth, so its excess is never exactly zero; only the part of
  |Delta| beyond ``widen_deadband_frac`` (1 %) of the limit counts (the Tr is within 1 % of its
  limit of the identity for |u| < 0.31 l).
* The excess as the loop-2 acceleration it withholds, ``a2 = [Zcol cphi ctheta / m Delta_col,
  B_pq Delta_x3d, N_ped Delta_ped]`` (v, p, q, r; the pedal row already uses the applied
  collective), and in loop 1's channels ``a1 = H(phi, theta) a2`` (z, phi, theta, psi).
* Auxiliary system of each loop-1 channel i, the widening w_i >= 0 (the compensating system
  above reduced to loop 1, loop 2 taken at its quasi-steady state, in which a withheld
  acceleration a leaves a velocity deficit a / k2_i; k2 = the loop-2 gains K_Vr, K_pq):
  ``dw_i/dt = -lambda_i w_i + gate_i widen_gain |a1_i| / k2_i``, w(0) = 0, lambda = K_A
  (``widen_return_factor`` times it): it grows only while the input saturates and returns at
  loop 1's own rate after. Below ``WIDEN_FLOOR_FRAC`` rho_inf with no drive it is set to 0.
* Gate (OURS, after the "safety region" of Wang et al.: a saturation that does not endanger the
  bound is tolerated): the excess drives channel i only while |e_i| / rho_bar_i >=
  ``widen_ratio_gate`` (0.9). In the paper's scenario (largest ratio 0.847) no channel widens,
  so the variant flies it exactly as ppc_nn (a test checks it bit for bit), though its inputs
  saturate there too.
* Flexible bound (after Yong et al.): ``rho_bar_i = rho_i + w_i``; loop 1's transform and its
  virtual law (22) use rho_bar where ppc_nn uses rho, and ``d rho_bar_i/dt = rho_dot_i -
  lambda_i w_i``: the drive's part of dw/dt is left out of the virtual law's feed-forward (OURS).
  Why: the drive jumps with the excess, and through the command filter's derivative (tau_c =
  0.01 s) a jump in x2d became a collective demand that fed the excess back with a gain above
  one (measured: the loop diverged). What is left out only ever decreases V_Y = varpi^T varpi / 2
  (widening the bound moves varpi towards 0: ``-r e (drive) / rho_bar`` has the sign of -varpi).
* ``widen_gain`` = 4 (OURS, tuned): with 1 and 2 the height error came within 0.6 % of the
  widened bound at z_d = 12 and 14 m; with 4 its largest ratio is 0.905 and 0.933 (the
  initial 14 / 15).

Not claimed: a proof that the error stays inside rho_bar for every saturation; the tests
measure it at z_d = 12 and 14 m.

Diagnostics: ppc_nn's, with ``rho_*`` the paper's rho(t) and ``ratio_*`` = |e| / rho_bar (the
bound this controller keeps), plus ``widen_z_m``, ``widen_phi_rad``, ``widen_theta_rad``,
``widen_psi_rad`` (w_i), ``sat_excess_rad`` (4: Delta of collective, pedal, a_d, b_d, before the
dead zone) and ``saturated`` (some input beyond its dead zone at this update, gated or not).
Telemetry: HELI_PPF_STATE's extension field ``bound_widening``.

Compiled as ppc_nn (``_compiled``): the per-tick math is ``ppc_sat_member``, one helicopter over
flat arrays, a batch runs it per member, so a batch member equals the single controller bit for
bit. ``ppc_sat_member`` is ppc_nn's ``ppc_member`` with the bound's lines changed and the
auxiliary system added (ppc_nn's member is not refactored: the paper's controller stays
bit-identical); the shared pieces (frames, H, weight and observer steps, the wrapper) are
imported from ppc_nn.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from . import _compiled as cp
from .blocks.barrier import barrier_kernel, barrier_margin_kernel
from .blocks.discretise import zoh1_coefficients_kernel
from .blocks.filters import filter_step_kernel
from .blocks.prescribed import performance_bound, performance_bound_kernel, transform_error_kernel
from .blocks.rbf import diagonal_centres, rbf_basis_into, rbf_output_into
from .blocks.saturation import smooth_saturation_kernel
from .ppc_nn import (BLF_CLIP, DIAG as PPC_DIAG, N_TMP, CompiledFlappingController,
                     NominalMatrices, PpcNnController, PpcNnGains, adapt_weights, advance_observer,
                     check_positive, h_inv, h_t, paper_frame, state_layout, tracking_error)

WIDEN_FLOOR_FRAC = 1e-4
"""A widening below this fraction of the channel's rho_inf, with no excess driving it, is set to 0
(OURS: the exponential return then ends, and the widening is reported zero, in finite time)."""
N_AUX = 8  # per member after ppc_nn's state: w (4), the last update's a1 (4)


@dataclass(frozen=True)
class PpcNnSatGains(PpcNnGains):
    """ppc_nn's constants (spec 4.5) and the flexible bound's (OURS)."""

    widen_gain: float = 4.0  # gamma_i = widen_gain / k2_i
    widen_deadband_frac: float = 0.01  # excess below this fraction of the limit: no widening
    widen_return_factor: float = 1.0  # the widening returns at this times K_A
    widen_ratio_gate: float = 0.9  # the excess widens only while |e| / rho_bar >= this


DIAG = cp.DiagLayout([*((k, 0 if isinstance(v, int) else v.stop - v.start)
                        for k, v in PPC_DIAG.index.items()),
                      ("widen_z_m", 0), ("widen_phi_rad", 0), ("widen_theta_rad", 0),
                      ("widen_psi_rad", 0), ("sat_excess_rad", 4), ("saturated", 0)],
                     kinds={**PPC_DIAG.kinds, "saturated": bool})
_D = {k: (v.start if isinstance(v, slice) else v) for k, v in DIAG.index.items()}
D_ERR, D_RHO, D_RATIO, D_VARPI = _D["err_z_m"], _D["rho_z_m"], _D["ratio_z"], _D["varpi"]
D_PPF_CLIP, D_VEL_D, D_OMEGA_D = _D["ppf_clipped"], _D["vel_d_up_mps"], _D["omega_d_frd_radps"]
D_E_VEL, D_E_OMEGA = _D["err_vel_up_mps"], _D["err_omega_frd_radps"]
D_COL_U, D_PED_U, D_FLAP_DU = _D["col_unsat_rad"], _D["ped_unsat_rad"], _D["flap_d_unsat_rad"]
D_FLAP_D, D_FLAP_E, D_BLF_M = _D["flap_d_rad"], _D["flap_err_rad"], _D["blf_margin_rad"]
D_BLF_CLIP, D_NN_NORM = _D["blf_clipped"], _D["nn_norm_vr"]
D_DHAT, D_NN = _D["dhat_vr_mps2_radps2"], _D["nn_vr_mps2_radps2"]
D_WIDEN, D_EXCESS, D_SATURATED = _D["widen_z_m"], _D["sat_excess_rad"], _D["saturated"]
WIDEN_KEYS = ("widen_z_m", "widen_phi_rad", "widen_theta_rad", "widen_psi_rad")


@register_jitable
def dead_zone(x, width):
    """x shrunk towards 0 by ``width`` (0 inside [-width, width]); continuous."""
    if x > width:
        return x - width
    if x < -width:
        return x + width
    return 0.0


@register_jitable
def step_widening(z, o_aux, p, dt_s):
    """Advance each loop-1 channel's widening w from the last update to this one under the
    withheld acceleration a1 stored then (held over the period: the exact step of
    ``dw/dt = -lambda w + widen_gain |a1| / k2``), and set it to zero once below
    ``WIDEN_FLOOR_FRAC`` rho_inf with nothing driving it."""
    for i in range(4):
        phi, gamma0 = zoh1_coefficients_kernel(p.widen_return_ps[i], dt_s)
        a1 = z[o_aux + 4 + i]
        w = phi * z[o_aux + i] + gamma0 * p.widen_gain * np.abs(a1) / p.k2_ps[i]
        if a1 == 0.0 and w < WIDEN_FLOOR_FRAC * p.rho_inf[i]:
            w = 0.0
        z[o_aux + i] = w


@register_jitable
def store_excess(z, o_aux, p, d, excess, g_v, sphi, cphi, sth, cth):
    """The saturation excess of this update (collective, pedal, a_d, b_d) as the loop-1
    acceleration it withholds, a1 = H a2 after the dead zone, stored for the next step of the
    auxiliary system; reported before the dead zone."""
    lim = (p.col_limit_rad, p.ped_limit_rad, p.flap_cmd_limit_rad, p.flap_cmd_limit_rad)
    dz = (dead_zone(excess[0], p.widen_deadband_frac * lim[0]),
          dead_zone(excess[1], p.widen_deadband_frac * lim[1]),
          dead_zone(excess[2], p.widen_deadband_frac * lim[2]),
          dead_zone(excess[3], p.widen_deadband_frac * lim[3]))
    bpq = p.nom_b_pq
    a2 = (g_v * dz[0], bpq[0, 0] * dz[2] + bpq[0, 1] * dz[3],
          bpq[1, 0] * dz[2] + bpq[1, 1] * dz[3], p.nom_n_ped * dz[1])
    tth = sth / cth
    a1 = (a2[0], a2[1] + sphi * tth * a2[2] + cphi * tth * a2[3], cphi * a2[2] - sphi * a2[3],
          (sphi * a2[2] + cphi * a2[3]) / cth)  # H a2: body -> Euler accelerations
    saturated = False
    for i in range(4):  # the drive acts only in the "dangerous" region, |e| / rho_bar >= gate
        z[o_aux + 4 + i] = a1[i] if d[D_RATIO + i] >= p.widen_ratio_gate else 0.0
        d[D_EXCESS + i] = excess[i]
        saturated = saturated or dz[i] != 0.0
    d[D_SATURATED] = saturated


@register_jitable
def ppc_sat_member(t_rel_s, dt_s, first, xin, ref, bnd, p, centres, z, u, d):
    """One update of one helicopter: ``ppc_nn.ppc_member`` with the flexible bound (the module
    docstring); the lines that differ are marked ``# flexible bound``.

    t_rel_s: time since reset (the PPF's origin) [s]; dt_s: the clipped step [s]; first: the
    first update after reset (integrates nothing, filters start at their inputs); xin (14,),
    ref (18,): packed measured state and reference (NED); bnd: unused (no bounds);
    p: gains record; centres (N, 4): RBF
    centres (the first q columns are the q-input centres); z: the state vector (``state_layout``),
    updated in place (ppc_nn's layout, then ``N_AUX``: w, a1); u (4,), d: command and
    diagnostics, written.

    Each network and observer is advanced from the last update to this one just before its
    output is used, once the signals at this sample that drive it are known (the loop errors,
    the bases, the network outputs); its values at this sample are stored for the next step.
    """
    n = centres.shape[0]
    o_w, o_dr, o_xi, o_x0, o_f0, o_u, o_x2c, o_x3c, o_s, o_tmp, o_aux = state_layout(n)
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

    # loop 1: prescribed performance with the flexible bound, virtual law (22)
    if not first:  # flexible bound: the auxiliary system, under the excess held since the last
        step_widening(z, o_aux, p, dt_s)
    y, rv = tmp[0:4], tmp[4:8]
    ppf_clipped = False
    for i in range(4):
        rho, rho_dot = performance_bound_kernel(t_rel_s, p.rho0[i], p.rho_inf[i],
                                                p.ppf_decay_per_s)
        d[D_RHO + i] = rho
        widen = z[o_aux + i]  # flexible bound: rho_bar = rho + w, its rate without the drive
        rho = rho + widen
        rho_dot = rho_dot - p.widen_return_ps[i] * widen
        d[D_WIDEN + i] = widen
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
    x2c = z[o_x2c:o_x2c + 4]
    x2d_dot = tmp[8:12]
    for i in range(4):
        if first:
            x2c[i], x2d_dot[i] = x2d[i], 0.0
        else:
            x2c[i], x2d_dot[i] = filter_step_kernel(x2c[i], x2d[i], p.filter_gain_per_s, dt_s)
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
    u_pq = (v_pq[0] * bpi[0, 0] + v_pq[1] * bpi[0, 1], v_pq[0] * bpi[1, 0] + v_pq[1] * bpi[1, 1])
    x3d = (smooth_saturation_kernel(u_pq[0], p.flap_cmd_limit_rad),
           smooth_saturation_kernel(u_pq[1], p.flap_cmd_limit_rad))
    store_excess(z, o_aux, p, d, (d_col - u_col, d_ped - u_ped, x3d[0] - u_pq[0],
                                  x3d[1] - u_pq[1]), g_v, sphi, cphi, sth, cth)  # flexible bound

    # command filter for dx3d/dt
    x3c = z[o_x3c:o_x3c + 2]
    x3d_dot = tmp[22:24]
    for i in range(2):
        if first:
            x3c[i], x3d_dot[i] = x3d[i], 0.0
        else:
            x3c[i], x3d_dot[i] = filter_step_kernel(x3c[i], x3d[i], p.filter_gain_per_s, dt_s)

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
        norm2 = 0.0
        for j in range(n):
            for m in range(2):
                norm2 += w[k, j, m] * w[k, j, m]
        d[D_NN_NORM + k] = np.sqrt(norm2)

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


class PpcNnSatController(CompiledFlappingController):
    """ppc_nn with the flexible, saturation-widened prescribed bound (``ppc_nn_sat``); see the
    module docstring.

    Parameters
    ----------
    gains : PpcNnSatGains, optional
        ppc_nn's design constants and nominal model, and the flexible bound's.
    """

    _who = "PpcNnSatController"

    def __init__(self, gains: PpcNnSatGains | None = None):
        self.gains = g = gains or PpcNnSatGains()
        check_positive("PpcNnSatGains", g, (
            "mass_kg", "flap_tau_s", "z_col_n_per_rad", "k_a_ps", "k_vr_ps", "k_pq_ps",
            "k_ab_ps", "flap_cmd_limit_rad", "col_limit_rad", "ped_limit_rad", "alpha_b_rad",
            "beta_b_rad", "blf_weight", "nn_nodes", "nn_width", "cmd_filter_tau_s",
            "nn_gain_vr", "nn_gain_pq", "nn_gain_ab", "nn_sigma_vr", "nn_sigma_pq",
            "nn_sigma_ab", "do_gain_vr_ps", "do_gain_pq_ps", "do_gain_ab_ps", "widen_gain",
            "widen_deadband_frac", "widen_return_factor", "widen_ratio_gate"),
            allow_zero=("nn_gain_vr", "nn_gain_pq", "nn_gain_ab", "nn_sigma_vr", "nn_sigma_pq",
                        "nn_sigma_ab", "do_gain_vr_ps", "do_gain_pq_ps", "do_gain_ab_ps",
                        "widen_gain", "widen_deadband_frac"))
        rho0 = np.array([g.rho0_z_m, *g.rho0_att_rad])
        rho_inf = np.array([g.rho_inf_z_m, *g.rho_inf_att_rad])
        performance_bound(0.0, rho0, rho_inf, g.ppf_decay_per_s)  # checks values
        nom = NominalMatrices(g)
        values = cp.dataclass_values(g)
        values.update(rho0=rho0, rho_inf=rho_inf, filter_gain_per_s=1.0 / g.cmd_filter_tau_s,
                      widen_return_ps=g.widen_return_factor * np.asarray(g.k_a_ps),
                      k2_ps=(g.k_vr_ps[0], g.k_pq_ps[0], g.k_pq_ps[1], g.k_vr_ps[1]),
                      **nom.record_values())
        self._setup(ppc_sat_member, cp.gains_record(values),
                    diagonal_centres(g.nn_nodes, 4, g.nn_centre_lo, g.nn_centre_hi), DIAG)

    def _initial_state(self, xin: np.ndarray) -> np.ndarray:
        """ppc_nn's initial state (W = 0, zero observer estimates), then xi = 0, no excess."""
        z = PpcNnController._initial_state(self, xin)
        return np.ascontiguousarray(np.concatenate([z, np.zeros(z.shape[:-1] + (N_AUX,))], -1))
