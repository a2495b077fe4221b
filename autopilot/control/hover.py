"""Simple cascaded hover/tracking controllers for both helicopter models (OURS, not a paper's).

They exercise the closed loop and the SITL before and besides the papers' controllers: PD/PID
outer loops, model inversion with nominal parameters, no adaptation, no constraints. The nominal
parameters are the flight software's own copy (the autopilot never imports the simulator); their
defaults equal the plants' defaults, which a test checks.

* ``FlappingHoverController`` for the small-scale altitude/attitude model (CJA 2018 Eq. (1)
  structure): altitude PD -> collective; Euler-angle PD -> desired body acceleration -> desired
  flapping via B_pq^-1 -> cyclic via a first-order flapping inverse; yaw via pedal. It converts
  NED to the paper's z-up once, in ``_z_up``.
* ``SixDofHoverController`` for the 6-DOF model (MA 2023 section 2 structure): position PID ->
  desired force -> thrust and attitude (the spec's inverse solution 1) -> Euler P -> body-rate P
  -> moments -> tail thrust and desired flapping (inverse solution 2) -> cyclic.

Both are batch-aware: every state field may carry leading batch axes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .base import ActuatorCmd, Diag, Reference, VehicleState, require_finite
from .nominal import FlappingNominalModel, SixDofNominalModel


def _euler_rates_matrix_inv(phi, theta):
    """W^-1(phi, theta): Euler-angle rates -> body rates, shape (..., 3, 3)."""
    sphi, cphi, sth, cth = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    zero, one = np.zeros_like(phi), np.ones_like(phi)
    return np.stack([np.stack([one, zero, -sth], -1),
                     np.stack([zero, cphi, sphi * cth], -1),
                     np.stack([zero, -sphi, cphi * cth], -1)], -2)


@dataclass(frozen=True)
class FlappingHoverGains(FlappingNominalModel):
    """Gains (OURS) on top of the nominal model (spec cja2018 section 2, RECONSTRUCTED)."""

    kp_z_ps2: float = 4.0
    kd_z_ps: float = 4.0
    kp_att_ps2: tuple[float, float, float] = (100.0, 100.0, 25.0)
    kd_att_ps: tuple[float, float, float] = (20.0, 20.0, 10.0)
    k_flap_ps: float = 40.0


class FlappingHoverController:
    """Cascaded PD controller for the altitude/attitude model with flapping (OURS)."""

    input_names = ("delta_lat_rad", "delta_lon_rad", "delta_col_rad", "delta_ped_rad")

    def __init__(self, gains: FlappingHoverGains | None = None):
        self.gains = g = gains or FlappingHoverGains()
        self._b_pq_inv = np.linalg.inv(np.array([[g.l_a_ps2, g.l_b_ps2], [g.m_a_ps2, g.m_b_ps2]]))
        self._cyc_inv = np.linalg.inv(np.array([[g.a_lat, g.a_lon], [g.b_lat, g.b_lon]]))

    def reset(self, t_s: float, x: VehicleState) -> None:
        require_finite("FlappingHoverController.reset: state", t_s, *vars(x).values())

    @staticmethod
    def _z_up(down):
        """NED down -> the paper's z-up altitude (and back): the controller's one conversion."""
        return -down

    def update(self, t_s: float, x: VehicleState, ref: Reference):
        require_finite("FlappingHoverController.update: state", t_s, *vars(x).values())
        require_finite("FlappingHoverController.update: reference", ref.pos_ned_m,
                       ref.vel_ned_mps, ref.acc_ned_mps2, ref.euler_rad, ref.euler_rate_radps,
                       ref.euler_acc_radps2)
        g = self.gains
        z, v = self._z_up(x.pos_ned_m[..., 2]), self._z_up(x.vel_ned_mps[..., 2])
        z_d, v_d = self._z_up(ref.pos_ned_m[..., 2]), self._z_up(ref.vel_ned_mps[..., 2])
        acc_d = self._z_up(ref.acc_ned_mps2[..., 2])
        phi, theta = x.euler_rad[..., 0], x.euler_rad[..., 1]
        omega = x.omega_frd_radps

        acc_up = acc_d + g.kp_z_ps2 * (z_d - z) + g.kd_z_ps * (v_d - v)
        tilt = np.maximum(np.cos(phi) * np.cos(theta), 0.2)
        d_col = g.mass_kg * (g.g_mps2 + acc_up) / (g.z_col_n_per_rad * tilt)

        w_inv = _euler_rates_matrix_inv(phi, theta)
        w = np.linalg.inv(w_inv)
        euler_rate = np.einsum("...ij,...j->...i", w, omega)
        euler_err = x.euler_rad - ref.euler_rad
        euler_acc_cmd = (ref.euler_acc_radps2 - np.asarray(g.kp_att_ps2) * euler_err
                         - np.asarray(g.kd_att_ps) * (euler_rate - ref.euler_rate_radps))
        omega_dot_d = np.einsum("...ij,...j->...i", w_inv, euler_acc_cmd)

        flap_d = omega_dot_d[..., :2] @ self._b_pq_inv.T
        d_ped = (omega_dot_d[..., 2] - g.n_col_radps2_per_rad * d_col) / g.n_ped_radps2_per_rad
        # first-order flapping inverse: make da/dt = k (a_d - a) in the nominal model
        flap = x.flap_rad
        tau = g.flap_tau_s
        rates_qp = np.stack([omega[..., 1], omega[..., 0]], -1)
        target = tau * (g.k_flap_ps * (flap_d - flap) + rates_qp) + flap
        cyclic = target @ self._cyc_inv.T
        u = np.stack([cyclic[..., 0], cyclic[..., 1], d_col, d_ped], -1)
        diag = Diag({"err_z_up_m": z - z_d, "err_euler_rad": euler_err, "flap_d_rad": flap_d})
        return ActuatorCmd(u, self.input_names), diag


@dataclass(frozen=True)
class SixDofHoverGains(SixDofNominalModel):
    """Gains (OURS, loop bandwidths after spec ma2023 section 9) on top of the nominal model."""

    kp_pos_ps2: tuple[float, float, float] = (1.0, 1.0, 1.2)
    kd_pos_ps: tuple[float, float, float] = (2.0, 2.0, 2.5)
    ki_pos_ps3: tuple[float, float, float] = (0.2, 0.2, 0.3)
    k_att_ps: tuple[float, float, float] = (3.0, 3.0, 3.0)
    k_rate_ps: tuple[float, float, float] = (10.0, 10.0, 8.0)
    k_flap_ps: float = 40.0
    int_limit_m_s: float = 20.0


class SixDofHoverController:
    """Cascaded PID / inverse-solution controller for the 6-DOF model (OURS)."""

    input_names = ("t_mr_n", "t_tr_n", "cyc_a", "cyc_b")

    def __init__(self, gains: SixDofHoverGains | None = None):
        self.gains = gains or SixDofHoverGains()
        self._int = None
        self._t_prev_s = None

    def reset(self, t_s: float, x: VehicleState) -> None:
        require_finite("SixDofHoverController.reset: state", t_s, *vars(x).values())
        self._int = np.zeros_like(x.pos_ned_m)
        self._t_prev_s = t_s

    def update(self, t_s: float, x: VehicleState, ref: Reference):
        require_finite("SixDofHoverController.update: state", t_s, *vars(x).values())
        require_finite("SixDofHoverController.update: reference", ref.pos_ned_m,
                       ref.vel_ned_mps, ref.acc_ned_mps2, ref.euler_rad)
        if self._int is None:
            raise RuntimeError("SixDofHoverController.update called before reset")
        g = self.gains
        dt = min(max(t_s - self._t_prev_s, 0.0), 0.05)
        self._t_prev_s = t_s
        e_pos = x.pos_ned_m - ref.pos_ned_m
        self._int = np.clip(self._int + e_pos * dt, -g.int_limit_m_s, g.int_limit_m_s)
        acc_d = (ref.acc_ned_mps2 - np.asarray(g.kp_pos_ps2) * e_pos
                 - np.asarray(g.kd_pos_ps) * (x.vel_ned_mps - ref.vel_ned_mps)
                 - np.asarray(g.ki_pos_ps3) * self._int)
        f = g.mass_kg * (acc_d - np.array([0.0, 0.0, g.g_mps2]))
        f_norm = np.linalg.norm(f, axis=-1)
        axis = -f / f_norm[..., None]
        phi, theta, psi = (x.euler_rad[..., i] for i in range(3))
        spsi, cpsi = np.sin(ref.euler_rad[..., 2]), np.cos(ref.euler_rad[..., 2])
        phi_d = np.arcsin(np.clip(axis[..., 0] * spsi - axis[..., 1] * cpsi, -1.0, 1.0))
        theta_d = np.arctan2(axis[..., 0] * cpsi + axis[..., 1] * spsi, axis[..., 2])
        euler_d = np.stack(np.broadcast_arrays(phi_d, theta_d, ref.euler_rad[..., 2]), -1)
        # thrust along the actual shaft axis R e3
        shaft = np.stack([np.cos(phi) * np.sin(theta) * np.cos(psi) + np.sin(phi) * np.sin(psi),
                          np.cos(phi) * np.sin(theta) * np.sin(psi) - np.sin(phi) * np.cos(psi),
                          np.cos(phi) * np.cos(theta)], -1)
        t_mr = np.maximum(0.2 * g.mass_kg * g.g_mps2, -np.sum(f * shaft, axis=-1))

        e_att = x.euler_rad - euler_d
        e_att[..., 2] = np.angle(np.exp(1j * e_att[..., 2]))
        omega_d = np.einsum("...ij,...j->...i", _euler_rates_matrix_inv(phi, theta),
                            -np.asarray(g.k_att_ps) * e_att)
        inertia = np.asarray(g.inertia_kgm2)
        omega = x.omega_frd_radps
        m_d = (inertia * (-np.asarray(g.k_rate_ps) * (omega - omega_d))
               + np.cross(omega, inertia * omega))
        torque = g.rotor_torque_nm(t_mr)
        t_tr = (m_d[..., 2] + torque) / g.l_tr_m
        k_f = g.k_beta_nm_per_rad + g.h_mr_m * t_mr
        a_d = m_d[..., 1] / k_f
        b_d = (m_d[..., 0] + g.h_tr_m * t_tr) / k_f
        a, b = x.flap_rad[..., 0], x.flap_rad[..., 1]
        cyc_a = g.tau_a_s / g.a_lon_rad * (omega[..., 1] + a / g.tau_a_s + g.k_flap_ps * (a_d - a))
        cyc_b = g.tau_b_s / g.b_lat_rad * (omega[..., 0] + b / g.tau_b_s + g.k_flap_ps * (b_d - b))
        u = np.stack([t_mr, t_tr, cyc_a, cyc_b], -1)
        diag = Diag({"err_pos_ned_m": e_pos, "euler_d_rad": euler_d,
                     "flap_d_rad": np.stack([a_d, b_d], -1)})
        return ActuatorCmd(u, self.input_names), diag
