"""The 2018 paper's prescribed-performance / RBF / BLF ideas on the 6-DOF helicopter (OURS).

Not a paper's controller: a combination for the medium-scale 6-DOF model of
``sitl_plant/models/six_dof.py`` (H. Ma, M. Chen, Q. Wu, IEEE/CAA JAS 2023, section 2, as
reconstructed in ``shared/spec/paper-ma2023-spa-sodo.md``), whose flapping dynamics are of the kind
R. Li, M. Chen, Q. Wu, "Robust control for an unmanned helicopter with constrained flapping
dynamics", Chin. J. Aeronaut. 31(11), 2018 (``shared/spec/paper-cja2018-flapping-ppc.md``)
constrains. Registry name ``ppc_nn`` for the model ``six_dof``; the paper's own controller for
its small model is ``ppc_nn.py``, unchanged.

Outer loop (position/velocity), from the 2023 paper's reconstruction with the 2018 observer:

* SPA (2023 paper (11)-(13), ``blocks.safety``) on the original P_d with a 1.0 s look-ahead, where
  the reference carries position bounds; DSC filters lambda_P, lambda_V (2023 (22), (27));
  ``V_d = dlam_P - K1 e1``, ``Sigma_d = dlam_V - K2 e2 - e1 - dhat_V - g e3``. In place of the
  2023 paper's SODO-1 the 2018 paper's first-order nonlinear DO (its (35), ``blocks.observer``)
  estimates the lumped translational disturbance.
* Inverse solution 1 (2023 (34)-(35), as ``safe_sodo.py`` reconstructs it): the known
  non-collective force through a 0.3 s lag, thrust axis ``-f/|f|`` -> phi_d, theta_d at the
  measured heading, thrust ``max(0.2 m g, -f . R e3)``, after limiting the desired specific
  force to at least 0.2 g upward and ``tilt_max_rad`` of tilt (OURS, ``limit_thrust_vector``).
  The virtual attitude [phi_d, theta_d] and the original psi_d pass the SPA where the reference
  bounds them (2023 section 5, look-ahead 0.1 s, the virtual channels predicting only the bound
  motion), then a DSC filter lambda_Omega (2023 (42)), rate-limited (OURS,
  ``rate_limited_filter``), whose rate is the attitude reference's rate.

Inner loop, the 2018 paper's ideas (spec 4.1-4.4), carried over to the 6-DOF dynamics:

* Prescribed performance on the attitude errors vartheta = Omega - lambda_Omega (roll, pitch,
  yaw; the yaw error wrapped): rho_i(t) = (rho0_i - rho_inf_i) exp(-l (t - t0)) + rho_inf_i,
  varpi = atanh(vartheta / rho) (``blocks.prescribed``), virtual law (2018 (22)) on the Euler
  kinematics ``Omega_dot = H(Omega) omega``: ``omega_d = H^-1 (dlam_Omega + vartheta rho_dot /
  rho - R^-1 K_A varpi)``, coupling ``c = H^T R varpi`` cancelled in the rate loop.
* Body-rate loop (2018 (32), with the 6-DOF rigid body): e_omega = omega - lambda_omega, with
  lambda_omega the DSC filter of omega_d (2023 (47)) and its rate as ``omega_dot_d``;
  ``M_d = J (omega_dot_d - K_omega e_omega - W_pq^T S - dhat_omega - c) + omega x J omega``
  with an RBF network W_pq on the p, q channels (inputs [p, q, r], the
  2018 network's) and the 2018 DO on p, q, r; then the 2023 paper's inverse solution 2 (54)-(55):
  ``T_tr = (M_dz + Q_mr(T_mr)) / L_tr``, ``a_d = M_dy / k_f``, ``b_d = (M_dx + H_tr T_tr) / k_f``,
  each smoothly saturated (2018 Tr_l, l_pq) into the flapping command band: the centre of the
  flapping bounds +- ``flap_cmd_fraction`` of their half-width.
* Flapping loop (2018 (43)-(45)): log-type BLF on e3 = alpha - lambda_alpha (lambda_alpha the
  DSC filter of alpha_d, 2023 (61), its rate ``alpha_dot_d``) with the bound
  ``k = flap_blf_fraction`` x the half-width, so that |e3| < k and lambda_alpha in its band keep
  alpha inside the bounds (2018 Theorem 1's |a| < abar + alpha_b with both read off the
  scenario's bounds, OURS); the bounds may move in time, so the barrier is the time-varying one
  of K. P. Tee, B. Ren, S. S. Ge, "Control of nonlinear systems with time-varying output
  constraints", Automatica 47(11), 2011 (the extra term ``e3 k_dot / k``). ``u_alpha = G_alpha^-1
  (-F_alpha - K_ab e3 + e3 k_dot / k - W_ab^T S - dhat_alpha + alpha_dot_d - D B^T J^-1
  e_omega)``, D = k^2 - e3^2 (2018's coupling cancellation, with the 6-DOF's B = dM/dalpha),
  W_ab an RBF network on [a, b, p, q] adapted with nu = e3 / (k^2 - e3^2) (2018 (44)), and the
  2018 DO on a, b. Without flapping bounds in the reference, ``flap_default_bound_rad`` (OURS).

Why DSC filters where the 2018 paper differentiates (its tau_c command filter on x2d, x3d with
the error taken to the unfiltered command, spec 4.2): on the 6-DOF model at 250 Hz that made
alpha_d jump by 0.07 rad in one period at the cave's start, beyond the BLF bound (0.063 rad
there); at the barrier's clip nu is about 1e4 and the W_ab network blew up within 0.02 s.
Tracking the filter outputs keeps the errors continuous through steps of the virtual commands.

Funnel restarts (OURS): the funnel starts at the first update after ``reset`` and restarts,
all three channels at once, when (i) the reference jumps (a mode change, a new streamed
setpoint: the reference position departs from its own velocity's prediction by more than
``jump_pos_m``, its velocity its acceleration's by more than ``jump_vel_mps``, or the yaw by
more than ``jump_yaw_rad``), or (ii) an error reaches
``guard_ratio`` of its bound (the guard). It restarts from the current error: rho0_i =
max(rho0_i, |vartheta_i| / restart_ratio), time origin now. The counts of both kinds since
``reset`` are diagnostics (``ppf_jump_restarts``, ``ppf_guard_restarts``): a run whose guard
count stays 0 kept every error inside its prescribed bound.

Values (OURS): rho0 = 0.3 rad, rho_inf = 0.1 rad, l = 1 /s. A narrower funnel (rho_inf =
0.05 rad, which the cave keeps at a ratio of 0.3) made the hover after a small step of a
streamed reference (0.5 m) oscillate in pitch: the coupling term grows as 1 / rho^2 and,
with the flapping command inside its band, the pitch could not deliver it.

Discretisation (OURS, as the compiled paper controllers): dt from successive ``t_s``, clipped to
[1e-4, 0.05] s; the first update integrates nothing; filters take the blocks' exact exponential
step; the DOs and the weight laws ``blocks.discretise``'s exact steps with the lumped term at its
step mean, advanced just before their output is used (``ppc_nn.advance_observer``,
``ppc_nn.adapt_weights``). The observers take the controller's own last command as applied.

One file (about 620 lines) because it is one controller: its update is one pass down the
cascade, the wrapper is the contract's; its blocks live in ``blocks/`` and the 2023 pieces it
shares (SPA groups, DSC filter, nominal dynamics, force lag, margins) are imported from
``safe_sodo.py``, the kinematics and both inverse solutions from ``blocks/inverse.py``.

Frames: NED / FRD, ZYX Euler angles, as the model and the 2023 paper; nothing converted.
Batch-aware and compiled like the papers' controllers (``_compiled.py``): ``ppc6_member`` is the
update of one helicopter; a batch runs it on each member, so a member equals the single
controller bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from . import _compiled as cp
from ._compiled import R_ACC, R_EUL, R_EUL_RATE, R_POS, R_VEL, X_EUL, X_FLAP, X_OMEGA, X_POS, X_VEL
from .blocks.barrier import barrier_kernel, barrier_margin_kernel
from .blocks.discretise import zoh1_coefficients_kernel
from .blocks.prescribed import performance_bound_kernel, transform_error_kernel
from .blocks.filters import dsc_filter
from .blocks.rbf import diagonal_centres, rbf_basis_into, rbf_output_into, weight_norm_kernel
from .blocks.saturation import smooth_saturation_kernel
from .gain_params import PpcNn6DofGainParams, Retunable, shift_estimate
from .nominal import SixDofNominalModel
from .ppc_nn import BLF_CLIP, RbfNetworkGains, adapt_weights, advance_observer, check_positive
from .blocks.inverse import (desired_force, euler_rates_to_body, euler_trig, gyroscopic,
                             h_transpose, inverse_solution_2, shaft_thrust, thrust_axis_attitude)
from .safe_sodo import (INPUT_NAMES, STATE_CHANNELS, bound_margins, check_safe_sodo,
                        force_lag_step, observer_nominal, protect_group)

_G_POS, _G_EULER = 0, 3  # first channel of each group in STATE_CHANNELS
_FLAP = 6  # the flapping channels' first index in STATE_CHANNELS
_OBS_X = (X_VEL, X_VEL + 1, X_VEL + 2, X_OMEGA, X_OMEGA + 1, X_OMEGA + 2, X_FLAP, X_FLAP + 1)
_T = PpcNn6DofGainParams().changes()  # the gains' defaults: the parameter table's (PPC6_*)
"""The 8 observed states: velocity (3), body rates (3), flapping (2)."""


@dataclass(frozen=True)
class PpcNn6DofGains(SixDofNominalModel, RbfNetworkGains):
    """Gains on top of the 6-DOF nominal model (all OURS, chosen for the medium600 model; the
    outer-loop values are the 2023 reconstruction's, the NN constants the 2018 one's)."""

    # SPA on the position and attitude references (2023 section 5)
    spa_beta: float = 4.0
    lookahead_pos_s: float = 1.0
    lookahead_att_s: float = 0.1
    # DSC filters lambda_P, lambda_V, lambda_Omega
    k_lambda1_ps: float = _T["k_lambda1_ps"]
    k_lambda2_ps: float = _T["k_lambda2_ps"]
    k_lambda3_ps: float = _T["k_lambda3_ps"]
    euler_rate_max_radps: float = 0.6  # lambda_Omega's rate limit (0.47 rad/s in the cave)
    k1_ps: tuple[float, float, float] = _T["k1_ps"]
    k2_ps: tuple[float, float, float] = _T["k2_ps"]
    # prescribed performance on (phi, theta, psi)
    rho0_rad: tuple[float, float, float] = _T["rho0_rad"]
    rho_inf_rad: tuple[float, float, float] = _T["rho_inf_rad"]
    ppf_decay_per_s: float = _T["ppf_decay_per_s"]
    k_a_ps: tuple[float, float, float] = _T["k_a_ps"]  # K_A
    restart_ratio: float = 0.5  # |vartheta| / rho0 at a restart (at most)
    guard_ratio: float = 0.9  # restart when |vartheta| / rho reaches it
    ppf_coupling_weight: float = 1.0  # weight of c = H^T R varpi in the rate loop
    jump_pos_m: float = 0.5
    jump_vel_mps: float = 0.5
    jump_yaw_rad: float = 0.2
    # body rates, flapping
    k_omega_ps: tuple[float, float, float] = _T["k_omega_ps"]
    k_ab_ps: tuple[float, float] = _T["k_ab_ps"]
    k_lambda4_ps: float = _T["k_lambda4_ps"]  # DSC filters of omega_d, alpha_d (2023 (47), (61))
    k_lambda5_ps: float = _T["k_lambda5_ps"]
    flap_rate_max_radps: float = 2.0  # lambda_alpha's rate limit (what +-2.5 cyclic can do)
    flap_cmd_fraction: float = 0.5  # alpha_d band: centre +- this x half-width
    flap_blf_fraction: float = 0.45  # BLF bound: this x half-width
    flap_default_bound_rad: float = 0.2  # +- bound when the reference has none
    blf_weight: float = 1.0  # l_ab
    # RBF networks: the 2018 ones' (RbfNetworkGains); DOs (2018 (35), (36), (45))
    do_gain_vel_ps: float = _T["do_gain_vel_ps"]
    do_gain_omega_ps: float = _T["do_gain_omega_ps"]
    do_gain_flap_ps: float = _T["do_gain_flap_ps"]
    # inverse solution 1, with the thrust vector's limits
    force_lag_s: float = 0.3
    thrust_floor_weight: float = 0.2
    tilt_max_rad: float = 0.35

    def __post_init__(self):
        check_positive("PpcNn6DofGains", self, (
            "mass_kg", "inertia_kgm2", "k_beta_nm_per_rad", "l_tr_m", "tau_a_s", "tau_b_s",
            "a_lon_rad", "b_lat_rad", "k_lambda1_ps", "k_lambda2_ps", "k_lambda3_ps", "k1_ps",
            "k2_ps", "rho0_rad", "rho_inf_rad", "k_a_ps", "restart_ratio", "guard_ratio",
            "jump_pos_m", "jump_vel_mps", "jump_yaw_rad", "k_omega_ps", "k_ab_ps",
            "k_lambda4_ps", "k_lambda5_ps",
            "flap_cmd_fraction", "flap_blf_fraction", "flap_default_bound_rad", "blf_weight",
            "nn_nodes", "nn_width", "force_lag_s", "nn_gain_pq", "nn_gain_ab", "nn_sigma_pq",
            "nn_sigma_ab", "do_gain_vel_ps", "do_gain_omega_ps", "do_gain_flap_ps",
            "ppf_decay_per_s", "lookahead_pos_s", "lookahead_att_s", "thrust_floor_weight",
            "tilt_max_rad", "euler_rate_max_radps", "flap_rate_max_radps"),
            allow_zero=("nn_gain_pq", "nn_gain_ab", "nn_sigma_pq", "nn_sigma_ab",
                        "do_gain_vel_ps", "do_gain_omega_ps", "do_gain_flap_ps",
                        "ppf_decay_per_s", "lookahead_pos_s", "lookahead_att_s",
                        "thrust_floor_weight"))
        if not self.spa_beta > 2.0:
            raise ValueError(f"spa_beta must be > 2, got {self.spa_beta!r}")
        if not np.all(np.asarray(self.rho0_rad) >= np.asarray(self.rho_inf_rad)):
            raise ValueError("rho0_rad must be >= rho_inf_rad (the bound may not grow)")
        if not (self.restart_ratio < self.guard_ratio < 1.0):
            raise ValueError("need restart_ratio < guard_ratio < 1")
        if not self.flap_cmd_fraction + self.flap_blf_fraction < 1.0:
            raise ValueError("need flap_cmd_fraction + flap_blf_fraction < 1 (alpha inside "
                             "its bounds)")


# -- per-member state vector -------------------------------------------------------------------
N_TMP = 52  # ppc6_member's temporaries: rho, rho_dot, e1, lam_e_in, err, y, rv, omega_d_dot (3
# each), sigma_spa (8), nn (4), k_blf, k_blf_dot, flap_d_dot, nu, gap (2 each), spare (6)

@register_jitable
def state_layout(n):
    """Offsets (o_w, o_drive, o_xi, o_x0, o_f0, o_u, o_lag, o_lam, o_lam_dot, o_wc, o_ac,
    o_funnel, o_refp, o_s, size): weights W (2, N, 2) [pq, ab] and their drives at the last
    update (2, N, 2); the 8 DOs' xi, observed states and nominal dynamics at the last update
    (8 each); the last command (4); the force lag [T_mr, T_tr, a, b]; the DSC filters
    lambda_P, lambda_V, lambda_Omega (9) and scratch for their rates (9); the command filters
    of omega_d (3) and alpha_d (2); the funnel [t0, rho0 (3), jump count, guard count]; the last
    reference [pos (3), vel (3), yaw, yaw rate, acc (3)]; scratch for the bases S (2, N) and
    ``N_TMP`` temporaries (no allocation per update)."""
    w = 4 * n
    o_xi = 2 * w
    o_u = o_xi + 24
    o_lag = o_u + 4
    o_lam = o_lag + 4
    o_wc = o_lam + 18
    o_funnel = o_wc + 5
    o_refp = o_funnel + 6
    o_s = o_refp + 11
    return (0, w, o_xi, o_xi + 8, o_xi + 16, o_u, o_lag, o_lam, o_lam + 9, o_wc, o_wc + 3,
            o_funnel, o_refp, o_s, o_s + 2 * n + N_TMP)


DIAG = cp.DiagLayout([
    ("err_z_m", 0), ("err_phi_rad", 0), ("err_theta_rad", 0), ("err_psi_rad", 0),
    ("rho_phi_rad", 0), ("rho_theta_rad", 0), ("rho_psi_rad", 0),
    ("ratio_phi", 0), ("ratio_theta", 0), ("ratio_psi", 0), ("varpi", 3), ("ppf_clipped", 0),
    ("ppf_jump_restarts", 0), ("ppf_guard_restarts", 0),
    ("pos_s_ned_m", 3), ("euler_d_rad", 3), ("euler_s_rad", 3), ("flap_s_rad", 2),
    ("spa_case_pos", 3), ("spa_case_euler", 3), ("spa_case_flap", 2),
    ("lambda_pos_ned_m", 3), ("lambda_vel_ned_mps", 3), ("lambda_euler_rad", 3),
    ("vel_d_ned_mps", 3), ("omega_d_frd_radps", 3), ("err_omega_frd_radps", 3),
    ("flap_d_unsat_rad", 2), ("flap_d_rad", 2), ("flap_err_rad", 2), ("blf_bound_rad", 2),
    ("blf_margin_rad", 2), ("blf_clipped", 0), ("flap_margin_rad", 2),
    ("nn_norm_pq", 0), ("nn_norm_ab", 0), ("nn_pq_radps2", 2), ("nn_ab_radps", 2),
    ("dhat1_ned_mps2", 3), ("dhat2_frd_radps2", 3), ("dhat3_radps", 2),
    ("sigma_d_ned_mps2", 3), ("force_d_ned_n", 3), ("t_mr_d_n", 0), ("t_tr_d_n", 0),
    ("moment_d_frd_nm", 3),
    *((f"margin_{c}", 0) for c in STATE_CHANNELS),
], kinds={"ppf_clipped": bool, "blf_clipped": bool})
_D = {k: (v.start if isinstance(v, slice) else v) for k, v in DIAG.index.items()}
# first index of each entry (numba reads module-level ints as constants); the entries
# rho_*, ratio_*, err_phi..psi, spa_case_*, lambda_*, nn_*, dhat* and margin_* are contiguous
D_BLF_BOUND_RAD = _D["blf_bound_rad"]
D_BLF_CLIPPED = _D["blf_clipped"]
D_BLF_MARGIN_RAD = _D["blf_margin_rad"]
D_DHAT1_NED_MPS2 = _D["dhat1_ned_mps2"]
D_ERR_OMEGA_FRD_RADPS = _D["err_omega_frd_radps"]
D_ERR_PHI_RAD = _D["err_phi_rad"]
D_ERR_Z_M = _D["err_z_m"]
D_EULER_D_RAD = _D["euler_d_rad"]
D_EULER_S_RAD = _D["euler_s_rad"]
D_FLAP_D_RAD = _D["flap_d_rad"]
D_FLAP_D_UNSAT_RAD = _D["flap_d_unsat_rad"]
D_FLAP_ERR_RAD = _D["flap_err_rad"]
D_FLAP_MARGIN_RAD = _D["flap_margin_rad"]
D_FLAP_S_RAD = _D["flap_s_rad"]
D_FORCE_D_NED_N = _D["force_d_ned_n"]
D_LAMBDA_POS_NED_M = _D["lambda_pos_ned_m"]
D_MARGIN_POS_N_M = _D["margin_pos_n_m"]
D_MOMENT_D_FRD_NM = _D["moment_d_frd_nm"]
D_NN_NORM_PQ = _D["nn_norm_pq"]
D_NN_PQ_RADPS2 = _D["nn_pq_radps2"]
D_OMEGA_D_FRD_RADPS = _D["omega_d_frd_radps"]
D_POS_S_NED_M = _D["pos_s_ned_m"]
D_PPF_CLIPPED = _D["ppf_clipped"]
D_PPF_GUARD_RESTARTS = _D["ppf_guard_restarts"]
D_PPF_JUMP_RESTARTS = _D["ppf_jump_restarts"]
D_RATIO_PHI = _D["ratio_phi"]
D_RHO_PHI_RAD = _D["rho_phi_rad"]
D_SIGMA_D_NED_MPS2 = _D["sigma_d_ned_mps2"]
D_SPA_CASE_POS = _D["spa_case_pos"]
D_T_MR_D_N = _D["t_mr_d_n"]
D_T_TR_D_N = _D["t_tr_d_n"]
D_VARPI = _D["varpi"]
D_VEL_D_NED_MPS = _D["vel_d_ned_mps"]


@register_jitable
def wrap_pi(x):
    return np.remainder(x + np.pi, 2.0 * np.pi) - np.pi


@register_jitable
def reference_jumped(p, z, o_refp, ref, dt_s):
    """True if the reference position left its own velocity's prediction over the step by
    more than ``jump_pos_m`` (any axis), its velocity its acceleration's by more than
    ``jump_vel_mps``, or the yaw its rate's by more than ``jump_yaw_rad``; stores this
    reference for the next step."""
    last = z[o_refp:o_refp + 11]
    jumped = False
    for i in range(3):
        pred = last[i] + 0.5 * (last[3 + i] + ref[R_VEL + i]) * dt_s
        jumped = jumped or np.abs(ref[R_POS + i] - pred) > p.jump_pos_m
        pred = last[3 + i] + 0.5 * (last[8 + i] + ref[R_ACC + i]) * dt_s
        jumped = jumped or np.abs(ref[R_VEL + i] - pred) > p.jump_vel_mps
        last[8 + i] = ref[R_ACC + i]
    yaw_pred = last[6] + 0.5 * (last[7] + ref[R_EUL_RATE + 2]) * dt_s
    jumped = jumped or np.abs(wrap_pi(ref[R_EUL + 2] - yaw_pred)) > p.jump_yaw_rad
    for i in range(3):
        last[i], last[3 + i] = ref[R_POS + i], ref[R_VEL + i]
    last[6], last[7] = ref[R_EUL + 2], ref[R_EUL_RATE + 2]
    return jumped


@register_jitable
def rate_limited_filter(z, off, x_in, gain_per_s, rate_max, dt_s, first, lam_dot):
    """The DSC filter (``blocks.filters.dsc_filter``) with its rate clipped to +-``rate_max``, in
    z[off:off + n]; writes lambda_dot, returns the lambda view. OURS: the attitude reference
    then moves no faster than the flapping band lets the attitude follow (a 2 m step of the
    streamed position asked 0.5 rad of pitch within 0.05 s, which the pitch could not follow
    with |a_d| < 0.1 rad: the error left its funnel and the helicopter diverged), and the
    flapping reference no faster than the cyclic's range lets the flapping follow (the SITL's
    +-2.5: a step of a_d beyond the BLF bound clipped the barrier)."""
    lam = dsc_filter(z, off, x_in, gain_per_s, dt_s, first, lam_dot)
    if not first:
        for i in range(len(x_in)):
            if np.abs(lam_dot[i]) > rate_max:
                clipped = min(max(lam_dot[i], -rate_max), rate_max)
                lam[i] += dt_s * (clipped - lam_dot[i])
                lam_dot[i] = clipped
    return lam


@register_jitable
def flap_band(p, bnd, chan_idx, i):
    """(centre, half-width, centre rate, half-width rate) of flapping channel i's bounds, or of
    +- ``flap_default_bound_rad`` without them."""
    k = chan_idx[_FLAP + i]
    if k < 0:
        return 0.0, p.flap_default_bound_rad, 0.0, 0.0
    nb = bnd.shape[0] // 4
    lo, hi, lo_rate, hi_rate = bnd[k], bnd[nb + k], bnd[2 * nb + k], bnd[3 * nb + k]
    return 0.5 * (lo + hi), 0.5 * (hi - lo), 0.5 * (lo_rate + hi_rate), 0.5 * (hi_rate - lo_rate)


@register_jitable
def limit_thrust_vector(p, sigma_d):
    """Keep the desired specific force ``sigma_d`` (NED) flyable, in place: at least
    ``thrust_floor_weight`` g upward and within ``tilt_max_rad`` of the vertical (the limits of
    PX4's multicopter position control, ``PositionControl``: a minimum thrust and a maximum
    tilt, the vertical kept, OURS here). Without the first, a demand to sink faster than free
    fall turned the 2023 inverse's thrust axis upside down (theta_d = -3.05 rad, measured on a
    step of the reference velocity); neither acts in the cave."""
    up = -sigma_d[2]
    floor = p.thrust_floor_weight * p.g_mps2
    if up < floor:
        sigma_d[2] = -floor
        up = floor
    horiz = np.sqrt(sigma_d[0] * sigma_d[0] + sigma_d[1] * sigma_d[1])
    horiz_max = up * np.tan(p.tilt_max_rad)
    if horiz > horiz_max:
        sigma_d[0] *= horiz_max / horiz
        sigma_d[1] *= horiz_max / horiz


@register_jitable
def thrust_and_attitude(p, z, o_lag, sigma_d, trig, d):
    """The 2023 paper's inverse solution 1 as ``safe_sodo_member`` reconstructs it: (phi_d,
    theta_d, T_mr) for the desired acceleration ``sigma_d`` (NED, gravity included), with the
    known non-collective force through the lag ``z[o_lag:o_lag + 4]``, after
    ``limit_thrust_vector`` (which may change ``sigma_d``); writes the desired force."""
    limit_thrust_vector(p, sigma_d)
    fx, fy, fz, _ = desired_force(p.mass_kg, z[o_lag:o_lag + 4], sigma_d, trig,
                                  d[D_FORCE_D_NED_N:D_FORCE_D_NED_N + 3])
    phi_d, theta_d, _ = thrust_axis_attitude(fx, fy, fz, trig)
    t_mr = shaft_thrust(p.thrust_floor_weight * p.mass_kg * p.g_mps2, fx, fy, fz, trig)
    return phi_d, theta_d, t_mr


@register_jitable
def attitude_funnel(p, z, o_funnel, t_rel_s, err, restart, d, rho_t, rho_dot_t):
    """The prescribed bounds at ``t_rel_s`` after the funnel's (re)start: (rho, rho_dot) per
    channel into d's rho/ratio entries, restarting the funnel from the current error when
    ``restart`` (a reset or a reference jump) or when an error reaches ``guard_ratio`` of its
    bound (counted). Writes (rho, rho_dot) per channel into ``rho_t``, ``rho_dot_t``."""
    f = z[o_funnel:o_funnel + 6]
    guard = False
    if not restart:
        for i in range(3):
            rho, _ = performance_bound_kernel(t_rel_s - f[0], f[1 + i], p.rho_inf_rad[i],
                                              p.ppf_decay_per_s)
            guard = guard or np.abs(err[i]) >= p.guard_ratio * rho
        if guard:
            f[5] += 1.0
    if restart or guard:
        f[0] = t_rel_s
        for i in range(3):
            f[1 + i] = max(p.rho0_rad[i], np.abs(err[i]) / p.restart_ratio)
    for i in range(3):
        rho_t[i], rho_dot_t[i] = performance_bound_kernel(t_rel_s - f[0], f[1 + i],
                                                          p.rho_inf_rad[i], p.ppf_decay_per_s)
        d[D_RHO_PHI_RAD + i] = rho_t[i]
        d[D_RATIO_PHI + i] = np.abs(err[i]) / rho_t[i]


@register_jitable
def ppc6_member(t_rel_s, dt_s, first, xin, ref, bnd, p, chan_idx, z, u, d):
    """One update of one helicopter, in the module docstring's order (a long function because
    it is one pass down the cascade; each step's math is a block or a helper above).

    t_rel_s: time since reset [s]; xin (14,), ref (18,): packed state and reference (NED);
    bnd (4 nb,): bounds [lo, hi, lo_rate, hi_rate]; p: gains record; chan_idx (8,): each of
    ``STATE_CHANNELS``' index in the bounds, -1 if unbounded; z: the state vector
    (``state_layout``), updated in place; u (4,), d (DIAG.size,): command, diagnostics.
    Over 80 lines: one control period's laws in the order of the equations; the steps another
    controller shares are jit helpers, the rest reads as the equations it implements."""
    n = p.centres.shape[0]
    (o_w, o_dr, o_xi, o_x0, o_f0, o_u, o_lag, o_lam, o_lam_dot, o_wc, o_ac, o_funnel, o_refp,
     o_s, _) = state_layout(n)
    w = z[o_w:o_w + 4 * n].reshape((2, n, 2))
    drive = z[o_dr:o_dr + 4 * n].reshape((2, n, 2))
    s = z[o_s:o_s + 2 * n].reshape((2, n))
    tmp = z[o_s + 2 * n:o_s + 2 * n + N_TMP]
    rho, rho_dot, e1, lam_e_in = tmp[0:3], tmp[3:6], tmp[6:9], tmp[9:12]
    err, y, rv, omega_d_dot = tmp[12:15], tmp[15:18], tmp[18:21], tmp[21:24]
    sigma_spa, nn = tmp[24:32], tmp[32:36]  # nn: W^T S of pq (2), ab (2)
    k_blf, k_blf_dot, flap_d_dot = tmp[36:38], tmp[38:40], tmp[40:42]
    nu, gap = tmp[42:44], tmp[44:46]
    do_gain = (p.do_gain_vel_ps, p.do_gain_omega_ps, p.do_gain_flap_ps)
    do_coef = (zoh1_coefficients_kernel(do_gain[0], dt_s),
               zoh1_coefficients_kernel(do_gain[1], dt_s),
               zoh1_coefficients_kernel(do_gain[2], dt_s))
    w_coef = (zoh1_coefficients_kernel(p.nn_gain_pq * p.nn_sigma_pq, dt_s),
              zoh1_coefficients_kernel(p.nn_gain_ab * p.nn_sigma_ab, dt_s))
    u_last = z[o_u:o_u + 4]
    f1 = observer_nominal(p, xin, u_last[0], u_last[1], u_last[2], u_last[3])
    if not first:
        force_lag_step(p, z, o_lag, o_u, xin, dt_s)
    restart = first or reference_jumped(p, z, o_refp, ref, dt_s)
    if first:
        reference_jumped(p, z, o_refp, ref, dt_s)  # stores the reference
    elif restart:
        z[o_funnel + 4] += 1.0
    pos, vel = xin[X_POS:X_POS + 3], xin[X_VEL:X_VEL + 3]
    eul, omega = xin[X_EUL:X_EUL + 3], xin[X_OMEGA:X_OMEGA + 3]
    alpha = xin[X_FLAP:X_FLAP + 2]
    trig = euler_trig(eul)
    lam_dot = z[o_lam_dot:o_lam_dot + 9]
    case = d[D_SPA_CASE_POS:D_SPA_CASE_POS + 8]

    # position and velocity loops: SPA on P_d, DSC filters, DO on the velocity
    pos_s = d[D_POS_S_NED_M:D_POS_S_NED_M + 3]
    protect_group(p, bnd, chan_idx, _G_POS, ref[R_POS:R_POS + 3], ref[R_VEL:R_VEL + 3], pos_s,
                  case[0:3], sigma_spa[0:3])
    lam_p = dsc_filter(z, o_lam, pos_s, p.k_lambda1_ps, dt_s, first, lam_dot[0:3])
    vel_d = d[D_VEL_D_NED_MPS:D_VEL_D_NED_MPS + 3]
    for i in range(3):
        e1[i] = pos[i] - lam_p[i]
        vel_d[i] = lam_dot[i] - p.k1_ps[i] * e1[i]
    lam_v = dsc_filter(z, o_lam + 3, vel_d, p.k_lambda2_ps, dt_s, first, lam_dot[3:6])
    sigma_d = d[D_SIGMA_D_NED_MPS2:D_SIGMA_D_NED_MPS2 + 3]
    dh = d[D_DHAT1_NED_MPS2:D_DHAT1_NED_MPS2 + 8]  # [vel (3), omega (3), flap (2)]
    for i in range(3):
        dh[i] = advance_observer(z, o_xi, o_x0, o_f0, i, vel[i], f1[i], do_gain[0], dt_s,
                                 do_coef[0], first)
        sigma_d[i] = lam_dot[3 + i] - p.k2_ps[i] * (vel[i] - lam_v[i]) - e1[i] - dh[i]
    sigma_d[2] -= p.g_mps2
    phi_d, theta_d, t_mr = thrust_and_attitude(p, z, o_lag, sigma_d, trig, d)

    # attitude reference: SPA on [phi_d, theta_d] (virtual) and psi_d, DSC filter
    eul_d = d[D_EULER_D_RAD:D_EULER_D_RAD + 3]
    eul_d[0], eul_d[1], eul_d[2] = phi_d, theta_d, ref[R_EUL + 2]
    eul_s = d[D_EULER_S_RAD:D_EULER_S_RAD + 3]
    protect_group(p, bnd, chan_idx, _G_EULER, eul_d, (0.0, 0.0, ref[R_EUL_RATE + 2]), eul_s,
                  case[3:6], sigma_spa[3:6])
    for i in range(3):
        lam_e_in[i] = eul_s[i]
    if not first:  # the yaw filter turns the short way
        lam_e_in[2] = z[o_lam + 8] + wrap_pi(eul_s[2] - z[o_lam + 8])
    lam_e = rate_limited_filter(z, o_lam + 6, lam_e_in, p.k_lambda3_ps, p.euler_rate_max_radps,
                                dt_s, first, lam_dot[6:9])

    # prescribed performance on the attitude errors, virtual law -> omega_d
    for i in range(3):
        err[i] = eul[i] - lam_e[i]
    err[2] = wrap_pi(err[2])
    attitude_funnel(p, z, o_funnel, t_rel_s, err, restart, d, rho, rho_dot)
    ppf_clipped = False
    for i in range(3):
        varpi, r_fac, clipped = transform_error_kernel(err[i], rho[i])
        ppf_clipped = ppf_clipped or clipped
        y[i] = lam_dot[6 + i] + err[i] * (rho_dot[i] / rho[i]) - p.k_a_ps[i] * varpi / r_fac
        rv[i] = p.ppf_coupling_weight * r_fac * varpi
        d[D_ERR_PHI_RAD + i] = err[i]
        d[D_VARPI + i] = varpi
    omega_d = d[D_OMEGA_D_FRD_RADPS:D_OMEGA_D_FRD_RADPS + 3]
    euler_rates_to_body(y, trig, omega_d)  # W^-1 y
    coupling = h_transpose(rv, trig)  # c = W^T R varpi

    # body-rate loop: NN on (p, q), DO on (p, q, r), desired moment, inverse solution 2
    lam_w = dsc_filter(z, o_wc, omega_d, p.k_lambda4_ps, dt_s, first, omega_d_dot)
    e_w = d[D_ERR_OMEGA_FRD_RADPS:D_ERR_OMEGA_FRD_RADPS + 3]
    for i in range(3):
        e_w[i] = omega[i] - lam_w[i]
    rbf_basis_into(omega, p.centres[:, :3], p.nn_width, s[0])
    adapt_weights(w[0], drive[0], s[0], (e_w[0], e_w[1]), p.nn_gain_pq, w_coef[0], first)
    rbf_output_into(w[0], s[0], nn[0:2])
    j = p.inertia_kgm2
    gyro = gyroscopic(j, omega[0], omega[1], omega[2])
    moment_d = d[D_MOMENT_D_FRD_NM:D_MOMENT_D_FRD_NM + 3]
    for i in range(3):
        nn_i = nn[i] if i < 2 else 0.0
        dh[3 + i] = advance_observer(z, o_xi, o_x0, o_f0, 3 + i, omega[i], f1[3 + i] + nn_i,
                                     do_gain[1], dt_s, do_coef[1], first)
        acc = omega_d_dot[i] - p.k_omega_ps[i] * e_w[i] - nn_i - dh[3 + i] - coupling[i]
        moment_d[i] = j[i] * acc + gyro[i]
    t_tr, k_f, raw_a, raw_b = inverse_solution_2(p, moment_d, t_mr)
    raw = (raw_a, raw_b)

    # flapping command band, BLF loop
    flap_d = d[D_FLAP_D_RAD:D_FLAP_D_RAD + 2]
    for i in range(2):
        centre, half, _, half_rate = flap_band(p, bnd, chan_idx, i)
        flap_d[i] = centre + smooth_saturation_kernel(raw[i] - centre,
                                                      p.flap_cmd_fraction * half)
        k_blf[i], k_blf_dot[i] = p.flap_blf_fraction * half, p.flap_blf_fraction * half_rate
        d[D_FLAP_D_UNSAT_RAD + i] = raw[i]
        d[D_FLAP_S_RAD + i] = flap_d[i]
        d[D_BLF_BOUND_RAD + i] = k_blf[i]
        d[D_FLAP_MARGIN_RAD + i] = half - np.abs(alpha[i] - centre)
        case[6 + i] = 0.0  # no SPA on the flapping: the BLF keeps it inside
    lam_a = rate_limited_filter(z, o_ac, flap_d, p.k_lambda5_ps, p.flap_rate_max_radps, dt_s,
                                first, flap_d_dot)
    e3 = d[D_FLAP_ERR_RAD:D_FLAP_ERR_RAD + 2]
    blf_clipped = False
    for i in range(2):
        e3[i] = alpha[i] - lam_a[i]
        lim = BLF_CLIP * k_blf[i]
        blf_clipped = blf_clipped or np.abs(e3[i]) > lim
        _, nu[i], gap[i], _ = barrier_kernel(min(max(e3[i], -lim), lim), k_blf[i])
        d[D_BLF_MARGIN_RAD + i] = barrier_margin_kernel(e3[i], k_blf[i])
    rbf_basis_into((alpha[0], alpha[1], omega[0], omega[1]), p.centres, p.nn_width, s[1])
    nu_w = 0.0 if blf_clipped else p.blf_weight  # (at the clip nu ~ 1e4: no adaptation)
    adapt_weights(w[1], drive[1], s[1], (nu_w * nu[0], nu_w * nu[1]), p.nn_gain_ab, w_coef[1],
                  first)
    rbf_output_into(w[1], s[1], nn[2:4])
    f_alpha = (-omega[1] - alpha[0] / p.tau_a_s, -omega[0] - alpha[1] / p.tau_b_s)
    g_alpha = (p.a_lon_rad / p.tau_a_s, p.b_lat_rad / p.tau_b_s)
    cross = (k_f * e_w[1] / j[1], k_f * e_w[0] / j[0])  # (J^-1 dM/dalpha)^T e_omega
    u[0], u[1] = t_mr, t_tr
    for i in range(2):
        dh[6 + i] = advance_observer(z, o_xi, o_x0, o_f0, 6 + i, alpha[i], f1[6 + i] + nn[2 + i],
                                     do_gain[2], dt_s, do_coef[2], first)
        v = (flap_d_dot[i] - f_alpha[i] - p.k_ab_ps[i] * e3[i] + e3[i] * k_blf_dot[i] / k_blf[i]
             - nn[2 + i] - dh[6 + i] - gap[i] * cross[i] / p.blf_weight)
        u[2 + i] = v / g_alpha[i]

    # the observers' next step starts here: this state, f_nom under this command
    f0 = observer_nominal(p, xin, u[0], u[1], u[2], u[3])
    nn_of = (0.0, 0.0, 0.0, nn[0], nn[1], 0.0, nn[2], nn[3])
    for i in range(8):
        z[o_x0 + i], z[o_f0 + i] = xin[_OBS_X[i]], f0[i] + nn_of[i]
    for i in range(4):
        u_last[i] = u[i]

    # the remaining diagnostics
    d[D_ERR_Z_M] = ref[R_POS + 2] - pos[2]  # height error (up)
    d[D_PPF_CLIPPED] = ppf_clipped
    d[D_BLF_CLIPPED] = blf_clipped
    d[D_PPF_JUMP_RESTARTS] = z[o_funnel + 4]
    d[D_PPF_GUARD_RESTARTS] = z[o_funnel + 5]
    for i in range(9):
        d[D_LAMBDA_POS_NED_M + i] = z[o_lam + i]
    for k in range(2):
        d[D_NN_NORM_PQ + k] = weight_norm_kernel(w[k])
    for i in range(4):
        d[D_NN_PQ_RADPS2 + i] = nn[i]
    d[D_T_MR_D_N], d[D_T_TR_D_N] = t_mr, t_tr
    bound_margins(xin, bnd, chan_idx, d, D_MARGIN_POS_N_M)


class PpcNn6DofController(Retunable, cp.CompiledController):
    """The 2018 paper's PPF/RBF/BLF inner loop with a 2023-style position loop on the 6-DOF
    helicopter (see the module docstring).

    Parameters
    ----------
    gains : PpcNn6DofGains, optional

    Notes
    -----
    ``update`` returns ``(T_mr [N], T_tr [N], T_a, T_b)`` (``input_names``), shape ``(..., 4)``,
    and a ``Diag`` with the attitude errors, their prescribed bounds and ratios, the funnel
    restart counts, the safe references and SPA cases (flapping: case 0, no SPA), the virtual
    commands, the flapping command, its error, barrier bound and margin, the flapping's margin
    to its bounds, the networks' norms and outputs, the DO estimates, the desired force, thrusts
    and moment, and ``margin_<channel>`` per bounded channel.
    """

    input_names = INPUT_NAMES
    _who = "PpcNn6DofController"
    gain_view = PpcNn6DofGainParams  # PPC6_* parameters, live (gain_params.Retunable)

    def __init__(self, gains: PpcNn6DofGains | None = None):
        self.gains = g = gains or PpcNn6DofGains()
        values = cp.dataclass_values(g)
        values.update(protection_code=0.0, lookahead_flap_s=0.0, rbp_buffer_pos_m=0.0,
                      rbp_buffer_att_rad=0.0, rbp_buffer_flap_rad=0.0,
                      centres=diagonal_centres(g.nn_nodes, 4, g.nn_centre_lo, g.nn_centre_hi))
        # (the SPA helpers read the safe_sodo names)
        self._setup(cp.compiled(ppc6_member, check_safe_sodo), cp.gains_record(values), DIAG,
                    STATE_CHANNELS)

    def _initial_state(self, xin: np.ndarray) -> np.ndarray:
        """Zero DO estimates and weights, the force lag at the nominal hover thrusts and the
        measured flapping; filters and the funnel start at the first update."""
        g = self.gains
        (_, _, o_xi, _, _, _, o_lag, _, _, _, _, _, _, _, size) = state_layout(g.nn_nodes)
        z = np.zeros(xin.shape[:-1] + (size,))
        gains = [g.do_gain_vel_ps] * 3 + [g.do_gain_omega_ps] * 3 + [g.do_gain_flap_ps] * 2
        for i, (k, gain) in enumerate(zip(_OBS_X, gains)):
            z[..., o_xi + i] = -gain * xin[..., k]
        weight_n = g.mass_kg * g.g_mps2
        z[..., o_lag] = weight_n
        z[..., o_lag + 1] = g.rotor_torque_nm(weight_n) / g.l_tr_m
        z[..., o_lag + 2:o_lag + 4] = xin[..., X_FLAP:X_FLAP + 2]
        return z

    def _shift_observers(self, z, x_reset, old, new) -> None:
        """The DOs' xi for new gains (``gain_params.Retunable``): at the last update's observed
        states (stored in ``z``), or at reset's."""
        _, _, o_xi, o_x0, *_ = state_layout(old.nn_nodes)
        x = z[..., o_x0:o_x0 + 8].copy() if x_reset is None else x_reset[..., list(_OBS_X)]
        for c0, n, name in ((0, 3, "do_gain_vel_ps"), (3, 3, "do_gain_omega_ps"),
                            (6, 2, "do_gain_flap_ps")):
            shift_estimate(z, o_xi + c0, x[..., c0:c0 + n], getattr(old, name),
                           getattr(new, name))
