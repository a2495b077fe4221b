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
  scenario they differ while the main-rotor thrust slews up in the first ~0.3 s and during the
  brief cyclic spikes at SPA slope kinks, where the plant's +-2.5 clip and per-substep slew act).

Variants (spec section 11) are options of the same class, chosen by ``SafeSodoGains``:
``protection="none"`` (no SPA: x_s = x_d for P, Omega, alpha), ``use_sodo=False`` (observers run,
their estimates are not used), ``protection="rbp"`` (reactionary boundary protection, a fixed
buffer, RECONSTRUCTED stand-in for the paper's refs [29], [30]) and zero look-ahead (``nopred``).
See ``SafeSodoGains.no_spa`` etc. and ``VARIANTS``.

Discretisation (implementation choice): dt comes from successive ``t_s`` (clipped to
[1e-4, 0.05] s; the first update after a reset integrates nothing); the controller runs at its
caller's rate with the commands held in between; the DSC filters and the force lag use the
blocks' exact exponential step (derivative = the step's mean slope), the SODOs the blocks'
explicit Euler step, each advanced from the previous sample to the current one before the
current laws are evaluated. At the 250 Hz of the cave scenario this reproduces the spec's
reference simulation (controller inside RK4) to about 3 digits on every position figure; the
cyclic spikes at SPA slope kinks, and the SODO-2/3 errors during them, are rate dependent.

Frames: the paper's are already NED / FRD with ZYX Euler angles (spec section 1); nothing is
converted. Batch-aware: state and reference arrays may carry leading batch axes; the bounds may
be shared (shape ``(n_bounds,)``) or batched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import ActuatorCmd, Bounds, Diag, Reference, VehicleState, require_finite
from .nominal import SixDofNominalModel
from .blocks.filters import filter_step
from .blocks.observer import sodo_estimates, sodo_rates
from .blocks.safety import (
    CASE_LOWER,
    CASE_NORMAL,
    CASE_UPPER,
    reactionary_boundary_protection,
    safety_protection_from_increments,
)

POS_CHANNELS = ("pos_n_m", "pos_e_m", "pos_d_m")
EULER_CHANNELS = ("phi_rad", "theta_rad", "psi_rad")
FLAP_CHANNELS = ("flap_a_rad", "flap_b_rad")
STATE_CHANNELS = POS_CHANNELS + EULER_CHANNELS + FLAP_CHANNELS
"""The constrainable channels, in the order of ``_measured`` below."""

PROTECTIONS = ("spa", "none", "rbp")
_UNBOUNDED_HALF_WIDTH = 1e6  # box given to the SPA for a channel without a bound (case 3 always)
_DT_MIN_S, _DT_MAX_S = 1e-4, 0.05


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
    k_lambda1_ps: float = 5.0
    k_lambda2_ps: float = 15.0
    k_lambda3_ps: float = 20.0
    k_lambda4_ps: float = 60.0
    k_lambda5_ps: float = 120.0
    # backstepping gains
    k1_ps: tuple[float, float, float] = (1.0, 1.0, 1.2)
    k2_ps: tuple[float, float, float] = (2.0, 2.0, 2.5)
    k3_ps: tuple[float, float, float] = (3.0, 3.0, 3.0)
    k4_ps: tuple[float, float, float] = (10.0, 10.0, 8.0)
    k5_ps: tuple[float, float] = (40.0, 40.0)
    # SODO gains (kappa_i1 [1/s], kappa_i2 [1/s^2]): double poles at -6, -10, -20
    kappa11_ps: float = 12.0
    kappa12_ps2: float = 36.0
    kappa21_ps: float = 20.0
    kappa22_ps2: float = 100.0
    kappa31_ps: float = 40.0
    kappa32_ps2: float = 400.0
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


