"""A saturation-aware SPA + DSC + SODO controller that degrades instead of failing (OURS).

``safe_sodo_sat`` is the 2023 paper's safe tracking controller (``safe_sodo.py``: H. Ma, M. Chen,
Q. Wu, "Disturbance Observer-Based Safe Tracking Control for Unmanned Helicopters With Partial
State Constraints and Disturbances", IEEE/CAA J. Autom. Sinica 2023; spec
``paper-ma2023-spa-sodo.md`` sections 5-9, everything there RECONSTRUCTED) with what the paper
leaves out (its Remark 5: unconstrained actuators; spec section 13 item 6: no anti-windup, and
with the disturbances doubled the narrow pitch band lets the X error wind up and, through the
heading, push Y out of its bound and then lose the aircraft). Where the inputs are not
saturated and no allocation limit is reached, its update is the paper's; all of the following
is OURS, following the literature cited:

* Known actuators: magnitude and slew limits of the model's inputs
  (``nominal.six_dof_actuator_limits``, where they are declared, for the nominal mass; the
  gains may give others). The command is saturated and slew-limited by the controller itself,
  so the applied input is the command it sends whenever the plant's limits contain these, and
  the SODOs and the force lag run on that applied, saturated input, never on the unsaturated
  demand (the observers' wind-up that Chen, Ge & Ren avoid by feeding the saturated input to
  their estimators).
* Priority allocation of the thrust vector (inverse solution 1): the attitude references are
  kept inside the band the attitude SPA lets through (``x_l + sigma .. x_u - sigma``, at the SPA's
  look-ahead, ``tilt_band_use`` of its half-width), so the virtual attitude reference is one the
  inputs can track; within it the vertical thrust for Z is allotted first (main-rotor limits),
  then the tilt that holds Y (the heading-frame forward/right force pair that gives the demanded
  north-east Y force, if any is inside the tilt box), and X takes what is left. This is the
  "priorities when not every bound can be held" (attitude and flapping first: their SPAs are
  untouched and the allocation never asks for more than their bands).
* Anti-windup by an auxiliary (compensating) system, as in command-filtered backstepping:
  J. A. Farrell, M. Polycarpou, M. Sharma, W. Dong, "Command Filtered Backstepping", IEEE Trans.
  Automatic Control 54(6), 2009, and the auxiliary system for input constraints of M. Chen,
  S. S. Ge, B. Ren, "Adaptive tracking control of uncertain MIMO nonlinear systems with input
  constraints", Automatica 47(3), 2011. The shortfall of the allocated acceleration
  ``Delta = (f_a - f) / m`` drives ``xi2' = -K2 xi2 + Delta`` and the magnitude limit of the
  velocity command (``|V_d - lambda_P'| <= vel_err_max_mps``, Farrell's magnitude-limited command
  filter) drives ``xi1' = -K1 xi1 + xi2 + (V_d - V_d0)``; the velocity law uses the compensated
  position error ``e1 - xi1``. Then ``(e1 - xi1, e2 - xi2)`` obeys the paper's unsaturated error
  dynamics and the windup goes into xi, which decays once the limits are left. The DSC filters
  stay the paper's first-order filters; their inputs are the limited commands, so they do not
  wind up (what they lag is not compensated, as in the paper).
* Warning before a bound it cannot hold is crossed (OURS): per bounded position channel, the
  position is predicted over ``warn_horizon_s`` under the best effort the allocation allows
  (the extreme achievable acceleration away from the nearer bound, with the SODO's disturbance
  estimate held) against the bound moving at its present rate; if even that crosses, the
  predicted time to the crossing is in the diagnostics (``predicted_crossing_s``, 8 channels in
  ``STATE_CHANNELS`` order, -1 where none; ``warn_channel`` the soonest, -1 if none;
  ``warn_in_s``, -1 if none).
  Attitude and flapping never have a prediction: the allocation keeps their references inside
  their bands by construction.

Discretisation (OURS): the auxiliary system's two first-order stages take the blocks' exact
exponential step with their inputs held from the last update (the same step as the DSC
filters); everything else is ``safe_sodo``'s. Compiled like ``safe_sodo`` (one numba member
function; a batch member equals the single controller bit for bit); the wrapper is
``SafeSodoController``'s with this member, state and diagnostics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from . import _compiled as cp
from ._compiled import R_EUL, R_EUL_RATE, R_POS, R_VEL, X_EUL, X_FLAP, X_OMEGA, X_POS, X_VEL
from .nominal import rotor_torque_kernel, six_dof_actuator_limits
from .blocks.filters import filter_step_kernel
from .blocks.observer import sodo_coefficients_kernel
from .safe_sodo import (
    _G_EULER, _G_FLAP, _G_POS, _OBS_X, DIAG as _PAPER_DIAG, N_STATE as _PAPER_N_STATE,
    S_E0, S_F0, S_LAG, S_LAM_A, S_LAM_DOT, S_LAM_E, S_LAM_P, S_LAM_V, S_LAM_W, S_U, S_X0,
    STATE_CHANNELS, SafeSodoController, SafeSodoGains, check_safe_sodo, dsc_filter,
    observer_nominal, protect_group, rotate, sodo_group,
)

N_CHANNELS = len(STATE_CHANNELS)
NO_CROSSING = -1.0
"""``predicted_crossing_s`` / ``warn_in_s`` of a channel without a prediction (diagnostics stay
finite, the contract's)."""


@dataclass(frozen=True)
class SafeSodoSatGains(SafeSodoGains):
    """The paper's gains (``SafeSodoGains``) and the saturation-aware additions (OURS).

    ``act_lo`` / ``act_hi`` / ``act_rate_per_s``: the inputs' limits in ``input_names`` order;
    None (default): the model's declared limits for ``mass_kg``.
    """

    act_lo: tuple[float, float, float, float] | None = None
    act_hi: tuple[float, float, float, float] | None = None
    act_rate_per_s: tuple[float, float, float, float] | None = None
    vel_err_max_mps: float = 3.0  # |V_d - lambda_P'| limit (magnitude-limited command)
    tilt_band_use: float = 0.9  # fraction of the attitude SPA's inner half-band allotted
    tilt_max_rad: float = 0.5  # tilt allotted on an attitude channel without a bound
    warn_horizon_s: float = 3.0  # look-ahead of the crossing prediction

    def __post_init__(self):
        super().__post_init__()
        if not 0.0 < self.tilt_band_use <= 1.0:
            raise ValueError(f"tilt_band_use must be in (0, 1], got {self.tilt_band_use!r}")
        for name in ("vel_err_max_mps", "tilt_max_rad", "warn_horizon_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        lo, hi, rate = self.actuator_limits()
        if not (len(lo) == len(hi) == len(rate) == cp.N_U and np.all(np.isfinite(lo + hi + rate))
                and np.all(np.array(lo) < np.array(hi)) and np.all(np.array(rate) > 0.0)):
            raise ValueError(f"actuator limits need 4 finite lo < hi and rates > 0, got "
                             f"{lo}, {hi}, {rate}")

    def actuator_limits(self):
        """(lo, hi, rate_per_s) of the inputs: the given ones, else the model's declared ones."""
        lo, hi, rate = six_dof_actuator_limits(self.mass_kg, self.g_mps2)
        return (tuple(self.act_lo or lo), tuple(self.act_hi or hi),
                tuple(self.act_rate_per_s or rate))


# -- state vector: safe_sodo's, then the auxiliary system xi1 (3), xi2 (3) and its held inputs,
# the allocation shortfall Delta (3) and the velocity-command clip V_d - V_d0 (3)
S_XI1 = _PAPER_N_STATE
S_XI2, S_DELTA, S_DV = S_XI1 + 3, S_XI1 + 6, S_XI1 + 9
N_STATE = S_XI1 + 12

DIAG = cp.DiagLayout([
    *((name, (w.stop - w.start) if isinstance(w, slice) else 0)
      for name, w in _PAPER_DIAG.index.items()),
    ("xi1_ned_m", 3), ("xi2_ned_mps", 3), ("alloc_delta_ned_mps2", 3),
    ("accel_min_ned_mps2", 3), ("accel_max_ned_mps2", 3), ("u_demand", 4),
    ("predicted_crossing_s", N_CHANNELS), ("warn_channel", 0), ("warn_in_s", 0),
])
_D = {k: (v.start if isinstance(v, slice) else v) for k, v in DIAG.index.items()}
D_POS_S, D_EUL_D, D_EUL_S, D_FLAP_D, D_FLAP_S = (_D[k] for k in (
    "pos_s_ned_m", "euler_d_rad", "euler_s_rad", "flap_d_rad", "flap_s_rad"))
D_CASE, D_SIGMA, D_LAM = _D["spa_case_pos"], _D["spa_sigma_pos_m"], _D["lambda_pos_ned_m"]
D_VEL_D, D_OMEGA_D, D_E1 = _D["vel_d_ned_mps"], _D["omega_d_frd_radps"], _D["e1_pos_ned_m"]
D_DHAT = _D["dhat1_ned_mps2"]
D_SIGMA_D, D_FORCE_D, D_T_MR, D_T_TR = (_D[k] for k in (
    "sigma_d_ned_mps2", "force_d_ned_n", "t_mr_d_n", "t_tr_d_n"))
D_MOMENT_D, D_MARGIN = _D["moment_d_frd_nm"], _D["margin_pos_n_m"]
D_XI1, D_XI2, D_DELTA = _D["xi1_ned_m"], _D["xi2_ned_mps"], _D["alloc_delta_ned_mps2"]
D_AMIN, D_AMAX, D_UDEM = _D["accel_min_ned_mps2"], _D["accel_max_ned_mps2"], _D["u_demand"]
D_CROSS, D_WARN_CH, D_WARN_IN = (_D[k] for k in ("predicted_crossing_s", "warn_channel",
                                                 "warn_in_s"))


@register_jitable
def bound_of(bnd, chan_idx, c):
    """(present, lo, hi, lo_rate, hi_rate) of channel c in the packed bounds."""
    k = chan_idx[c]
    if k < 0:
        return False, 0.0, 0.0, 0.0, 0.0
    nb = bnd.shape[0] // 4
    return True, bnd[k], bnd[nb + k], bnd[2 * nb + k], bnd[3 * nb + k]


@register_jitable
def tilt_band(p, bnd, chan_idx, c):
    """(lo, hi) [rad] the allocation may ask of attitude channel c: the attitude SPA's inner band
    at its look-ahead (x_l + dx_l + sigma .. x_u + dx_u - sigma), ``tilt_band_use`` of its
    half-width about its middle; +-tilt_max_rad without a bound."""
    present, lo, hi, lo_rate, hi_rate = bound_of(bnd, chan_idx, c)
    if not present:
        return -p.tilt_max_rad, p.tilt_max_rad
    sigma = (hi - lo) / p.spa_beta
    la = p.lookahead_att_s
    hi_e, lo_e = hi + hi_rate * la - sigma, lo + lo_rate * la + sigma
    mid, half = 0.5 * (hi_e + lo_e), max(0.5 * (hi_e - lo_e), 0.0) * p.tilt_band_use
    return mid - half, mid + half


@register_jitable
def allocate(p, bnd, chan_idx, fx, fy, fz, spsi, cpsi, weight_n, box):
    """The allocated force (fx_a, fy_a, fz_a) [N, NED] for the demanded one (module docstring):
    vertical thrust W = -f_z within the main rotor's reach first, then the heading-frame
    forward force s and right force r inside the tilt box (s in -W tan[theta], r in W tan[phi],
    conservative for the roll), choosing on the line of the demanded Y force the point nearest
    to the demanded X force, or, if Y cannot be had, the point of the box nearest to it. Writes the box
    [s_lo, s_hi, r_lo, r_hi, w_lo, w_hi] into ``box``."""
    th_lo, th_hi = tilt_band(p, bnd, chan_idx, _G_EULER + 1)
    ph_lo, ph_hi = tilt_band(p, bnd, chan_idx, _G_EULER)
    tilt = max(abs(th_lo), abs(th_hi)) + max(abs(ph_lo), abs(ph_hi))
    w_lo = p.thrust_floor_weight * weight_n
    w_hi = max(p.act_hi[0] * np.cos(min(tilt, 1.4)), w_lo)
    w = min(max(-fz, w_lo), w_hi)
    s_lo, s_hi = -w * np.tan(th_hi), -w * np.tan(th_lo)
    r_lo, r_hi = w * np.tan(ph_lo), w * np.tan(ph_hi)
    box[0], box[1], box[2], box[3], box[4], box[5] = s_lo, s_hi, r_lo, r_hi, w_lo, w_hi
    s_d, r_d = fx * cpsi + fy * spsi, -fx * spsi + fy * cpsi
    if s_lo <= s_d <= s_hi and r_lo <= r_d <= r_hi:
        return fx, fy, -w  # inside the box: the demand as it is (the paper's force)
    # X's forward force inside the box, then the right force that keeps the demanded Y force;
    # if even the box's right force cannot, the forward force helps Y (Y before X)
    s = min(max(s_d, s_lo), s_hi)
    r_y = (fy - s * spsi) / cpsi if cpsi > 1e-3 else r_d
    r = min(max(r_y, r_lo), r_hi)
    if r != r_y and abs(spsi) > 1e-6:
        s = min(max((fy - r * cpsi) / spsi, s_lo), s_hi)
    return s * cpsi - r * spsi, s * spsi + r * cpsi, -w


@register_jitable
def first_crossing_s(gap, gap_rate, half_acc, horizon_s):
    """Smallest t in [0, horizon_s] with gap + gap_rate t + half_acc t^2 <= 0, else NaN."""
    if gap <= 0.0:
        return 0.0
    best = np.nan
    if abs(half_acc) < 1e-12:
        if gap_rate < 0.0:
            best = -gap / gap_rate
    else:
        disc = gap_rate * gap_rate - 4.0 * half_acc * gap
        if disc >= 0.0:
            sq = np.sqrt(disc)
            for t in ((-gap_rate - sq) / (2.0 * half_acc), (-gap_rate + sq) / (2.0 * half_acc)):
                if t >= 0.0 and not t >= best:
                    best = t
    return best if best <= horizon_s else np.nan


@register_jitable
def predict_crossings(p, bnd, chan_idx, pos, vel, a_min, a_max, d):
    """Per bounded position channel the predicted time to crossing a bound under best effort
    (module docstring), the soonest channel and its time, into ``d``."""
    soon, soon_c = np.inf, -1
    for c in range(N_CHANNELS):
        d[D_CROSS + c] = NO_CROSSING
    for c in range(3):
        present, lo, hi, lo_rate, hi_rate = bound_of(bnd, chan_idx, _G_POS + c)
        if not present:
            continue
        t_up = first_crossing_s(hi - pos[c], hi_rate - vel[c], -0.5 * a_min[c],
                                p.warn_horizon_s)
        t_lo = first_crossing_s(pos[c] - lo, vel[c] - lo_rate, 0.5 * a_max[c],
                                p.warn_horizon_s)
        t = min(t_up, t_lo) if t_up == t_up and t_lo == t_lo else (t_up if t_up == t_up else t_lo)
        d[D_CROSS + c] = t if t == t else NO_CROSSING
        if t == t and t < soon:
            soon, soon_c = t, c
    d[D_WARN_CH] = soon_c
    d[D_WARN_IN] = soon if soon_c >= 0 else NO_CROSSING


@register_jitable
def saturate_inputs(p, first, dt_s, demand, z, u):
    """The command u: the demand inside the inputs' magnitude limits and within one period's
    slew of the last command (the first update after a reset: magnitude only)."""
    for i in range(cp.N_U):
        lo, hi = p.act_lo[i], p.act_hi[i]
        if not first:
            step = p.act_rate_per_s[i] * dt_s
            lo, hi = max(lo, z[S_U + i] - step), min(hi, z[S_U + i] + step)
        u[i] = min(max(demand[i], lo), hi)


@register_jitable
def safe_sodo_sat_member(t_rel_s, dt_s, first, xin, ref, bnd, p, chan_idx, z, u, d):
    """One update of one helicopter: ``safe_sodo_member``'s order, with the auxiliary system's
    step before the position loop, the magnitude-limited velocity command, the compensated
    position error in the velocity law, the priority allocation in inverse solution 1, the
    saturated command at the end and the crossing prediction (module docstring)."""
    g_mps2, mass_kg = p.g_mps2, p.mass_kg
    j_kgm2 = p.inertia_kgm2
    use_sodo = p.use_sodo != 0.0
    kappa1 = (p.kappa11_ps, p.kappa21_ps, p.kappa31_ps)
    kappa2 = (p.kappa12_ps2, p.kappa22_ps2, p.kappa32_ps2)
    # z[S_U] holds the last *applied* (saturated) command: the observers' and the lag's input
    f1 = observer_nominal(p, xin, z[S_U], z[S_U + 1], z[S_U + 2], z[S_U + 3])
    coef = (sodo_coefficients_kernel(kappa1[0], kappa2[0], dt_s),
            sodo_coefficients_kernel(kappa1[1], kappa2[1], dt_s),
            sodo_coefficients_kernel(kappa1[2], kappa2[2], dt_s))
    if not first:  # the force lag's and the auxiliary system's steps, inputs held
        lag_in = (z[S_U], z[S_U + 1], xin[X_FLAP], xin[X_FLAP + 1])
        for i in range(4):
            z[S_LAG + i], _ = filter_step_kernel(z[S_LAG + i], lag_in[i], 1.0 / p.force_lag_s,
                                                 dt_s)
        for i in range(3):
            k1, k2 = p.k1_ps[i], p.k2_ps[i]
            z[S_XI2 + i], _ = filter_step_kernel(z[S_XI2 + i], z[S_DELTA + i] / k2, k2, dt_s)
            z[S_XI1 + i], _ = filter_step_kernel(z[S_XI1 + i],
                                                 (z[S_XI2 + i] + z[S_DV + i]) / k1, k1, dt_s)
    dh = d[D_DHAT:D_DHAT + 8]

    pos = xin[X_POS:X_POS + 3]
    vel = xin[X_VEL:X_VEL + 3]
    eul = xin[X_EUL:X_EUL + 3]
    omega = xin[X_OMEGA:X_OMEGA + 3]
    alpha = xin[X_FLAP:X_FLAP + 2]
    sphi, sth, spsi = np.sin(eul[0]), np.sin(eul[1]), np.sin(eul[2])
    cphi, cth, cpsi = np.cos(eul[0]), np.cos(eul[1]), np.cos(eul[2])
    p_r, q_r, r_r = omega[0], omega[1], omega[2]
    a, b = alpha[0], alpha[1]
    case = d[D_CASE:D_CASE + 8]
    sigma = d[D_SIGMA:D_SIGMA + 8]
    e1, e2, e3 = d[D_E1:D_E1 + 3], d[D_E1 + 3:D_E1 + 6], d[D_E1 + 6:D_E1 + 9]
    e4, e5 = d[D_E1 + 9:D_E1 + 12], d[D_E1 + 12:D_E1 + 14]
    lam_dot = z[S_LAM_DOT:S_LAM_DOT + 14]
    xi1, xi2 = z[S_XI1:S_XI1 + 3], z[S_XI2:S_XI2 + 3]

    # position loop: SPA on P_d, e1, V_d limited about lambda_P' (its clip drives xi1)
    pos_s = d[D_POS_S:D_POS_S + 3]
    protect_group(p, bnd, chan_idx, _G_POS, ref[R_POS:R_POS + 3], ref[R_VEL:R_VEL + 3],
                  pos_s, case[0:3], sigma[0:3])
    lam_p_dot = lam_dot[0:3]
    lam_p = dsc_filter(z, S_LAM_P, pos_s, p.k_lambda1_ps, dt_s, first, lam_p_dot)
    vel_d = d[D_VEL_D:D_VEL_D + 3]
    for i in range(3):
        e1[i] = pos[i] - lam_p[i]
        v0 = lam_p_dot[i] - p.k1_ps[i] * e1[i]
        vel_d[i] = min(max(v0, lam_p_dot[i] - p.vel_err_max_mps),
                       lam_p_dot[i] + p.vel_err_max_mps)
        z[S_DV + i] = vel_d[i] - v0
    # velocity loop, with the compensated position error e1 - xi1
    lam_v_dot = lam_dot[3:6]
    lam_v = dsc_filter(z, S_LAM_V, vel_d, p.k_lambda2_ps, dt_s, first, lam_v_dot)
    sigma_d = d[D_SIGMA_D:D_SIGMA_D + 3]
    for i in range(3):
        e2[i] = vel[i] - lam_v[i]
    sodo_group(p, z, d, xin, first, dt_s, f1, e2, 0, 3, kappa1[0], kappa2[0], coef[0])
    for i in range(3):
        sigma_d[i] = lam_v_dot[i] - p.k2_ps[i] * e2[i] - (e1[i] - xi1[i])
        if use_sodo:
            sigma_d[i] = sigma_d[i] - dh[i]
    sigma_d[2] -= g_mps2

    # inverse solution 1: known non-collective force through the lag, then the allocation
    t_hat, t_tr_hat, a_hat, b_hat = z[S_LAG], z[S_LAG + 1], z[S_LAG + 2], z[S_LAG + 3]
    dfx, dfy = -t_hat * np.sin(a_hat), t_hat * np.sin(b_hat) - t_tr_hat
    dfz = t_hat * (1.0 - np.cos(a_hat) * np.cos(b_hat))
    rdf = rotate(sphi, cphi, sth, cth, spsi, cpsi, dfx, dfy, dfz)
    fx = mass_kg * sigma_d[0] - rdf[0]
    fy = mass_kg * sigma_d[1] - rdf[1]
    fz = mass_kg * sigma_d[2] - rdf[2]
    d[D_FORCE_D], d[D_FORCE_D + 1], d[D_FORCE_D + 2] = fx, fy, fz
    weight_n = mass_kg * g_mps2
    box = np.empty(6)
    fx, fy, fz = allocate(p, bnd, chan_idx, fx, fy, fz, spsi, cpsi, weight_n, box)
    f_dem = (d[D_FORCE_D], d[D_FORCE_D + 1], d[D_FORCE_D + 2])
    f_al = (fx, fy, fz)
    for i in range(3):
        z[S_DELTA + i] = (f_al[i] - f_dem[i]) / mass_kg
        d[D_DELTA + i] = z[S_DELTA + i]
    f_norm = np.sqrt(fx * fx + fy * fy + fz * fz)
    f_inv = 1.0 / max(f_norm, 1e-9)
    ux, uy, uz = -fx * f_inv, -fy * f_inv, -fz * f_inv
    phi_d = np.arcsin(min(max(ux * spsi - uy * cpsi, -1.0), 1.0))
    theta_d = np.arctan2(ux * cpsi + uy * spsi, uz)
    if p.thrust_on_shaft != 0.0:
        shaft = rotate(sphi, cphi, sth, cth, spsi, cpsi, 0.0, 0.0, 1.0)
        t_mr = max(p.thrust_floor_weight * weight_n,
                   -(fx * shaft[0] + fy * shaft[1] + fz * shaft[2]))
    else:
        t_mr = f_norm
    # the best-effort acceleration range per NED axis (the crossing prediction's)
    s_lo, s_hi, r_lo, r_hi, w_lo, w_hi = box[0], box[1], box[2], box[3], box[4], box[5]
    a_min, a_max = d[D_AMIN:D_AMIN + 3], d[D_AMAX:D_AMAX + 3]
    fx_lo = min(s_lo * cpsi, s_hi * cpsi) + min(-r_lo * spsi, -r_hi * spsi)
    fx_hi = max(s_lo * cpsi, s_hi * cpsi) + max(-r_lo * spsi, -r_hi * spsi)
    fy_lo = min(s_lo * spsi, s_hi * spsi) + min(r_lo * cpsi, r_hi * cpsi)
    fy_hi = max(s_lo * spsi, s_hi * spsi) + max(r_lo * cpsi, r_hi * cpsi)
    f_lo, f_hi = (fx_lo, fy_lo, -w_hi), (fx_hi, fy_hi, -w_lo)
    for i in range(3):
        base = rdf[i] / mass_kg + (g_mps2 if i == 2 else 0.0) + dh[i]
        a_min[i], a_max[i] = base + f_lo[i] / mass_kg, base + f_hi[i] / mass_kg

    # attitude loop: SPA on [phi_d, theta_d] (virtual) and psi_d (original)
    eul_d = d[D_EUL_D:D_EUL_D + 3]
    eul_d[0], eul_d[1], eul_d[2] = phi_d, theta_d, ref[R_EUL + 2]
    eul_s = d[D_EUL_S:D_EUL_S + 3]
    protect_group(p, bnd, chan_idx, _G_EULER, eul_d, (0.0, 0.0, ref[R_EUL_RATE + 2]), eul_s,
                  case[3:6], sigma[3:6])
    lam_e_dot = lam_dot[6:9]
    lam_e = dsc_filter(z, S_LAM_E, eul_s, p.k_lambda3_ps, dt_s, first, lam_e_dot)
    for i in range(3):
        e3[i] = eul[i] - lam_e[i]
    e3[2] = np.remainder(e3[2] + np.pi, 2.0 * np.pi) - np.pi
    w = (lam_e_dot[0] - p.k3_ps[0] * e3[0], lam_e_dot[1] - p.k3_ps[1] * e3[1],
         lam_e_dot[2] - p.k3_ps[2] * e3[2])
    omega_d = d[D_OMEGA_D:D_OMEGA_D + 3]
    omega_d[0] = w[0] - sth * w[2]
    omega_d[1] = cphi * w[1] + sphi * cth * w[2]
    omega_d[2] = -sphi * w[1] + cphi * cth * w[2]

    # body-rate loop: M_d
    lam_w_dot = lam_dot[9:12]
    lam_w = dsc_filter(z, S_LAM_W, omega_d, p.k_lambda4_ps, dt_s, first, lam_w_dot)
    for i in range(3):
        e4[i] = omega[i] - lam_w[i]
    sodo_group(p, z, d, xin, first, dt_s, f1, e4, 3, 3, kappa1[1], kappa2[1], coef[1])
    tth = sth / cth
    ht_e3 = (e3[0], sphi * tth * e3[0] + cphi * e3[1] + sphi / cth * e3[2],
             cphi * tth * e3[0] - sphi * e3[1] + cphi / cth * e3[2])
    jw = (j_kgm2[0] * p_r, j_kgm2[1] * q_r, j_kgm2[2] * r_r)
    gyro = (q_r * jw[2] - r_r * jw[1], r_r * jw[0] - p_r * jw[2],
            p_r * jw[1] - q_r * jw[0])
    moment_d = d[D_MOMENT_D:D_MOMENT_D + 3]
    for i in range(3):
        acc_w = lam_w_dot[i] - p.k4_ps[i] * e4[i] - ht_e3[i]
        if use_sodo:
            acc_w = acc_w - dh[3 + i]
        moment_d[i] = j_kgm2[i] * acc_w + gyro[i]

    # inverse solution 2 (with the thrust that will be applied), flapping loop
    t_mr_app = min(max(t_mr, p.act_lo[0]), p.act_hi[0])
    if not first:
        step = p.act_rate_per_s[0] * dt_s
        t_mr_app = min(max(t_mr_app, z[S_U] - step), z[S_U] + step)
    torque = rotor_torque_kernel(t_mr_app, p.c_q_m_per_sqrtn, p.d_q_nm)
    t_tr = (moment_d[2] + torque) / p.l_tr_m
    k_f = p.k_beta_nm_per_rad + p.h_mr_m * t_mr_app
    flap_d = d[D_FLAP_D:D_FLAP_D + 2]
    flap_d[0], flap_d[1] = moment_d[1] / k_f, (moment_d[0] + p.h_tr_m * t_tr) / k_f
    flap_s = d[D_FLAP_S:D_FLAP_S + 2]
    protect_group(p, bnd, chan_idx, _G_FLAP, flap_d, (0.0, 0.0), flap_s, case[6:8],
                  sigma[6:8])
    lam_a_dot = lam_dot[12:14]
    lam_a = dsc_filter(z, S_LAM_A, flap_s, p.k_lambda5_ps, dt_s, first, lam_a_dot)
    e5[0], e5[1] = alpha[0] - lam_a[0], alpha[1] - lam_a[1]
    sodo_group(p, z, d, xin, first, dt_s, f1, e5, 6, 2, kappa1[2], kappa2[2], coef[2])
    f_alpha = (-q_r - a / p.tau_a_s, -p_r - b / p.tau_b_s)
    g_alpha = (p.a_lon_rad / p.tau_a_s, p.b_lat_rad / p.tau_b_s)
    demand = d[D_UDEM:D_UDEM + 4]
    demand[0], demand[1] = t_mr, t_tr
    for i in range(2):
        v_alpha = lam_a_dot[i] - p.k5_ps[i] * e5[i] - f_alpha[i]
        if use_sodo:
            v_alpha = v_alpha - dh[6 + i]
        demand[2 + i] = v_alpha / g_alpha[i]
    saturate_inputs(p, first, dt_s, demand, z, u)

    # the observers' next step starts from this sample under the applied (saturated) command
    f0 = observer_nominal(p, xin, u[0], u[1], u[2], u[3])
    errs = (e2[0], e2[1], e2[2], e4[0], e4[1], e4[2], e5[0], e5[1])
    for i in range(8):
        z[S_X0 + i], z[S_F0 + i], z[S_E0 + i] = xin[_OBS_X[i]], f0[i], errs[i]
    for i in range(4):
        z[S_U + i] = u[i]

    for i in range(14):
        d[D_LAM + i] = z[S_LAM_P + i]
    for i in range(3):
        d[D_XI1 + i], d[D_XI2 + i] = xi1[i], xi2[i]
    d[D_T_MR], d[D_T_TR] = u[0], u[1]
    nb = bnd.shape[0] // 4
    meas = (pos[0], pos[1], pos[2], eul[0], eul[1], eul[2], alpha[0], alpha[1])
    for c in range(8):
        k = chan_idx[c]
        d[D_MARGIN + c] = min(meas[c] - bnd[k], bnd[nb + k] - meas[c]) if k >= 0 else np.nan
    predict_crossings(p, bnd, chan_idx, pos, vel, a_min, a_max, d)


class SafeSodoSatController(SafeSodoController):
    """The saturation-aware safe tracker (module docstring): ``SafeSodoController``'s contract
    and diagnostics, plus ``xi1_ned_m``, ``xi2_ned_mps`` (auxiliary system),
    ``alloc_delta_ned_mps2`` (allocation shortfall), ``accel_min/max_ned_mps2`` (best-effort
    range), ``u_demand`` (the command before saturation), ``predicted_crossing_s`` (8,),
    ``warn_channel`` (index into ``STATE_CHANNELS``, -1: none) and ``warn_in_s``.

    ``bound_warning()`` gives the last update's soonest predicted crossing, ``(channel name,
    seconds ahead)``, or None (one helicopter), for the flight software's warning.
    """

    _who = "SafeSodoSatController"
    _diag, _n_state = DIAG, N_STATE

    @staticmethod
    def _default_gains() -> SafeSodoSatGains:
        return SafeSodoSatGains()

    @staticmethod
    def _compile() -> cp.Kernels:
        return cp.compiled(safe_sodo_sat_member, check_safe_sodo)

    def _record_values(self, g: SafeSodoSatGains) -> dict:
        if not isinstance(g, SafeSodoSatGains):
            raise TypeError(f"{self._who} needs SafeSodoSatGains, got {type(g).__name__}")
        values = super()._record_values(g)
        lo, hi, rate = g.actuator_limits()
        values.update(act_lo=lo, act_hi=hi, act_rate_per_s=rate)
        return values

    def update(self, t_s, x, ref):
        cmd, diag = super().update(t_s, x, ref)
        self._last_diag = diag
        return cmd, diag

    def bound_warning(self) -> tuple[str, float] | None:
        """The soonest predicted crossing of the last update, or None (a batch: None)."""
        diag = getattr(self, "_last_diag", None)
        if diag is None or self._batch != ():
            return None
        v = diag.values
        c = int(v["warn_channel"])
        return (STATE_CHANNELS[c], float(v["warn_in_s"])) if c >= 0 else None
