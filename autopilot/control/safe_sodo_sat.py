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
function; a batch member equals the single controller bit for bit), from ``safe_sodo``'s step
helpers with the additions between them; the wrapper is ``SafeSodoController``'s with this
member, state and diagnostics. The flapping law leaves out the paper's optional e4 cross-term
(``gamma_c``, 0 in the paper's reconstruction), as it did when this variant was written.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from . import _compiled as cp
from ._compiled import X_EUL, X_POS, X_VEL
from .nominal import six_dof_actuator_limits
from .blocks.filters import filter_step_kernel
from .blocks.inverse import desired_force, euler_trig, shaft_thrust, thrust_axis_attitude
from .safe_sodo import (
    _G_EULER, _G_POS, D_DHAT, D_E1, D_FORCE_D, D_SIGMA_D, D_VEL_D, DIAG as _PAPER_DIAG,
    N_STATE as _PAPER_N_STATE, S_LAG, S_U, STATE_CHANNELS, SafeSodoController, SafeSodoGains,
    attitude_loop, body_rate_loop, flapping_loop, position_errors,
    update_end, update_start, velocity_errors,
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
assert all(_D[k] == (v.start if isinstance(v, slice) else v)
           for k, v in _PAPER_DIAG.index.items())  # the paper's steps write at its offsets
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
    """One update of one helicopter: ``safe_sodo_member``'s steps, with the auxiliary system's
    step before the position loop, the magnitude-limited velocity command, the compensated
    position error in the velocity law, the priority allocation in inverse solution 1, the
    saturated command at the end and the crossing prediction (module docstring).
    Over 80 lines: one control period's laws in the order of the equations; the steps another
    controller shares are jit helpers, the rest reads as the equations it implements."""
    # z[S_U] holds the last *applied* (saturated) command: the observers' and the lag's input
    f1, coef = update_start(p, xin, z, first, dt_s)
    if not first:  # the auxiliary system's step, inputs held
        for i in range(3):
            k1, k2 = p.k1_ps[i], p.k2_ps[i]
            z[S_XI2 + i], _ = filter_step_kernel(z[S_XI2 + i], z[S_DELTA + i] / k2, k2, dt_s)
            z[S_XI1 + i], _ = filter_step_kernel(z[S_XI1 + i],
                                                 (z[S_XI2 + i] + z[S_DV + i]) / k1, k1, dt_s)
    trig = euler_trig(xin[X_EUL:X_EUL + 3])
    spsi, cpsi = trig[4], trig[5]
    e1, dh = d[D_E1:D_E1 + 3], d[D_DHAT:D_DHAT + 3]
    xi1, xi2 = z[S_XI1:S_XI1 + 3], z[S_XI2:S_XI2 + 3]

    # position loop: V_d limited about lambda_P' (its clip drives xi1)
    lam_p_dot = position_errors(p, bnd, chan_idx, ref, xin, z, d, dt_s, first)
    vel_d = d[D_VEL_D:D_VEL_D + 3]
    for i in range(3):
        v0 = lam_p_dot[i] - p.k1_ps[i] * e1[i]
        vel_d[i] = min(max(v0, lam_p_dot[i] - p.vel_err_max_mps),
                       lam_p_dot[i] + p.vel_err_max_mps)
        z[S_DV + i] = vel_d[i] - v0
    # velocity loop, with the compensated position error e1 - xi1
    lam_v_dot = velocity_errors(p, z, d, xin, first, dt_s, f1, coef[0])
    e2, sigma_d = d[D_E1 + 3:D_E1 + 6], d[D_SIGMA_D:D_SIGMA_D + 3]
    for i in range(3):
        sigma_d[i] = lam_v_dot[i] - p.k2_ps[i] * e2[i] - (e1[i] - xi1[i])
        if p.use_sodo != 0.0:
            sigma_d[i] = sigma_d[i] - dh[i]
    sigma_d[2] -= p.g_mps2

    # inverse solution 1: known non-collective force through the lag, then the allocation
    mass_kg, weight_n = p.mass_kg, p.mass_kg * p.g_mps2
    fx_d, fy_d, fz_d, rdf = desired_force(mass_kg, z[S_LAG:S_LAG + 4], sigma_d, trig,
                                          d[D_FORCE_D:D_FORCE_D + 3])
    box = np.empty(6)
    fx, fy, fz = allocate(p, bnd, chan_idx, fx_d, fy_d, fz_d, spsi, cpsi, weight_n, box)
    f_dem = (fx_d, fy_d, fz_d)
    f_al = (fx, fy, fz)
    for i in range(3):
        z[S_DELTA + i] = (f_al[i] - f_dem[i]) / mass_kg
        d[D_DELTA + i] = z[S_DELTA + i]
    phi_d, theta_d, f_norm = thrust_axis_attitude(fx, fy, fz, trig)
    if p.thrust_on_shaft != 0.0:
        t_mr = shaft_thrust(p.thrust_floor_weight * weight_n, fx, fy, fz, trig)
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
        base = rdf[i] / mass_kg + (p.g_mps2 if i == 2 else 0.0) + dh[i]
        a_min[i], a_max[i] = base + f_lo[i] / mass_kg, base + f_hi[i] / mass_kg

    attitude_loop(p, bnd, chan_idx, ref, xin, z, d, dt_s, first, phi_d, theta_d, trig)
    body_rate_loop(p, z, d, xin, first, dt_s, f1, coef[1], trig)
    # inverse solution 2 with the thrust that will be applied, flapping loop (no e4 cross-term)
    t_mr_app = min(max(t_mr, p.act_lo[0]), p.act_hi[0])
    if not first:
        step = p.act_rate_per_s[0] * dt_s
        t_mr_app = min(max(t_mr_app, z[S_U] - step), z[S_U] + step)
    demand = d[D_UDEM:D_UDEM + 4]
    demand[0] = t_mr
    demand[1] = flapping_loop(p, bnd, chan_idx, z, d, xin, first, dt_s, f1, coef[2], t_mr_app,
                              0.0, demand[2:4])
    saturate_inputs(p, first, dt_s, demand, z, u)

    # the observers' next step starts from this sample under the applied (saturated) command
    update_end(p, xin, bnd, chan_idx, z, u, d)
    for i in range(3):
        d[D_XI1 + i], d[D_XI2 + i] = xi1[i], xi2[i]
    predict_crossings(p, bnd, chan_idx, xin[X_POS:X_POS + 3], xin[X_VEL:X_VEL + 3], a_min,
                      a_max, d)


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
    _gains_type, _member = SafeSodoSatGains, staticmethod(safe_sodo_sat_member)
    _diag, _n_state = DIAG, N_STATE

    def _record_values(self, g: SafeSodoSatGains) -> dict:
        if not isinstance(g, SafeSodoSatGains):
            raise TypeError(f"{self._who} needs SafeSodoSatGains, got {type(g).__name__}")
        values = super()._record_values(g)
        lo, hi, rate = g.actuator_limits()
        values.update(act_lo=lo, act_hi=hi, act_rate_per_s=rate)
        return values

    def _step(self, t_s, x, ref):
        u, d, items = super()._step(t_s, x, ref)
        self._last_d = d  # the raw diagnostics: bound_warning reads two entries every tick
        return u, d, items

    def bound_warning(self) -> tuple[str, float] | None:
        """The soonest predicted crossing of the last update, or None (a batch: None)."""
        d = getattr(self, "_last_d", None)
        if d is None or self._batch != ():
            return None
        c = int(d[D_WARN_CH])
        return (STATE_CHANNELS[c], float(d[D_WARN_IN])) if c >= 0 else None