def _stack(*components):
    """Stack equally shaped components on a new last axis (fast path for one helicopter)."""
    try:
        arr = np.array(components, dtype=float)
    except ValueError:  # components of different shapes: broadcast them first
        return np.stack(np.broadcast_arrays(*components), -1)
    return arr if arr.ndim == 1 else np.moveaxis(arr, 0, -1)


def _rotate(sphi, cphi, sth, cth, spsi, cpsi, vx, vy, vz):
    """R(Omega) v, body FRD -> NED, ZYX Euler (spec section 1), componentwise."""
    return (cth * cpsi * vx + (sphi * sth * cpsi - cphi * spsi) * vy
            + (cphi * sth * cpsi + sphi * spsi) * vz,
            cth * spsi * vx + (sphi * sth * spsi + cphi * cpsi) * vy
            + (cphi * sth * spsi - sphi * cpsi) * vz,
            -sth * vx + sphi * cth * vy + cphi * cth * vz)


class _Layout:
    """Where each controller channel group finds its bounds in a ``Bounds.names`` tuple."""

    def __init__(self, names: tuple[str, ...]):
        self.names = names
        self.groups = {}
        for group, channels in (("pos", POS_CHANNELS), ("euler", EULER_CHANNELS),
                                ("flap", FLAP_CHANNELS)):
            present = np.array([c in names for c in channels])
            idx = np.array([names.index(c) if c in names else 0 for c in channels])
            self.groups[group] = (idx, None if present.all() else present, bool(present.any()))
        self.margin_channels = tuple(c for c in STATE_CHANNELS if c in names)
        self.margin_state_idx = np.array([STATE_CHANNELS.index(c) for c in self.margin_channels],
                                         dtype=int)
        self.margin_bound_idx = np.array([names.index(c) for c in self.margin_channels],
                                         dtype=int)
        self.margin_keys = tuple(f"margin_{c}" for c in self.margin_channels)


