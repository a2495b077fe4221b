"""SODO-based safe tracking controller of a medium-scale unmanned helicopter, and its variants.

Paper: H. Ma, M. Chen, Q. Wu, "Disturbance Observer-Based Safe Tracking Control for Unmanned
Helicopters With Partial State Constraints and Disturbances", IEEE/CAA J. Autom. Sinica 2023;
spec ``shared/spec/paper-ma2023-spa-sodo.md`` sections 5-9 (controller) and 11 (baselines).
The paper's equations were stripped from the text we hold: the architecture is FOUND, every
formula and gain below is RECONSTRUCTED (the spec's reconstruction, unchanged unless noted).

What it implements, in the order of one update:

* SPA (paper (11)-(13), Fig. 2; spec section 5) on the original P_d = [X_d, Y_d, Z_d] (look-ahead
  1.0 s, predicted with the reference velocity), on the *virtual* attitude [phi_d, theta_d] with
  the original psi_d (0.1 s; the virtual channels predict only the bound motion, dx_d = 0, a
  RECONSTRUCTED choice, spec section 5 last paragraph) and on the virtual flapping [a_d, b_d]
  (0.02 s, dx_d = 0); beta = 4. A channel without a bound in ``ref.bounds`` is unconstrained
  (x_s = x_d).
* First-order DSC filters (22), (27), (42), (47), (61) with gains K_lambda1..5 (spec section 6),
  each initialised at its input on the first update after a reset (RECONSTRUCTED).
* Backstepping position -> velocity -> attitude -> body rate -> flapping (spec section 8):
  ``V_d = -K1 e1 + dlam_P``; ``Sigma_d = -g e3 - K2 e2 - e1 + dlam_V - dhat1``;
  inverse solution 1 (paper (34)-(35)): ``f = m Sigma_d - R(Omega) dF_hat`` with the known
  non-collective force dF_hat built from T_mr, T_tr, a, b through a 0.3 s lag (RECONSTRUCTED,
  the instantaneous version is a stiff algebraic loop; the lag starts at the nominal hover
  thrusts m g, Q_mr(m g) / L_tr and the measured flapping, OURS: the spec does not say),
  thrust axis -f/|f| -> phi_d, theta_d at the measured heading, thrust
  ``max(0.2 m g, -f . R(Omega) e3)`` (projected on the actual shaft axis, RECONSTRUCTED;
  ``thrust_on_shaft=False`` gives the plain |f|);
  ``omega_d = H(Omega)^-1 (-K3 e3 + dlam_Omega)``;
  ``M_d = J (-K4 e4 - H^T e3 + dlam_omega - dhat2) + omega x J omega``;
  inverse solution 2 (paper (54)-(55)): ``T_tr = (M_dz + Q_mr(T_mr)) / L_tr``,
  ``a_d = M_dy / k_f``, ``b_d = (M_dx + H_tr T_tr) / k_f``, ``k_f = K_beta + H_mr T_mr``;
  ``u_alpha = G_alpha^-1 (-F_alpha - K5 e5 + dlam_alpha - dhat3 - gamma_c B^T J^-1 e4)`` with
  gamma_c = 0 (RECONSTRUCTED, spec section 8 last paragraph).
* SODO-1/2/3, observers (31), (51), (65) with the tracking-error term of Remark 6 (e2, e4, e5;
  spec section 7); their nominal dynamics use the measured state and the controller's own last
  command as the applied input (the controller cannot see the actuator positions; in the cave
  scenario they differ while the main-rotor thrust slews up in the first 0.08 s and for a few
  periods after the SPA's case switches, where the command outruns the plant's slew limit).

Variants (spec section 11) are options of the same class, chosen by ``SafeSodoGains``:
``protection="none"`` (no SPA: x_s = x_d for P, Omega, alpha), ``use_sodo=False`` (observers run,
their estimates are not used), ``protection="rbp"`` (reactionary boundary protection, a fixed
buffer, RECONSTRUCTED stand-in for the paper's refs [29], [30]) and zero look-ahead (``nopred``).
See ``SafeSodoGains.no_spa`` etc. and ``VARIANTS``.

Discretisation (OURS, implementation choices): dt comes from successive ``t_s`` (clipped to
[1e-4, 0.05] s; the first update after a reset integrates nothing); the controller runs at its
caller's rate with the commands held in between. The DSC filters and the force lag use the
blocks' exact exponential step (derivative = the step's mean slope). The SODOs are stepped with
``blocks.discretise``'s exact discretisation: in the estimates' coordinates each SODO is linear,
driven by the lumped disturbance ``dx/dt - f_nom``, which is integrated exactly with that driving
term held at its step mean, formed from the two ends of the elapsed period: ``(x_k - x_{k-1}) /
dt`` (exact) minus the trapezoid mean of f_nom at the last sample and here, both under the
command held over the period, and the error term at the mean of its two end values. Each SODO
is advanced just before its estimate is used, once this sample's tracking error of its loop is
known (SODO-1 after e2, SODO-2 after e4, SODO-3 after e5). Why: explicit Euler with the last
sample's rates, used before, biased the estimates by about (dt/2) d f_nom/dt, which the cyclic
spikes at the SPA's case switches made large: at the cave's 250 Hz rms errors of 0.39 / 6.9 /
14.2 % (d1/d2/d3) against the spec's 0.25 / 0.27 / 0.16 % (section 12, controller inside RK4);
this step gives 0.25 / 0.28 / 0.16 % (worst channel of each observer), and the estimates stay
inside the spec's 5 % band through every case switch. What remains above the continuous
observers' own lag (d2_r: 0.28 % against 0.09 % with ideal actuators) is the plant's main-rotor
slew limit (OURS), which the command outruns for a few periods after a case switch at 250 Hz
while the observers take the command as applied. The position figures reproduce the spec's
reference simulation to about 3 digits; the cyclic spikes at SPA slope kinks are rate dependent.

Frames: the paper's are already NED / FRD with ZYX Euler angles (spec section 1); nothing is
converted. Batch-aware: state and reference arrays may carry leading batch axes; the bounds may
be shared (shape ``(n_bounds,)``) or batched.

Compiled (OURS, implementation): the update above is written once, in ``safe_sodo_member``, a
numba-compiled function of one helicopter over flat float64 arrays (the blocks' jit-callable
kernels do the blocks' math, ``blocks.inverse`` the kinematics and both inverse solutions); its
steps (``update_start``, ``position_errors`` .. ``flapping_loop``, ``update_end``) are
jit-callable helpers that ``safe_sodo_sat_member`` calls too, so the variant repeats none of the
paper's update (numba inlines them: the compiled code and its results are unchanged); a batch runs it on each member in a ``prange`` loop, so a batch
member equals the single controller bit for bit. ``SafeSodoController`` is the thin wrapper that
keeps the contract (checks, packing of the state, reference and bounds, ``Diag``: the 6-DOF
compiled controllers' one wrapper, ``_compiled.CompiledController``).

One file (about 630 lines) because it is one paper's controller: the SPA, the DSC chain and the
three SODOs are one update; its blocks live in ``blocks/``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from . import _compiled as cp
from ._compiled import R_EUL, R_EUL_RATE, R_POS, R_VEL, X_EUL, X_FLAP, X_OMEGA, X_POS, X_VEL
from .gain_params import Retunable, SafeSodoGainParams, shift_estimate
from .nominal import SixDofNominalModel, rotor_torque_kernel
from .blocks.filters import dsc_filter, filter_step_kernel
from .blocks.inverse import (desired_force, euler_rates_to_body, euler_trig, gyroscopic,
                             h_transpose, inverse_solution_2, rotate, shaft_thrust,
                             thrust_axis_attitude)
from .blocks.observer import (sodo_coefficients_kernel, sodo_estimates_kernel,
                              sodo_step_kernel)
from .blocks.safety import CASE_LOWER, CASE_NORMAL, CASE_UPPER, rbp_kernel, spa_kernel

POS_CHANNELS = ("pos_n_m", "pos_e_m", "pos_d_m")
EULER_CHANNELS = ("phi_rad", "theta_rad", "psi_rad")
FLAP_CHANNELS = ("flap_a_rad", "flap_b_rad")
STATE_CHANNELS = POS_CHANNELS + EULER_CHANNELS + FLAP_CHANNELS
"""The constrainable channels, in the order of the compiled function's channel index."""

