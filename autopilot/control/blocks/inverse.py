"""The 6-DOF helicopter's kinematics and the 2023 paper's two inverse solutions, jit-callable.

Source: H. Ma, M. Chen, Q. Wu, "Disturbance Observer-Based Safe Tracking Control for Unmanned
Helicopters With Partial State Constraints and Disturbances", IEEE/CAA J. Autom. Sinica 2023;
spec ``paper-ma2023-spa-sodo.md`` section 1 (NED / FRD, ZYX Euler angles: R(Omega), H(Omega)),
section 8 (inverse solution 1, paper (34)-(35): thrust and attitude from the desired force;
inverse solution 2, paper (54)-(55): tail thrust and flapping from the desired moment). The
paper's equations were stripped from the text we hold: every formula here is RECONSTRUCTED (the
spec's reconstruction), as ``safe_sodo.py`` (the paper's controller) documents it.

One place for these steps of the three 6-DOF compiled members (``safe_sodo_member``,
``safe_sodo_sat_member``, ``ppc6_member``), OURS as an implementation: scalar kernels over
tuples and flat views, no checks, no allocation; numba inlines them into each member.
``trig`` is the tuple ``(sin phi, cos phi, sin theta, cos theta, sin psi, cos psi)``.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from autopilot.control.nominal import rotor_torque_kernel


@register_jitable
def euler_trig(eul):
    """``trig`` of the Euler angles ``eul`` [phi, theta, psi] (rad)."""
    sphi, sth, spsi = np.sin(eul[0]), np.sin(eul[1]), np.sin(eul[2])
    cphi, cth, cpsi = np.cos(eul[0]), np.cos(eul[1]), np.cos(eul[2])
    return sphi, cphi, sth, cth, spsi, cpsi


@register_jitable
def rotate(sphi, cphi, sth, cth, spsi, cpsi, vx, vy, vz):
    """R(Omega) v, body FRD -> NED, ZYX Euler (spec section 1), componentwise."""
    return (cth * cpsi * vx + (sphi * sth * cpsi - cphi * spsi) * vy
            + (cphi * sth * cpsi + sphi * spsi) * vz,
            cth * spsi * vx + (sphi * sth * spsi + cphi * cpsi) * vy
            + (cphi * sth * spsi - sphi * cpsi) * vz,
            -sth * vx + sphi * cth * vy + cphi * cth * vz)


@register_jitable
def euler_rates_to_body(w, trig, out):
    """``out = H(Omega)^-1 w``: the body rates [p, q, r] of the Euler rates ``w``."""
    sphi, cphi, sth, cth = trig[0], trig[1], trig[2], trig[3]
    out[0] = w[0] - sth * w[2]
    out[1] = cphi * w[1] + sphi * cth * w[2]
    out[2] = -sphi * w[1] + cphi * cth * w[2]


@register_jitable
def h_transpose(v, trig):
    """``H(Omega)^T v`` (the Euler-kinematics coupling of a body-rate loop), a 3-tuple."""
    sphi, cphi, sth, cth = trig[0], trig[1], trig[2], trig[3]
    tth = sth / cth
    return (v[0], sphi * tth * v[0] + cphi * v[1] + sphi / cth * v[2],
            cphi * tth * v[0] - sphi * v[1] + cphi / cth * v[2])


@register_jitable
def gyroscopic(j_kgm2, p_r, q_r, r_r):
    """``omega x J omega`` [N m] for the diagonal inertia ``j_kgm2``, a 3-tuple."""
    jw = (j_kgm2[0] * p_r, j_kgm2[1] * q_r, j_kgm2[2] * r_r)
    return (q_r * jw[2] - r_r * jw[1], r_r * jw[0] - p_r * jw[2], p_r * jw[1] - q_r * jw[0])


@register_jitable
def desired_force(mass_kg, lag, sigma_d, trig, force_out):
    """Inverse solution 1's force ``f = m Sigma_d - R(Omega) dF_hat`` [N, NED], with the known
    non-collective force dF_hat built from the lagged ``lag`` = [T_mr, T_tr, a, b]; writes f into
    ``force_out`` and returns ``(fx, fy, fz, R dF_hat)``."""
    sphi, cphi, sth, cth, spsi, cpsi = trig
    t_hat, t_tr_hat, a_hat, b_hat = lag[0], lag[1], lag[2], lag[3]
    dfx, dfy = -t_hat * np.sin(a_hat), t_hat * np.sin(b_hat) - t_tr_hat
    dfz = t_hat * (1.0 - np.cos(a_hat) * np.cos(b_hat))
    rdf = rotate(sphi, cphi, sth, cth, spsi, cpsi, dfx, dfy, dfz)
    fx = mass_kg * sigma_d[0] - rdf[0]
    fy = mass_kg * sigma_d[1] - rdf[1]
    fz = mass_kg * sigma_d[2] - rdf[2]
    force_out[0], force_out[1], force_out[2] = fx, fy, fz
    return fx, fy, fz, rdf


@register_jitable
def thrust_axis_attitude(fx, fy, fz, trig):
    """``(phi_d, theta_d, |f|)``: the attitude that puts the thrust axis on ``-f / |f|`` at the
    measured heading (f = 0, free fall asked: level attitude)."""
    spsi, cpsi = trig[4], trig[5]
    f_norm = np.sqrt(fx * fx + fy * fy + fz * fz)
    f_inv = 1.0 / max(f_norm, 1e-9)
    ux, uy, uz = -fx * f_inv, -fy * f_inv, -fz * f_inv
    phi_d = np.arcsin(min(max(ux * spsi - uy * cpsi, -1.0), 1.0))
    theta_d = np.arctan2(ux * cpsi + uy * spsi, uz)
    return phi_d, theta_d, f_norm


@register_jitable
def shaft_thrust(floor_n, fx, fy, fz, trig):
    """Main-rotor thrust ``max(floor_n, -f . R(Omega) e3)`` [N]: f projected on the actual
    shaft axis."""
    sphi, cphi, sth, cth, spsi, cpsi = trig
    shaft = rotate(sphi, cphi, sth, cth, spsi, cpsi, 0.0, 0.0, 1.0)
    return max(floor_n, -(fx * shaft[0] + fy * shaft[1] + fz * shaft[2]))


@register_jitable
def inverse_solution_2(p, moment_d, t_mr):
    """``(T_tr, k_f, a_d, b_d)`` for the desired moment ``moment_d`` [N m, FRD] at the main-rotor
    thrust ``t_mr``: ``T_tr = (M_dz + Q_mr(T_mr)) / L_tr``, ``k_f = K_beta + H_mr T_mr``,
    ``a_d = M_dy / k_f``, ``b_d = (M_dx + H_tr T_tr) / k_f`` (``p``: the nominal model's
    record)."""
    torque = rotor_torque_kernel(t_mr, p.c_q_m_per_sqrtn, p.d_q_nm)
    t_tr = (moment_d[2] + torque) / p.l_tr_m
    k_f = p.k_beta_nm_per_rad + p.h_mr_m * t_mr
    return t_tr, k_f, moment_d[1] / k_f, (moment_d[0] + p.h_tr_m * t_tr) / k_f