class SafeSodoController:
    """The paper's SODO-based safe tracking controller (and, by its gains, the Fig. 14 variants).

    Parameters
    ----------
    gains : SafeSodoGains, optional
        Nominal model, gains and variant switches; default: the proposed scheme.

    Notes
    -----
    ``update`` returns the command ``(T_mr [N], T_tr [N], T_a, T_b)`` in ``input_names`` order,
    shape ``(..., 4)``, and a ``Diag`` with the safe references, SPA cases and safety distances
    per channel group, the filter outputs, the errors e1..e5, the disturbance estimates and
    their derivative estimates, the desired force / thrust / moment and, per constrained
    channel, the distance of the measured state to its nearer bound (``margin_<channel>``).
    """

    input_names = ("t_mr_n", "t_tr_n", "cyc_a", "cyc_b")

    def __init__(self, gains: SafeSodoGains | None = None):
        self.gains = g = gains or SafeSodoGains()
        f = lambda v: np.asarray(v, dtype=float)  # noqa: E731
        self._j = f(g.inertia_kgm2)
        self._ixx, self._iyy, self._izz = (float(v) for v in g.inertia_kgm2)
        self._k = [f(g.k1_ps), f(g.k2_ps), f(g.k3_ps), f(g.k4_ps), f(g.k5_ps)]
        self._k_lam = [float(g.k_lambda1_ps), float(g.k_lambda2_ps), float(g.k_lambda3_ps),
                       float(g.k_lambda4_ps), float(g.k_lambda5_ps)]
        self._kappa = [(float(g.kappa11_ps), float(g.kappa12_ps2)),
                       (float(g.kappa21_ps), float(g.kappa22_ps2)),
                       (float(g.kappa31_ps), float(g.kappa32_ps2))]
        self._g_alpha = f([g.a_lon_rad / g.tau_a_s, g.b_lat_rad / g.tau_b_s])
        self._weight_n = g.mass_kg * g.g_mps2
        self._lookahead = {"pos": g.lookahead_pos_s, "euler": g.lookahead_att_s,
                           "flap": g.lookahead_flap_s}
        self._buffer = {"pos": g.rbp_buffer_pos_m, "euler": g.rbp_buffer_att_rad,
                        "flap": g.rbp_buffer_flap_rad}
        self._layout: _Layout | None = None
        self._t_prev_s: float | None = None
        self._zeta = None

    # ------------------------------------------------------------------ lifecycle
    def reset(self, t_s: float, x: VehicleState) -> None:
        """Start a run at ``t_s`` from the measured state ``x``: zero disturbance estimates,
        force lag at the nominal hover thrusts and the measured flapping; the filters start at
        their inputs on the first update."""
        require_finite("SafeSodoController.reset: state", t_s, *vars(x).values())
        g = self.gains
        xs = (np.asarray(x.vel_ned_mps, dtype=float), np.asarray(x.omega_frd_radps, dtype=float),
              np.asarray(x.flap_rad, dtype=float))
        self._zeta = [(-k1 * xi, -k2 * xi) for (k1, k2), xi in zip(self._kappa, xs)]
        batch = np.shape(x.flap_rad)[:-1]
        t_tr0 = self.gains.rotor_torque_nm(self._weight_n) / g.l_tr_m
        self._lag = np.concatenate([np.broadcast_to([self._weight_n, t_tr0], batch + (2,)),
                                    xs[2]], axis=-1)
        self._lam = [None] * 5
        self._prev = None
        self._t_prev_s = float(t_s)
        self._first = True

    # ------------------------------------------------------------------ pieces
    def _filter(self, i: int, x_in, dt_s):
        """DSC filter i (0..4 = (22), (27), (42), (47), (61)): start at the input, then the
        blocks' exact exponential step; returns (lambda, lambda_dot)."""
        if dt_s is None:
            self._lam[i] = lam = np.array(x_in, dtype=float)
            return lam, np.zeros_like(lam)
        lam, lam_dot = filter_step(self._lam[i], x_in, self._k_lam[i], dt_s)
        self._lam[i] = lam
        return lam, lam_dot

    def _protect(self, group: str, x_d, rate_d, bounds: Bounds | None):
        """Safe signal of one channel group; returns (x_s, case, sigma)."""
        if bounds is None or not self._layout.groups[group][2]:
            shape = np.shape(x_d)
            return x_d, np.full(shape, CASE_NORMAL, np.int8), np.full(shape, np.inf)
        idx, present, _ = self._layout.groups[group]
        lo, hi = bounds.lo[..., idx], bounds.hi[..., idx]
        lo_rate, hi_rate = bounds.lo_rate[..., idx], bounds.hi_rate[..., idx]
        if present is not None:  # unconstrained channels: a box so wide that x_s = x_d
            lo = np.where(present, lo, x_d - _UNBOUNDED_HALF_WIDTH)
            hi = np.where(present, hi, x_d + _UNBOUNDED_HALF_WIDTH)
            lo_rate, hi_rate = np.where(present, lo_rate, 0.0), np.where(present, hi_rate, 0.0)
        g = self.gains
        mode = g.protection
        if mode == "spa":
            la = self._lookahead[group]
            sp = safety_protection_from_increments(x_d, lo, hi, g.spa_beta, incr_d=rate_d * la,
                                                   incr_l=lo_rate * la, incr_u=hi_rate * la)
            return sp.x_s, sp.case, sp.sigma
        sigma = (hi - lo) / g.spa_beta
        if mode == "none":
            return x_d, np.full(np.shape(sigma), CASE_NORMAL, np.int8), sigma
        delta = self._buffer[group]
        if present is not None:
            delta = np.where(present, delta, 0.0)
        x_s = reactionary_boundary_protection(x_d, lo, hi, delta)
        case = np.where(x_d > hi - delta, CASE_UPPER,
                        np.where(x_d < lo + delta, CASE_LOWER, CASE_NORMAL)).astype(np.int8)
        return x_s, case, sigma

    def _advance(self, dt_s: float, flap) -> None:
        """Advance the SODOs and the force lag from the previous sample to this one."""
        p = self._prev
        if p is None:
            return
        for i in range(3):
            z1, z2 = self._zeta[i]
            k1, k2 = self._kappa[i]
            r1, r2 = sodo_rates(z1, z2, p["x"][i], p["f_nom"][i], p["e"][i], k1, k2)
            self._zeta[i] = (z1 + dt_s * r1, z2 + dt_s * r2)
        lag_in = np.concatenate([p["thrust"], np.asarray(flap, dtype=float)], axis=-1)
        self._lag, _ = filter_step(self._lag, lag_in, 1.0 / self.gains.force_lag_s, dt_s)

    # ------------------------------------------------------------------ the update
    def update(self, t_s: float, x: VehicleState, ref: Reference) -> tuple[ActuatorCmd, Diag]:
        require_finite("SafeSodoController.update: state", t_s, *vars(x).values())
        bounds = ref.bounds
        require_finite("SafeSodoController.update: reference", ref.pos_ned_m, ref.vel_ned_mps,
                       ref.acc_ned_mps2, ref.euler_rad, ref.euler_rate_radps,
                       ref.euler_acc_radps2,
                       *(() if bounds is None else (bounds.lo, bounds.hi, bounds.lo_rate,
                                                    bounds.hi_rate)))
        if self._zeta is None:
            raise RuntimeError("SafeSodoController.update called before reset")
        g = self.gains
        if self._first:
            dt = None
            self._first = False
        else:
            dt = min(max(t_s - self._t_prev_s, _DT_MIN_S), _DT_MAX_S)
        self._t_prev_s = float(t_s)
        if bounds is not None and (self._layout is None or bounds.names != self._layout.names):
            self._layout = _Layout(tuple(bounds.names))

        pos = np.asarray(x.pos_ned_m, dtype=float)
        vel = np.asarray(x.vel_ned_mps, dtype=float)
        eul = np.asarray(x.euler_rad, dtype=float)
        omega = np.asarray(x.omega_frd_radps, dtype=float)
        alpha = np.asarray(x.flap_rad, dtype=float)
        if dt is not None:
            self._advance(dt, alpha)
        (dh1, dh1_dot), (dh2, dh2_dot), (dh3, dh3_dot) = (
            sodo_estimates(z1, z2, xi, k1, k2)
            for (z1, z2), (k1, k2), xi in zip(self._zeta, self._kappa, (vel, omega, alpha)))
        k1, k2, k3, k4, k5 = self._k

        s_eul, c_eul = np.sin(eul), np.cos(eul)
        sphi, sth, spsi = s_eul[..., 0], s_eul[..., 1], s_eul[..., 2]
        cphi, cth, cpsi = c_eul[..., 0], c_eul[..., 1], c_eul[..., 2]
        p_r, q_r, r_r = omega[..., 0], omega[..., 1], omega[..., 2]
        a, b = alpha[..., 0], alpha[..., 1]

        # position loop: SPA on P_d (22), e1, V_d
        pos_s, case_p, sig_p = self._protect("pos", ref.pos_ned_m, ref.vel_ned_mps, bounds)
        lam_p, lam_p_dot = self._filter(0, pos_s, dt)
        e1 = pos - lam_p
        vel_d = lam_p_dot - k1 * e1
        # velocity loop (27), the original controller Sigma_d
        lam_v, lam_v_dot = self._filter(1, vel_d, dt)
        e2 = vel - lam_v
        sigma_d = lam_v_dot - k2 * e2 - e1
        if g.use_sodo:
            sigma_d = sigma_d - dh1
        sigma_d[..., 2] -= g.g_mps2

        # inverse solution 1: known non-collective force through the lag, thrust axis, thrust
        t_hat, t_tr_hat, a_hat, b_hat = (self._lag[..., i] for i in range(4))
        dfx, dfy = -t_hat * np.sin(a_hat), t_hat * np.sin(b_hat) - t_tr_hat
        dfz = t_hat * (1.0 - np.cos(a_hat) * np.cos(b_hat))
        rdf = _rotate(sphi, cphi, sth, cth, spsi, cpsi, dfx, dfy, dfz)
        fx = g.mass_kg * sigma_d[..., 0] - rdf[0]
        fy = g.mass_kg * sigma_d[..., 1] - rdf[1]
        fz = g.mass_kg * sigma_d[..., 2] - rdf[2]
        f_norm = np.sqrt(fx * fx + fy * fy + fz * fz)
        f_inv = 1.0 / np.maximum(f_norm, 1e-9)  # f = 0 (free fall asked): level attitude
        ux, uy, uz = -fx * f_inv, -fy * f_inv, -fz * f_inv
        phi_d = np.arcsin(np.clip(ux * spsi - uy * cpsi, -1.0, 1.0))
        theta_d = np.arctan2(ux * cpsi + uy * spsi, uz)
        if g.thrust_on_shaft:
            shaft = _rotate(sphi, cphi, sth, cth, spsi, cpsi, 0.0, 0.0, 1.0)
            t_mr = np.maximum(g.thrust_floor_weight * self._weight_n,
                              -(fx * shaft[0] + fy * shaft[1] + fz * shaft[2]))
        else:
            t_mr = f_norm

        # attitude loop (42): SPA on [phi_d, theta_d] (virtual, dx_d = 0) and psi_d (original)
        eul_d = _stack(phi_d, theta_d, ref.euler_rad[..., 2])
        rate_att = np.zeros(np.shape(eul_d))
        rate_att[..., 2] = ref.euler_rate_radps[..., 2]
        eul_s, case_e, sig_e = self._protect("euler", eul_d, rate_att, bounds)
        lam_e, lam_e_dot = self._filter(2, eul_s, dt)
        e3 = eul - lam_e
        e3[..., 2] = (e3[..., 2] + np.pi) % (2.0 * np.pi) - np.pi
        w = lam_e_dot - k3 * e3  # desired Euler rates; omega_d = H^-1 w
        omega_d = _stack(w[..., 0] - sth * w[..., 2],
                            cphi * w[..., 1] + sphi * cth * w[..., 2],
                            -sphi * w[..., 1] + cphi * cth * w[..., 2])

        # body-rate loop (47): M_d
        lam_w, lam_w_dot = self._filter(3, omega_d, dt)
        e4 = omega - lam_w
        tth = sth / cth
        e3x, e3y, e3z = e3[..., 0], e3[..., 1], e3[..., 2]
        ht_e3 = _stack(e3x, sphi * tth * e3x + cphi * e3y + sphi / cth * e3z,
                          cphi * tth * e3x - sphi * e3y + cphi / cth * e3z)
        jw = self._j * omega
        gyro = _stack(q_r * jw[..., 2] - r_r * jw[..., 1], r_r * jw[..., 0] - p_r * jw[..., 2],
                         p_r * jw[..., 1] - q_r * jw[..., 0])  # omega x J omega
        acc_w = lam_w_dot - k4 * e4 - ht_e3
        if g.use_sodo:
            acc_w = acc_w - dh2
        moment_d = self._j * acc_w + gyro

        # inverse solution 2: tail thrust and desired flapping
        torque = self.gains.rotor_torque_nm(t_mr)
        t_tr = (moment_d[..., 2] + torque) / g.l_tr_m
        k_f = g.k_beta_nm_per_rad + g.h_mr_m * t_mr
        flap_d = _stack(moment_d[..., 1] / k_f, (moment_d[..., 0] + g.h_tr_m * t_tr) / k_f)

        # flapping loop (61): SPA on [a_d, b_d] (virtual, dx_d = 0), u_alpha
        flap_s, case_f, sig_f = self._protect("flap", flap_d, 0.0, bounds)
        lam_a, lam_a_dot = self._filter(4, flap_s, dt)
        e5 = alpha - lam_a
        f_alpha = _stack(-q_r - a / g.tau_a_s, -p_r - b / g.tau_b_s)
        v_alpha = lam_a_dot - k5 * e5 - f_alpha
        if g.use_sodo:
            v_alpha = v_alpha - dh3
        if g.gamma_c:
            v_alpha = v_alpha - g.gamma_c * _stack(k_f * e4[..., 1] / self._iyy,
                                                   k_f * e4[..., 0] / self._ixx)
        u_alpha = v_alpha / self._g_alpha

        u = _stack(t_mr, t_tr, u_alpha[..., 0], u_alpha[..., 1])

        # the observers' nominal dynamics under this command, for the step to the next sample
        sa, ca, sb, cb = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
        f_b = _rotate(sphi, cphi, sth, cth, spsi, cpsi, -t_mr * sa, t_mr * sb - t_tr,
                      -t_mr * ca * cb)
        inv_m = 1.0 / g.mass_kg
        f_nom1 = _stack(f_b[0] * inv_m, f_b[1] * inv_m, f_b[2] * inv_m + g.g_mps2)
        moment = _stack(g.k_beta_nm_per_rad * b + g.h_mr_m * t_mr * sb - g.h_tr_m * t_tr,
                           g.k_beta_nm_per_rad * a + g.h_mr_m * t_mr * sa,
                           g.l_tr_m * t_tr - torque)
        f_nom2 = (moment - gyro) / self._j
        f_nom3 = f_alpha + self._g_alpha * u_alpha
        self._prev = {"x": (vel, omega, alpha), "f_nom": (f_nom1, f_nom2, f_nom3),
                      "e": (e2, e4, e5), "thrust": u[..., :2]}

        values = {
            "pos_s_ned_m": pos_s, "euler_d_rad": eul_d, "euler_s_rad": eul_s,
            "flap_d_rad": flap_d, "flap_s_rad": flap_s,
            "spa_case_pos": case_p, "spa_case_euler": case_e, "spa_case_flap": case_f,
            "spa_sigma_pos_m": sig_p, "spa_sigma_euler_rad": sig_e, "spa_sigma_flap_rad": sig_f,
            "lambda_pos_ned_m": lam_p, "lambda_vel_ned_mps": lam_v, "lambda_euler_rad": lam_e,
            "lambda_omega_frd_radps": lam_w, "lambda_flap_rad": lam_a,
            "vel_d_ned_mps": vel_d, "omega_d_frd_radps": omega_d,
            "e1_pos_ned_m": e1, "e2_vel_ned_mps": e2, "e3_euler_rad": e3,
            "e4_omega_frd_radps": e4, "e5_flap_rad": e5,
            "dhat1_ned_mps2": dh1, "dhat2_frd_radps2": dh2, "dhat3_radps": dh3,
            "dhat1_dot_ned_mps3": dh1_dot, "dhat2_dot_frd_radps3": dh2_dot,
            "dhat3_dot_radps2": dh3_dot,
            "sigma_d_ned_mps2": sigma_d, "force_d_ned_n": _stack(fx, fy, fz),
            "t_mr_d_n": u[..., 0], "t_tr_d_n": t_tr, "moment_d_frd_nm": moment_d,
        }
        if bounds is not None:
            lay = self._layout
            meas = np.concatenate([pos, eul, alpha], -1)[..., lay.margin_state_idx]
            margin = np.minimum(meas - bounds.lo[..., lay.margin_bound_idx],
                                bounds.hi[..., lay.margin_bound_idx] - meas)
            for j, key in enumerate(lay.margin_keys):
                values[key] = margin[..., j]
        return ActuatorCmd(u, self.input_names), Diag(values)
