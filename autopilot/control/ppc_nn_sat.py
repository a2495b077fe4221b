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

Compiled as ppc_nn (``_compiled``): the per-tick math is ppc_nn's, one function
(``ppc_nn.make_ppc_member``) made here with this file's two seams, ``flexible_bound`` (the
auxiliary system's step and rho_bar, loop 1) and ``widen_on_saturation`` (the excess as a1, after
loop 2b), where ppc_nn passes the paper's rho(t) and nothing: one copy of the laws, and the
paper's controller stays bit-identical (a test holds both runs to numbers recorded before they
shared it). A batch runs the member per helicopter, so a batch member equals the single
controller bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from . import _compiled as cp
from ._jit_cache import jit
from .blocks.discretise import zoh1_coefficients_kernel
from .ppc_nn import DIAG as PPC_DIAG, PpcNnController, PpcNnGains, check_positive, make_ppc_member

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
D_RATIO, D_WIDEN = DIAG.index["ratio_z"], DIAG.index["widen_z_m"]
D_EXCESS, D_SATURATED = DIAG.index["sat_excess_rad"].start, DIAG.index["saturated"]
WIDEN_KEYS = ("widen_z_m", "widen_phi_rad", "widen_theta_rad", "widen_psi_rad")


@register_jitable
def dead_zone(x, width):
    """x shrunk towards 0 by ``width`` (0 inside [-width, width]); continuous."""
    if x > width:
        return x - width
    if x < -width:
        return x + width
    return 0.0


@jit
def flexible_bound(z, o_aux, p, d, i, rho, rho_dot, dt_s, first):
    """rho_bar_i = rho_i + w_i and its rate without the drive, rho_dot_i - lambda_i w_i (the
    module docstring), after advancing channel i's widening w_i (``z[o_aux + i]``) from the
    last update to this one under the withheld acceleration a1_i stored then (held over the
    period: the exact step of ``dw/dt = -lambda w + widen_gain |a1| / k2``); w is set to zero
    once below ``WIDEN_FLOOR_FRAC`` rho_inf with nothing driving it. Nothing is integrated at
    the first update after reset."""
    if not first:
        phi, gamma0 = zoh1_coefficients_kernel(p.widen_return_ps[i], dt_s)
        a1 = z[o_aux + 4 + i]
        w = phi * z[o_aux + i] + gamma0 * p.widen_gain * np.abs(a1) / p.k2_ps[i]
        if a1 == 0.0 and w < WIDEN_FLOOR_FRAC * p.rho_inf[i]:
            w = 0.0
        z[o_aux + i] = w
    widen = z[o_aux + i]
    d[D_WIDEN + i] = widen
    return rho + widen, rho_dot - p.widen_return_ps[i] * widen


@jit
def widen_on_saturation(z, o_aux, p, d, excess, g_v, sphi, cphi, sth, cth):
    """The saturation excess of this update (collective, pedal, a_d, b_d) as the loop-1
    acceleration it withholds, a1 = H a2 after the dead zone, stored (``z[o_aux + 4:]``) for
    the next step of the auxiliary system where the channel's ratio is at the gate; reported
    before the dead zone."""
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


ppc_sat_member = make_ppc_member(flexible_bound, widen_on_saturation)
"""One update of one helicopter: ppc_nn's member with the flexible bound (state: ppc_nn's
``state_layout``, then ``N_AUX``: w, a1; diagnostics: ``DIAG``)."""


class PpcNnSatController(PpcNnController):
    """ppc_nn with the flexible, saturation-widened prescribed bound (``ppc_nn_sat``); see the
    module docstring.

    Parameters
    ----------
    gains : PpcNnSatGains, optional
        ppc_nn's design constants and nominal model, and the flexible bound's.
    """

    _who = "PpcNnSatController"

    def __init__(self, gains: PpcNnSatGains | None = None):
        g = gains or PpcNnSatGains()
        check_positive("PpcNnSatGains", g, (
            "widen_gain", "widen_deadband_frac", "widen_return_factor", "widen_ratio_gate"),
            allow_zero=("widen_gain", "widen_deadband_frac"))
        self._build(g, ppc_sat_member, DIAG, dict(
            widen_return_ps=g.widen_return_factor * np.asarray(g.k_a_ps),
            k2_ps=(g.k_vr_ps[0], g.k_pq_ps[0], g.k_pq_ps[1], g.k_vr_ps[1])))

    def _initial_state(self, xin: np.ndarray) -> np.ndarray:
        """ppc_nn's initial state (W = 0, zero observer estimates), then w = 0, no excess."""
        z = super()._initial_state(xin)
        return np.ascontiguousarray(np.concatenate([z, np.zeros(z.shape[:-1] + (N_AUX,))], -1))
