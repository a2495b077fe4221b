"""Medium-scale unmanned helicopter: 6-DOF rigid body with first-order rotor flapping.

Implements the model of section 2 of H. Ma, M. Chen, Q. Wu, "Disturbance Observer-Based Safe
Tracking Control for Unmanned Helicopters With Partial State Constraints and Disturbances",
IEEE/CAA J. Autom. Sinica 2023, as reconstructed in ``shared/spec/paper-ma2023-spa-sodo.md``.

* FOUND (paper text): the states P, V, Omega, omega, flapping a, b; the inputs main/tail rotor
  thrust and cyclic; the disturbances d1, d2, d3 = [d_a, d_b]; the lumped flapping form
  alpha_dot = F_alpha + G_alpha u_alpha + d3; Table I comes from the paper's ref. [4].
* RECONSTRUCTED: every equation's exact form (Koo-Sastry/Mahony force and moment relations with
  zero hub offsets, Mettler-type flapping), every Table I value (spec section 3, default
  ``medium600``, alternative ``light95``).

Conventions: the paper's frames are already NED inertial / FRD body (spec section 1), so this
model converts nothing; ZYX Euler angles; a > 0 tilts the disc aft (nose-up moment, aft force),
b > 0 tilts it right (roll-right moment, rightward force); the tail rotor thrust points -y_b.

``rates`` is component-first and the one source of the math (numpy batches, numba kernel).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba.extending import register_jitable

from autopilot.control.nominal import six_dof_actuator_limits

from .model import ActuatorLimits, Model, kernel_tuple


class State(IntEnum):
    POS_N_M = 0
    POS_E_M = 1
    POS_D_M = 2
    VEL_N_MPS = 3
    VEL_E_MPS = 4
    VEL_D_MPS = 5
    PHI_RAD = 6
    THETA_RAD = 7
    PSI_RAD = 8
    P_RADPS = 9
    Q_RADPS = 10
    R_RADPS = 11
    FLAP_A_RAD = 12
    FLAP_B_RAD = 13


class Input(IntEnum):
    """Main/tail rotor thrust [N] and longitudinal/lateral cyclic [normalised stick]."""

    T_MR_N = 0
    T_TR_N = 1
    CYC_A = 2
    CYC_B = 3


class Disturbance(IntEnum):
    """d1 (NED, m/s^2), d2 (FRD, rad/s^2), d3 = [d_a, d_b] (rad/s)."""

    D1_N_MPS2 = 0
    D1_E_MPS2 = 1
    D1_D_MPS2 = 2
    D2_P_RADPS2 = 3
    D2_Q_RADPS2 = 4
    D2_R_RADPS2 = 5
    D3_A_RADPS = 6
    D3_B_RADPS = 7


@dataclass(frozen=True)
class SixDofParams:
    """Table I of the paper, all values RECONSTRUCTED (spec section 3). Default: ``medium600``
    (600 kg, inside the authors' 500-1000 kg "medium-scale" class)."""

    g_mps2: float = 9.81
    mass_kg: float = 600.0
    ixx_kgm2: float = 160.0
    iyy_kgm2: float = 560.0
    izz_kgm2: float = 470.0
    h_mr_m: float = 1.0  # main-rotor hub height above the CG
    h_tr_m: float = 0.5  # tail-rotor hub height above the CG
    l_tr_m: float = 4.4  # tail arm behind the CG
    k_beta_nm_per_rad: float = 6000.0  # equivalent hub spring
    c_q_m_per_sqrtn: float = 0.0021  # Q_mr = C_Q T^1.5 + D_Q
    d_q_nm: float = 150.0
    tau_a_s: float = 0.12
    tau_b_s: float = 0.10
    a_lon_rad: float = 0.30  # steady-state a per unit longitudinal cyclic
    b_lat_rad: float = 0.28

    @classmethod
    def medium600(cls) -> "SixDofParams":
        return cls()

    @classmethod
    def light95(cls) -> "SixDofParams":
        """RMAX-class alternative of spec section 3."""
        return cls(mass_kg=95.0, ixx_kgm2=6.5, iyy_kgm2=20.0, izz_kgm2=17.5, h_mr_m=0.55,
                   h_tr_m=0.30, l_tr_m=2.10, k_beta_nm_per_rad=480.0, c_q_m_per_sqrtn=0.003,
                   d_q_nm=20.0)


PRESETS = {"medium600": SixDofParams.medium600, "light95": SixDofParams.light95}


@register_jitable  # callable from the compiled kernel too
def rotor_torque_nm(t_mr_n, p):
    """Main-rotor reaction torque Q_mr = C_Q T^1.5 + D_Q (odd extension T |T|^0.5 below 0)."""
    return p.c_q_m_per_sqrtn * t_mr_n * np.sqrt(np.abs(t_mr_n)) + p.d_q_nm


def rates(t_s, x, u, d, p):
    """Spec section 2, component-first; returns the derivatives in ``State`` order."""
    vn = x[State.VEL_N_MPS]
    ve = x[State.VEL_E_MPS]
    vd = x[State.VEL_D_MPS]
    phi = x[State.PHI_RAD]
    theta = x[State.THETA_RAD]
    psi = x[State.PSI_RAD]
    pr = x[State.P_RADPS]
    qr = x[State.Q_RADPS]
    rr = x[State.R_RADPS]
    a = x[State.FLAP_A_RAD]
    b = x[State.FLAP_B_RAD]
    t_mr = u[Input.T_MR_N]
    t_tr = u[Input.T_TR_N]

    sphi, cphi = np.sin(phi), np.cos(phi)
    sth, cth = np.sin(theta), np.cos(theta)
    spsi, cpsi = np.sin(psi), np.cos(psi)
    sa, ca = np.sin(a), np.cos(a)
    sb, cb = np.sin(b), np.cos(b)

    # body force: thrust tilted by the flapping angles, tail thrust along -y_b
    fx = -t_mr * sa
    fy = t_mr * sb - t_tr
    fz = -t_mr * ca * cb
    # R(Omega) F / m, body -> NED, ZYX Euler
    inv_m = 1.0 / p.mass_kg
    an = inv_m * (cth * cpsi * fx + (sphi * sth * cpsi - cphi * spsi) * fy
                  + (cphi * sth * cpsi + sphi * spsi) * fz)
    ae = inv_m * (cth * spsi * fx + (sphi * sth * spsi + cphi * cpsi) * fy
                  + (cphi * sth * spsi - sphi * cpsi) * fz)
    ad = inv_m * (-sth * fx + sphi * cth * fy + cphi * cth * fz)

    mx = p.k_beta_nm_per_rad * b + p.h_mr_m * t_mr * sb - p.h_tr_m * t_tr
    my = p.k_beta_nm_per_rad * a + p.h_mr_m * t_mr * sa
    mz = p.l_tr_m * t_tr - rotor_torque_nm(t_mr, p)
    ixx, iyy, izz = p.ixx_kgm2, p.iyy_kgm2, p.izz_kgm2
    # omega_dot = J^-1 (M - omega x J omega), J diagonal: Euler's equations
    dp = (mx + (iyy - izz) * qr * rr) / ixx + d[Disturbance.D2_P_RADPS2]
    dq = (my + (izz - ixx) * rr * pr) / iyy + d[Disturbance.D2_Q_RADPS2]
    dr = (mz + (ixx - iyy) * pr * qr) / izz + d[Disturbance.D2_R_RADPS2]

    dphi = pr + sphi * sth / cth * qr + cphi * sth / cth * rr
    dtheta = cphi * qr - sphi * rr
    dpsi = (sphi * qr + cphi * rr) / cth

    da = (-qr - a / p.tau_a_s + p.a_lon_rad / p.tau_a_s * u[Input.CYC_A]
          + d[Disturbance.D3_A_RADPS])
    db = (-pr - b / p.tau_b_s + p.b_lat_rad / p.tau_b_s * u[Input.CYC_B]
          + d[Disturbance.D3_B_RADPS])
    return (vn, ve, vd,
            an + d[Disturbance.D1_N_MPS2], ae + d[Disturbance.D1_E_MPS2],
            p.g_mps2 + ad + d[Disturbance.D1_D_MPS2],
            dphi, dtheta, dpsi, dp, dq, dr, da, db)


def kernel_params(params: SixDofParams, uncertainty=None):
    """The tuple ``rates`` reads. The paper's model has no separate uncertainty terms (its
    unknowns are lumped into d1, d2, d3), so only ``None`` is accepted."""
    if uncertainty is not None:
        raise ValueError("six_dof: the model has no uncertainty terms; use disturbances or "
                         "a parameter mismatch between plant and controller instead")
    return kernel_tuple("SixDofKernel", params)


_TRIM_INPUTS = (Input.T_MR_N, Input.T_TR_N, Input.CYC_A, Input.CYC_B)
_TRIM_STATES = (State.PHI_RAD, State.THETA_RAD, State.FLAP_A_RAD, State.FLAP_B_RAD)
_TRIM_RATES = (State.VEL_N_MPS, State.VEL_E_MPS, State.VEL_D_MPS, State.P_RADPS,
               State.Q_RADPS, State.R_RADPS, State.FLAP_A_RAD, State.FLAP_B_RAD)


def hover_trim(params: SixDofParams, pos_ned_m=(0.0, 0.0, 0.0), yaw_rad: float = 0.0):
    """Hover equilibrium at zero disturbance: solves the 8 force/moment/flapping balances for
    thrusts, cyclic, roll, pitch and flapping (Newton, to machine precision).

    Returns ``(x, u)`` in ``State`` / ``Input`` layout; raises if no trim is found.
    """
    kp = kernel_params(params)
    x0 = np.zeros(len(State))
    x0[[State.POS_N_M, State.POS_E_M, State.POS_D_M]] = pos_ned_m
    x0[State.PSI_RAD] = yaw_rad
    weight_n = params.mass_kg * params.g_mps2
    t_tr0 = rotor_torque_nm(weight_n, params) / params.l_tr_m

    def unpack(z):
        x = x0.copy()
        x[list(_TRIM_STATES)] = z[4:]
        u = np.zeros(len(Input))
        u[list(_TRIM_INPUTS)] = z[:4] * np.array([weight_n, weight_n, 1.0, 1.0])
        return x, u

    def residual(z):
        x, u = unpack(z)
        xd = np.array(rates(0.0, x, u, np.zeros(len(Disturbance)), kp))
        return xd[list(_TRIM_RATES)]

    guess = np.array([1.0, t_tr0 / weight_n, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    z, worst = _newton(residual, guess)
    if not worst <= 1e-9:
        raise RuntimeError(f"six_dof: hover trim not found (largest residual {worst:.3g})")
    return unpack(z)


def _newton(residual, z: np.ndarray, max_iter: int = 50) -> tuple[np.ndarray, float]:
    """Newton's method with a central-difference Jacobian, to machine precision: the best
    ``z`` seen and its largest residual. (OURS; scipy.optimize did this before, but importing
    it cost every plant process 34 MB; both agree to 2e-16 relative on the trim.)"""
    r = residual(z)
    best_z, best = z, float(np.max(np.abs(r)))
    for _ in range(max_iter):
        h = 1e-7 * np.maximum(1.0, np.abs(z))
        jac = np.empty((len(r), len(z)))
        for j in range(len(z)):
            dz = np.zeros_like(z)
            dz[j] = h[j]
            jac[:, j] = (residual(z + dz) - residual(z - dz)) / (2.0 * h[j])
        try:
            z = z - np.linalg.solve(jac, r)
        except np.linalg.LinAlgError:
            break
        r = residual(z)
        err = float(np.max(np.abs(r)))
        if err < best:
            best_z, best = z, err
        elif best < 1e-12:
            break  # at machine precision: no further progress
    return best_z, best


def default_limits(params: SixDofParams) -> ActuatorLimits:
    """Actuator limits for the plant's true mass, as the flight software declares them
    (``autopilot.control.nominal.six_dof_actuator_limits``, OURS: the paper states none)."""
    lo, hi, rate = six_dof_actuator_limits(params.mass_kg, params.g_mps2)
    return ActuatorLimits(lo=np.array(lo), hi=np.array(hi), rate_per_s=np.array(rate))


def to_vehicle_ned(x: np.ndarray) -> dict[str, np.ndarray]:
    """NED/FRD view of a state ``(..., n)`` (the model's own frames)."""
    return dict(
        pos_ned_m=x[..., State.POS_N_M:State.POS_D_M + 1],
        vel_ned_mps=x[..., State.VEL_N_MPS:State.VEL_D_MPS + 1],
        euler_rad=x[..., State.PHI_RAD:State.PSI_RAD + 1],
        omega_frd_radps=x[..., State.P_RADPS:State.R_RADPS + 1],
        flap_rad=x[..., State.FLAP_A_RAD:State.FLAP_B_RAD + 1],
    )


MODEL = Model(
    name="six_dof",
    state=State,
    inputs=Input,
    disturbances=Disturbance,
    params_type=SixDofParams,
    uncertainties={},
    rates=rates,
    kernel_params=kernel_params,
    hover_trim=hover_trim,
    default_limits=default_limits,
    to_vehicle_ned=to_vehicle_ned,
)