INPUT_NAMES = ("t_mr_n", "t_tr_n", "cyc_a", "cyc_b")
"""The 6-DOF model's inputs, the order of the command (main and tail rotor thrust, cyclic)."""
PROTECTIONS = ("spa", "none", "rbp")
_SPA, _NONE, _RBP = 0, 1, 2  # protection codes in the gains record
_UNBOUNDED_HALF_WIDTH = 1e6  # box given to the SPA for a channel without a bound (case 3 always)
_G_POS, _G_EULER, _G_FLAP = 0, 3, 6  # first channel of each group in STATE_CHANNELS
_T = SafeSodoGainParams().changes()  # the gains' defaults: the parameter table's (SSODO_*)


@dataclass(frozen=True)
class SafeSodoGains(SixDofNominalModel):
    """Nominal model (spec section 3, ``medium600``) and gains (spec section 9), all RECONSTRUCTED.

    Tuple gains are diagonals; a scalar gain means scalar x identity.
    """

    # variant switches (spec section 11)
    protection: str = "spa"
    use_sodo: bool = True
    # SPA (spec section 5)
    spa_beta: float = 4.0
    lookahead_pos_s: float = 1.0
    lookahead_att_s: float = 0.1
    lookahead_flap_s: float = 0.02
    # RBP buffers (spec section 9)
    rbp_buffer_pos_m: float = 0.25
    rbp_buffer_att_rad: float = 0.01
    rbp_buffer_flap_rad: float = 0.005
    # DSC filters (22), (27), (42), (47), (61)
    k_lambda1_ps: float = _T["k_lambda1_ps"]
    k_lambda2_ps: float = _T["k_lambda2_ps"]
    k_lambda3_ps: float = _T["k_lambda3_ps"]
    k_lambda4_ps: float = _T["k_lambda4_ps"]
    k_lambda5_ps: float = _T["k_lambda5_ps"]
    # backstepping gains
    k1_ps: tuple[float, float, float] = _T["k1_ps"]
    k2_ps: tuple[float, float, float] = _T["k2_ps"]
    k3_ps: tuple[float, float, float] = _T["k3_ps"]
    k4_ps: tuple[float, float, float] = _T["k4_ps"]
    k5_ps: tuple[float, float] = _T["k5_ps"]
    # SODO gains (kappa_i1 [1/s], kappa_i2 [1/s^2]): double poles at -6, -10, -20
    kappa11_ps: float = _T["kappa11_ps"]
    kappa12_ps2: float = _T["kappa12_ps2"]
    kappa21_ps: float = _T["kappa21_ps"]
    kappa22_ps2: float = _T["kappa22_ps2"]
    kappa31_ps: float = _T["kappa31_ps"]
    kappa32_ps2: float = _T["kappa32_ps2"]
    # inverse solutions
    force_lag_s: float = 0.3
    thrust_floor_weight: float = 0.2  # T_mr >= this x m g
    thrust_on_shaft: bool = True
    gamma_c: float = 0.0  # e4 -> u_alpha backstepping cross-term weight

    def __post_init__(self):
        if self.protection not in PROTECTIONS:
            raise ValueError(f"protection must be one of {PROTECTIONS}, got {self.protection!r}")
        if not self.spa_beta > 2.0:
            raise ValueError(f"spa_beta must be > 2, got {self.spa_beta!r}")
        for name in ("lookahead_pos_s", "lookahead_att_s", "lookahead_flap_s", "gamma_c",
                     "rbp_buffer_pos_m", "rbp_buffer_att_rad", "rbp_buffer_flap_rad",
                     "thrust_floor_weight"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
        for name in ("g_mps2", "mass_kg", "inertia_kgm2", "k_beta_nm_per_rad", "l_tr_m",
                     "tau_a_s", "tau_b_s", "a_lon_rad", "b_lat_rad", "k_lambda1_ps",
                     "k_lambda2_ps", "k_lambda3_ps", "k_lambda4_ps", "k_lambda5_ps", "k1_ps",
                     "k2_ps", "k3_ps", "k4_ps", "k5_ps", "kappa11_ps", "kappa12_ps2",
                     "kappa21_ps", "kappa22_ps2", "kappa31_ps", "kappa32_ps2", "force_lag_s"):
            v = np.asarray(getattr(self, name), dtype=float)
            if not (np.all(np.isfinite(v)) and np.all(v > 0.0)):
                raise ValueError(f"{name} must be finite and > 0, got {getattr(self, name)!r}")

    # the Fig. 14 variants (spec section 11) and the look-ahead ablation
    @classmethod
    def no_spa(cls, **changes) -> "SafeSodoGains":
        """"no SPA": x_s = x_d on every channel, same gains and SODO."""
        return cls(protection="none", **changes)

    @classmethod
    def no_sodo(cls, **changes) -> "SafeSodoGains":
        """"no SODO": SPA kept, dhat1 = dhat2 = dhat3 = 0 in the laws (observers still run)."""
        return cls(use_sodo=False, **changes)

    @classmethod
    def rbp(cls, **changes) -> "SafeSodoGains":
        """"RBP": reactive clipping into [x_l + delta, x_u - delta], no look-ahead, no sigma."""
        return cls(protection="rbp", **changes)

    @classmethod
    def nopred(cls, **changes) -> "SafeSodoGains":
        """"nopred": SPA with zero look-ahead on every channel."""
        return cls(lookahead_pos_s=0.0, lookahead_att_s=0.0, lookahead_flap_s=0.0, **changes)


VARIANTS = {
    "safe_sodo": SafeSodoGains,
    "safe_sodo_nospa": SafeSodoGains.no_spa,
    "safe_sodo_nosodo": SafeSodoGains.no_sodo,
    "safe_sodo_rbp": SafeSodoGains.rbp,
    "safe_sodo_nopred": SafeSodoGains.nopred,
}
"""Name -> gains factory of each variant (``SafeSodoController(VARIANTS[name]())``)."""


@register_jitable
def protect_channel(mode, present, group_bounded, x_d, rate_d, lo, hi, lo_rate, hi_rate, beta,
                    lookahead_s, buffer):
    """Safe signal of one channel: (x_s, case, sigma). A group without any bound is left alone
    (x_s = x_d, case 3, sigma = inf); a channel without a bound in a bounded group gets a box so
    wide that x_s = x_d."""
    if not group_bounded:
        return x_d, CASE_NORMAL, np.inf
    if not present:
        lo, hi = x_d - _UNBOUNDED_HALF_WIDTH, x_d + _UNBOUNDED_HALF_WIDTH
        lo_rate, hi_rate, buffer = 0.0, 0.0, 0.0
    if mode == _SPA:
        x_s, case, _, _, sigma = spa_kernel(x_d, lo, hi, beta, rate_d * lookahead_s,
                                            lo_rate * lookahead_s, hi_rate * lookahead_s)
        return x_s, case, sigma
    sigma = (hi - lo) / beta
    if mode == _NONE:
        return x_d, CASE_NORMAL, sigma
    case = CASE_NORMAL
    if x_d > hi - buffer:
        case = CASE_UPPER
    elif x_d < lo + buffer:
        case = CASE_LOWER
    return rbp_kernel(x_d, lo, hi, buffer), case, sigma


@register_jitable
def group_params(p, c):
    """(look-ahead [s], RBP buffer) of channel c's group."""
    if c < _G_EULER:
        return p.lookahead_pos_s, p.rbp_buffer_pos_m
    if c < _G_FLAP:
        return p.lookahead_att_s, p.rbp_buffer_att_rad
    return p.lookahead_flap_s, p.rbp_buffer_flap_rad


@register_jitable
def protect_group(p, bnd, chan_idx, c0, x_d, rate_d, x_s, case, sigma):
    """Protect the channels c0.. of one group (x_d, rate_d of its length) into x_s, case, sigma."""
    nb = bnd.shape[0] // 4
    n = len(x_s)
    group_bounded = False
    for i in range(n):
        group_bounded = group_bounded or chan_idx[c0 + i] >= 0
    for i in range(n):
        k = chan_idx[c0 + i]
        la, buf = group_params(p, c0 + i)
        if k >= 0:
            lo, hi, lo_rate, hi_rate = bnd[k], bnd[nb + k], bnd[2 * nb + k], bnd[3 * nb + k]
        else:
            lo, hi, lo_rate, hi_rate = 0.0, 0.0, 0.0, 0.0
        x_s[i], case[i], sigma[i] = protect_channel(int(p.protection_code), k >= 0,
                                                    group_bounded, x_d[i], rate_d[i], lo, hi,
                                                    lo_rate, hi_rate, p.spa_beta, la, buf)


@register_jitable
def check_safe_sodo(xin, ref, bnd, p, chan_idx):
    """The refusals: non-finite state, reference or bounds; lo >= hi on a constrained channel
    (SPA, RBP); an RBP buffer wider than half its box."""
    status = cp.check_finite_inputs(xin, ref, bnd, p, chan_idx)
    if status != cp.STATUS_OK or p.protection_code == _NONE:
        return status
    nb = bnd.shape[0] // 4
    for c in range(len(chan_idx)):
        k = chan_idx[c]
        if k >= 0:
            lo, hi = bnd[k], bnd[nb + k]
            if not lo < hi:
                return cp.STATUS_BOUNDS_ORDER
            if p.protection_code == _RBP and not 2.0 * group_params(p, c)[1] <= hi - lo:
                return cp.STATUS_BUFFER
    return cp.STATUS_OK


# -- per-member state vector: SODO states zeta1, zeta2 (8 each: [vel (3), omega (3), alpha (2)]),
# the observed states, nominal dynamics (under the command sent) and tracking errors at the last
# update (where the next SODO step starts, 8 each), the force lag [T_mr, T_tr, a, b], the last
# command [T_mr, T_tr, T_a, T_b], and the DSC filters lambda_P (3), lambda_V (3), lambda_Omega (3),
# lambda_omega (3), lambda_alpha (2), and scratch for their derivatives (14), so that an update
# allocates nothing.
S_Z1, S_Z2, S_X0, S_F0, S_E0, S_LAG, S_U = 0, 8, 16, 24, 32, 40, 44
S_LAM_P, S_LAM_V, S_LAM_E, S_LAM_W, S_LAM_A, S_LAM_DOT, N_STATE = 48, 51, 54, 57, 60, 62, 76
_OBS_X = (X_VEL, X_VEL + 1, X_VEL + 2, X_OMEGA, X_OMEGA + 1, X_OMEGA + 2, X_FLAP, X_FLAP + 1)
_STATE_X = (X_POS, X_POS + 1, X_POS + 2, X_EUL, X_EUL + 1, X_EUL + 2, X_FLAP, X_FLAP + 1)
"""Where each of ``STATE_CHANNELS`` is in the packed measured state."""
_OBS_E = (3, 4, 5, 9, 10, 11, 12, 13)  # the observed states' errors e2, e4, e5 after D_E1

DIAG = cp.DiagLayout([
    ("pos_s_ned_m", 3), ("euler_d_rad", 3), ("euler_s_rad", 3), ("flap_d_rad", 2),
    ("flap_s_rad", 2), ("spa_case_pos", 3), ("spa_case_euler", 3), ("spa_case_flap", 2),
    ("spa_sigma_pos_m", 3), ("spa_sigma_euler_rad", 3), ("spa_sigma_flap_rad", 2),
    ("lambda_pos_ned_m", 3), ("lambda_vel_ned_mps", 3), ("lambda_euler_rad", 3),
    ("lambda_omega_frd_radps", 3), ("lambda_flap_rad", 2),
    ("vel_d_ned_mps", 3), ("omega_d_frd_radps", 3),
    ("e1_pos_ned_m", 3), ("e2_vel_ned_mps", 3), ("e3_euler_rad", 3),
    ("e4_omega_frd_radps", 3), ("e5_flap_rad", 2),
    ("dhat1_ned_mps2", 3), ("dhat2_frd_radps2", 3), ("dhat3_radps", 2),
    ("dhat1_dot_ned_mps3", 3), ("dhat2_dot_frd_radps3", 3), ("dhat3_dot_radps2", 2),
    ("sigma_d_ned_mps2", 3), ("force_d_ned_n", 3), ("t_mr_d_n", 0), ("t_tr_d_n", 0),
    ("moment_d_frd_nm", 3),
    *((f"margin_{c}", 0) for c in STATE_CHANNELS),
])
_D = {k: (v.start if isinstance(v, slice) else v) for k, v in DIAG.index.items()}
D_POS_S, D_EUL_D, D_EUL_S, D_FLAP_D, D_FLAP_S = (_D[k] for k in (
    "pos_s_ned_m", "euler_d_rad", "euler_s_rad", "flap_d_rad", "flap_s_rad"))
D_CASE, D_SIGMA = _D["spa_case_pos"], _D["spa_sigma_pos_m"]  # pos (3), euler (3), flap (2)
D_LAM = _D["lambda_pos_ned_m"]  # the five filters, 14 in a row
D_VEL_D, D_OMEGA_D, D_E1 = _D["vel_d_ned_mps"], _D["omega_d_frd_radps"], _D["e1_pos_ned_m"]
D_DHAT, D_DHAT_DOT = _D["dhat1_ned_mps2"], _D["dhat1_dot_ned_mps3"]  # 8 each
D_SIGMA_D, D_FORCE_D, D_T_MR, D_T_TR = (_D[k] for k in (
    "sigma_d_ned_mps2", "force_d_ned_n", "t_mr_d_n", "t_tr_d_n"))
D_MOMENT_D, D_MARGIN = _D["moment_d_frd_nm"], _D["margin_pos_n_m"]  # margins: 8 channels


@register_jitable
def observer_nominal(p, xin, t_mr, t_tr, u_a, u_b):
    """The SODOs' nominal dynamics f_nom (spec section 7; SODO-1 ``g e3 + R F / m``, SODO-2
    ``J^-1 (M - omega x J omega)``, SODO-3 ``F_alpha + G_alpha u_alpha``) at the measured state
    ``xin`` under the input (T_mr, T_tr, T_a, T_b): the 8-tuple [vel (3), omega (3), alpha (2)]."""
    sphi, cphi, sth, cth, spsi, cpsi = euler_trig(xin[X_EUL:X_EUL + 3])
    p_r, q_r, r_r = xin[X_OMEGA], xin[X_OMEGA + 1], xin[X_OMEGA + 2]
    a, b = xin[X_FLAP], xin[X_FLAP + 1]
    j_kgm2 = p.inertia_kgm2
    sa, ca, sb, cb = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
    f_b = rotate(sphi, cphi, sth, cth, spsi, cpsi, -t_mr * sa, t_mr * sb - t_tr,
                 -t_mr * ca * cb)
    inv_m = 1.0 / p.mass_kg
    torque = rotor_torque_kernel(t_mr, p.c_q_m_per_sqrtn, p.d_q_nm)
    moment = (p.k_beta_nm_per_rad * b + p.h_mr_m * t_mr * sb - p.h_tr_m * t_tr,
              p.k_beta_nm_per_rad * a + p.h_mr_m * t_mr * sa,
              p.l_tr_m * t_tr - torque)
    gyro = gyroscopic(j_kgm2, p_r, q_r, r_r)
    return (f_b[0] * inv_m, f_b[1] * inv_m, f_b[2] * inv_m + p.g_mps2,
            (moment[0] - gyro[0]) / j_kgm2[0], (moment[1] - gyro[1]) / j_kgm2[1],
            (moment[2] - gyro[2]) / j_kgm2[2],
            -q_r - a / p.tau_a_s + p.a_lon_rad / p.tau_a_s * u_a,
            -p_r - b / p.tau_b_s + p.b_lat_rad / p.tau_b_s * u_b)


@register_jitable
def sodo_group(p, z, d, xin, first, dt_s, f1, err, c0, n, kappa1, kappa2, coef):
    """Advance the SODO channels c0..c0+n-1 (one observer) from the last sample to this one
    (``observer.sodo_step_kernel``) and write their estimates into ``d``. The step reads the
    observed states and f_nom at the last sample (stored) and here (``f1``, under the last
    command), and the loop's tracking error as the mean of the last sample's and this one's
    (``err``, computed just before the estimate is used). The first update only estimates."""
    for j in range(n):
        i = c0 + j
        x1 = xin[_OBS_X[i]]
        if not first:
            z[S_Z1 + i], z[S_Z2 + i] = sodo_step_kernel(
                z[S_Z1 + i], z[S_Z2 + i], z[S_X0 + i], z[S_F0 + i], x1, f1[i],
                0.5 * (z[S_E0 + i] + err[j]), kappa1, kappa2, dt_s, coef)
        d[D_DHAT + i], d[D_DHAT_DOT + i] = sodo_estimates_kernel(z[S_Z1 + i], z[S_Z2 + i], x1,
                                                                 kappa1, kappa2)


# -- the steps of one update, shared by ``safe_sodo_member`` and ``safe_sodo_sat_member`` (whose
# state vector and diagnostics begin with this module's, at the same offsets)
@register_jitable
def force_lag_step(p, z, o_lag, o_u, xin, dt_s):
    """The force lag z[o_lag:o_lag + 4] = [T_mr, T_tr, a, b] one step towards the last command
    z[o_u:o_u + 2] and the measured flapping (the blocks' exact exponential step)."""
    lag_in = (z[o_u], z[o_u + 1], xin[X_FLAP], xin[X_FLAP + 1])
    for i in range(4):
        z[o_lag + i], _ = filter_step_kernel(z[o_lag + i], lag_in[i], 1.0 / p.force_lag_s, dt_s)


@register_jitable
def update_start(p, xin, z, first, dt_s):
    """The start of an update: f_nom here under the command held over the elapsed period (it
    ends the trapezoid of the SODOs' steps, blocks.discretise), the three SODOs' step
    coefficients, and the force lag's step; returns (f1, coef)."""
    f1 = observer_nominal(p, xin, z[S_U], z[S_U + 1], z[S_U + 2], z[S_U + 3])
    coef = (sodo_coefficients_kernel(p.kappa11_ps, p.kappa12_ps2, dt_s),
            sodo_coefficients_kernel(p.kappa21_ps, p.kappa22_ps2, dt_s),
            sodo_coefficients_kernel(p.kappa31_ps, p.kappa32_ps2, dt_s))
    if not first:
        force_lag_step(p, z, S_LAG, S_U, xin, dt_s)
    return f1, coef


@register_jitable
def position_errors(p, bnd, chan_idx, ref, xin, z, d, dt_s, first):
    """Position loop (22): SPA on P_d, lambda_P, e1 into ``d``; returns lambda_P'."""
    lam_p_dot = z[S_LAM_DOT:S_LAM_DOT + 3]
    pos_s = d[D_POS_S:D_POS_S + 3]
    protect_group(p, bnd, chan_idx, _G_POS, ref[R_POS:R_POS + 3], ref[R_VEL:R_VEL + 3],
                  pos_s, d[D_CASE:D_CASE + 3], d[D_SIGMA:D_SIGMA + 3])
    lam_p = dsc_filter(z, S_LAM_P, pos_s, p.k_lambda1_ps, dt_s, first, lam_p_dot)
    for i in range(3):
        d[D_E1 + i] = xin[X_POS + i] - lam_p[i]
    return lam_p_dot


@register_jitable
def velocity_errors(p, z, d, xin, first, dt_s, f1, coef):
    """Velocity loop (27) up to Sigma_d: lambda_V of V_d (in ``d``), e2, SODO-1's step and
    estimate dhat1 into ``d``; returns lambda_V'."""
    lam_v_dot = z[S_LAM_DOT + 3:S_LAM_DOT + 6]
    lam_v = dsc_filter(z, S_LAM_V, d[D_VEL_D:D_VEL_D + 3], p.k_lambda2_ps, dt_s, first,
                       lam_v_dot)
    e2 = d[D_E1 + 3:D_E1 + 6]
    for i in range(3):
        e2[i] = xin[X_VEL + i] - lam_v[i]
    sodo_group(p, z, d, xin, first, dt_s, f1, e2, 0, 3, p.kappa11_ps, p.kappa12_ps2, coef)
    return lam_v_dot


@register_jitable
def attitude_loop(p, bnd, chan_idx, ref, xin, z, d, dt_s, first, phi_d, theta_d, trig):
    """Attitude loop (42): SPA on [phi_d, theta_d] (virtual, dx_d = 0) and psi_d (original),
    lambda_Omega, e3 and ``omega_d = H(Omega)^-1 (-K3 e3 + dlam_Omega)`` into ``d``."""
    eul_d = d[D_EUL_D:D_EUL_D + 3]
    eul_d[0], eul_d[1], eul_d[2] = phi_d, theta_d, ref[R_EUL + 2]
    eul_s = d[D_EUL_S:D_EUL_S + 3]
    protect_group(p, bnd, chan_idx, _G_EULER, eul_d, (0.0, 0.0, ref[R_EUL_RATE + 2]), eul_s,
                  d[D_CASE + 3:D_CASE + 6], d[D_SIGMA + 3:D_SIGMA + 6])
    lam_e_dot = z[S_LAM_DOT + 6:S_LAM_DOT + 9]
    lam_e = dsc_filter(z, S_LAM_E, eul_s, p.k_lambda3_ps, dt_s, first, lam_e_dot)
    e3 = d[D_E1 + 6:D_E1 + 9]
    for i in range(3):
        e3[i] = xin[X_EUL + i] - lam_e[i]
    e3[2] = np.remainder(e3[2] + np.pi, 2.0 * np.pi) - np.pi
    w = (lam_e_dot[0] - p.k3_ps[0] * e3[0], lam_e_dot[1] - p.k3_ps[1] * e3[1],
         lam_e_dot[2] - p.k3_ps[2] * e3[2])  # desired Euler rates
    euler_rates_to_body(w, trig, d[D_OMEGA_D:D_OMEGA_D + 3])


@register_jitable
def body_rate_loop(p, z, d, xin, first, dt_s, f1, coef, trig):
    """Body-rate loop (47): lambda_omega, e4, SODO-2, and
    ``M_d = J (-K4 e4 - H^T e3 + dlam_omega - dhat2) + omega x J omega`` into ``d``."""
    omega = xin[X_OMEGA:X_OMEGA + 3]
    lam_w_dot = z[S_LAM_DOT + 9:S_LAM_DOT + 12]
    lam_w = dsc_filter(z, S_LAM_W, d[D_OMEGA_D:D_OMEGA_D + 3], p.k_lambda4_ps, dt_s, first,
                       lam_w_dot)
    e4 = d[D_E1 + 9:D_E1 + 12]
    for i in range(3):
        e4[i] = omega[i] - lam_w[i]
    sodo_group(p, z, d, xin, first, dt_s, f1, e4, 3, 3, p.kappa21_ps, p.kappa22_ps2, coef)
    ht_e3 = h_transpose(d[D_E1 + 6:D_E1 + 9], trig)
    j_kgm2 = p.inertia_kgm2
    gyro = gyroscopic(j_kgm2, omega[0], omega[1], omega[2])
    for i in range(3):
        acc_w = lam_w_dot[i] - p.k4_ps[i] * e4[i] - ht_e3[i]
        if p.use_sodo != 0.0:
            acc_w = acc_w - d[D_DHAT + 3 + i]
        d[D_MOMENT_D + i] = j_kgm2[i] * acc_w + gyro[i]


@register_jitable
def flapping_loop(p, bnd, chan_idx, z, d, xin, first, dt_s, f1, coef, t_mr, gamma_c, u_alpha):
    """Inverse solution 2 at the main-rotor thrust ``t_mr`` (a_d, b_d into ``d``), then the
    flapping loop (61): SPA on [a_d, b_d] (virtual, dx_d = 0), lambda_alpha, e5, SODO-3 and
    ``u_alpha = G_alpha^-1 (-F_alpha - K5 e5 + dlam_alpha - dhat3 - gamma_c B^T J^-1 e4)``
    into ``u_alpha`` (2); returns T_tr."""
    t_tr, k_f, a_d, b_d = inverse_solution_2(p, d[D_MOMENT_D:D_MOMENT_D + 3], t_mr)
    flap_d = d[D_FLAP_D:D_FLAP_D + 2]
    flap_d[0], flap_d[1] = a_d, b_d
    flap_s = d[D_FLAP_S:D_FLAP_S + 2]
    protect_group(p, bnd, chan_idx, _G_FLAP, flap_d, (0.0, 0.0), flap_s,
                  d[D_CASE + 6:D_CASE + 8], d[D_SIGMA + 6:D_SIGMA + 8])
    lam_a_dot = z[S_LAM_DOT + 12:S_LAM_DOT + 14]
    lam_a = dsc_filter(z, S_LAM_A, flap_s, p.k_lambda5_ps, dt_s, first, lam_a_dot)
    alpha, omega = xin[X_FLAP:X_FLAP + 2], xin[X_OMEGA:X_OMEGA + 3]
    e5 = d[D_E1 + 12:D_E1 + 14]
    e5[0], e5[1] = alpha[0] - lam_a[0], alpha[1] - lam_a[1]
    sodo_group(p, z, d, xin, first, dt_s, f1, e5, 6, 2, p.kappa31_ps, p.kappa32_ps2, coef)
    f_alpha = (-omega[1] - alpha[0] / p.tau_a_s, -omega[0] - alpha[1] / p.tau_b_s)
    g_alpha = (p.a_lon_rad / p.tau_a_s, p.b_lat_rad / p.tau_b_s)
    j_kgm2, e4 = p.inertia_kgm2, d[D_E1 + 9:D_E1 + 12]
    cross = (k_f * e4[1] / j_kgm2[1], k_f * e4[0] / j_kgm2[0])
    for i in range(2):
        v_alpha = lam_a_dot[i] - p.k5_ps[i] * e5[i] - f_alpha[i]
        if p.use_sodo != 0.0:
            v_alpha = v_alpha - d[D_DHAT + 6 + i]
        if gamma_c != 0.0:
            v_alpha = v_alpha - gamma_c * cross[i]
        u_alpha[i] = v_alpha / g_alpha[i]
    return t_tr


@register_jitable
def bound_margins(xin, bnd, chan_idx, d, off):
    """Per channel of ``STATE_CHANNELS``, the distance of the measured state to its nearer bound
    (NaN where unbounded) into d[off:off + 8]."""
    nb = bnd.shape[0] // 4
    for c in range(8):
        k = chan_idx[c]
        x = xin[_STATE_X[c]]
        d[off + c] = min(x - bnd[k], bnd[nb + k] - x) if k >= 0 else np.nan


@register_jitable
def update_end(p, xin, bnd, chan_idx, z, u, d):
    """The end of an update with the command ``u`` (as applied): the observers' next step starts
    from this sample's state, errors and f_nom under ``u``; then the remaining diagnostics
    (filter outputs, thrusts, margins)."""
    f0 = observer_nominal(p, xin, u[0], u[1], u[2], u[3])
    for i in range(8):
        z[S_X0 + i], z[S_F0 + i], z[S_E0 + i] = xin[_OBS_X[i]], f0[i], d[D_E1 + _OBS_E[i]]
    for i in range(4):
        z[S_U + i] = u[i]
    for i in range(14):
        d[D_LAM + i] = z[S_LAM_P + i]
    d[D_T_MR], d[D_T_TR] = u[0], u[1]
    bound_margins(xin, bnd, chan_idx, d, D_MARGIN)


@register_jitable
def safe_sodo_member(t_rel_s, dt_s, first, xin, ref, bnd, p, chan_idx, z, u, d):
    """One update of one helicopter (the module docstring's order).

    xin (14,), ref (18,): packed measured state and reference; bnd (4 nb,): the reference's
    bounds [lo, hi, lo_rate, hi_rate] over its nb names; chan_idx (8,): each of
    ``STATE_CHANNELS``' index in those names, -1 if unbounded; p: gains record; z (N_STATE,):
    the state vector, updated in place; u (4,), d (DIAG.size,): command and diagnostics, written
    (each intermediate that is a diagnostic is computed in place in ``d``; each SODO is
    advanced just before its estimate is used).
    ``t_rel_s`` is unused (the laws are time-invariant).
    """
    f1, coef = update_start(p, xin, z, first, dt_s)
    trig = euler_trig(xin[X_EUL:X_EUL + 3])
    e1, dh = d[D_E1:D_E1 + 3], d[D_DHAT:D_DHAT + 3]
    # position loop: V_d = -K1 e1 + dlam_P
    lam_p_dot = position_errors(p, bnd, chan_idx, ref, xin, z, d, dt_s, first)
    vel_d = d[D_VEL_D:D_VEL_D + 3]
    for i in range(3):
        vel_d[i] = lam_p_dot[i] - p.k1_ps[i] * e1[i]
    # velocity loop: the original controller Sigma_d = -g e3 - K2 e2 - e1 + dlam_V - dhat1
    lam_v_dot = velocity_errors(p, z, d, xin, first, dt_s, f1, coef[0])
    e2, sigma_d = d[D_E1 + 3:D_E1 + 6], d[D_SIGMA_D:D_SIGMA_D + 3]
    for i in range(3):
        sigma_d[i] = lam_v_dot[i] - p.k2_ps[i] * e2[i] - e1[i]
        if p.use_sodo != 0.0:
            sigma_d[i] = sigma_d[i] - dh[i]
    sigma_d[2] -= p.g_mps2
    # inverse solution 1: known non-collective force through the lag, thrust axis, thrust
    fx, fy, fz, _ = desired_force(p.mass_kg, z[S_LAG:S_LAG + 4], sigma_d, trig,
                                  d[D_FORCE_D:D_FORCE_D + 3])
    phi_d, theta_d, f_norm = thrust_axis_attitude(fx, fy, fz, trig)
    if p.thrust_on_shaft != 0.0:
        t_mr = shaft_thrust(p.thrust_floor_weight * (p.mass_kg * p.g_mps2), fx, fy, fz, trig)
    else:
        t_mr = f_norm
    attitude_loop(p, bnd, chan_idx, ref, xin, z, d, dt_s, first, phi_d, theta_d, trig)
    body_rate_loop(p, z, d, xin, first, dt_s, f1, coef[1], trig)
    u[0] = t_mr
    u[1] = flapping_loop(p, bnd, chan_idx, z, d, xin, first, dt_s, f1, coef[2], t_mr, p.gamma_c,
                         u[2:4])
    update_end(p, xin, bnd, chan_idx, z, u, d)


class SafeSodoController(Retunable, cp.CompiledController):
    """The paper's SODO-based safe tracking controller (and, by its gains, the Fig. 14 variants).

    Parameters
    ----------
    gains : SafeSodoGains, optional
        Nominal model, gains and variant switches; default: the proposed scheme.

    Notes
    -----
    ``update`` returns the command ``(T_mr [N], T_tr [N], T_a, T_b)`` in ``input_names`` order,
    shape ``(..., 4)``, and a ``Diag`` with the safe references, SPA cases (1.0, 2.0, 3.0: upper,
    lower, normal) and safety distances per channel group, the filter outputs, the errors
    e1..e5, the disturbance estimates and their derivative estimates, the desired force /
    thrust / moment and, per constrained channel, the distance of the measured state to its
    nearer bound (``margin_<channel>``). For one helicopter a scalar entry is a numpy float64.
    The contract's checks, packing and ``Diag`` are ``cp.CompiledController``'s.
    """

    input_names = INPUT_NAMES
    _who = "SafeSodoController"
    # what a variant with its own compiled update replaces (``safe_sodo_sat.py``)
    _gains_type, _member = SafeSodoGains, staticmethod(safe_sodo_member)
    _diag, _n_state = DIAG, N_STATE
    gain_view = SafeSodoGainParams  # SSODO_* parameters, live (gain_params.Retunable)

    def __init__(self, gains: SafeSodoGains | None = None):
        self.gains = g = gains or self._gains_type()
        self._setup(cp.compiled(self._member, check_safe_sodo),
                    cp.gains_record(self._record_values(g)), self._diag, STATE_CHANNELS)

    def _record_values(self, g: SafeSodoGains) -> dict:
        values = cp.dataclass_values(g)
        values["protection_code"] = PROTECTIONS.index(g.protection)
        return values

    def _initial_state(self, xin: np.ndarray) -> np.ndarray:
        """Zero disturbance estimates, force lag at the nominal hover thrusts and the measured
        flapping; the filters start at their inputs on the first update."""
        g = self.gains
        z = np.zeros(xin.shape[:-1] + (self._n_state,))
        kappa = ((g.kappa11_ps, g.kappa12_ps2), (g.kappa21_ps, g.kappa22_ps2),
                 (g.kappa31_ps, g.kappa32_ps2))
        for (k1, k2), sl in zip(kappa, (slice(X_VEL, X_VEL + 3), slice(X_OMEGA, X_OMEGA + 3),
                                        slice(X_FLAP, X_FLAP + 2))):
            n = sl.stop - sl.start
            o = sl.start - X_VEL if sl.start == X_VEL else (3 if sl.start == X_OMEGA else 6)
            z[..., S_Z1 + o:S_Z1 + o + n] = -k1 * xin[..., sl]
            z[..., S_Z2 + o:S_Z2 + o + n] = -k2 * xin[..., sl]
        weight_n = g.mass_kg * g.g_mps2
        z[..., S_LAG] = weight_n
        z[..., S_LAG + 1] = g.rotor_torque_nm(weight_n) / g.l_tr_m
        z[..., S_LAG + 2:S_LAG + 4] = xin[..., X_FLAP:X_FLAP + 2]
        return z

    def _shift_observers(self, z, x_reset, old, new) -> None:
        """The SODOs' zeta1, zeta2 for new kappa (``gain_params.Retunable``): at the last
        update's observed states (stored in ``z``), or at reset's."""
        x = (z[..., S_X0:S_X0 + 8].copy() if x_reset is None
             else x_reset[..., list(_OBS_X)])
        for c0, n, k1, k2 in ((0, 3, "kappa11_ps", "kappa12_ps2"), (3, 3, "kappa21_ps",
                              "kappa22_ps2"), (6, 2, "kappa31_ps", "kappa32_ps2")):
            xs = x[..., c0:c0 + n]
            shift_estimate(z, S_Z1 + c0, xs, getattr(old, k1), getattr(new, k1))
            shift_estimate(z, S_Z2 + c0, xs, getattr(old, k2), getattr(new, k2))
