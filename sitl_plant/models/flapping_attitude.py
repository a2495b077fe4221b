"""Small-scale helicopter altitude/attitude model with rotor flapping dynamics.

Implements Eq. (1a)-(1h) of R. Li, M. Chen, Q. Wu, "Robust control for an unmanned helicopter
with constrained flapping dynamics", Chinese Journal of Aeronautics 31(11), 2018, as
reconstructed in ``shared/spec/paper-cja2018-flapping-ppc.md`` (section 1). The paper's copy lost
every equation and Table 1, so:

* FOUND (paper text): the state list z, v, phi, theta, psi, p, q, r, a, b; the inputs delta_lat,
  delta_lon, delta_col, delta_ped; the parameter names; uncertainty and disturbance terms only
  in the v, p, q, r, a, b equations; Assumption 4 (|phi|, |theta| < pi/2, full Euler kinematics).
* RECONSTRUCTED: the equations' exact form (Zcol/m force gain, Mettler-type flapping divided by
  T), every parameter value (spec section 2), the uncertainty functions (spec section 3).

Conventions. The paper's inertial z axis points up (altitude). Outside this module everything is
NED: the state holds ``pos_d_m`` = -z and ``vel_d_mps`` = -v, converted in ``flip_vertical``, the
one place that knows the paper's convention. Angles, rates and flapping are as in MAVLink (roll
right, pitch nose-up, yaw right positive; FRD body rates). The disturbance channel ``dv_up_mps2``
keeps the paper's upward sign because it is the paper's term, named so.

Every function is batch-aware on the state's last axis ``(..., n)``; the component-first
``rates`` is the one source of the math: numpy evaluates it on batches, numba compiles it for
the plant's stepping kernel.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import IntEnum

import numpy as np
from numba.extending import register_jitable

from .model import ActuatorLimits, Model, kernel_tuple


class State(IntEnum):
    """State layout, NED (see module docstring)."""

    POS_D_M = 0
    VEL_D_MPS = 1
    PHI_RAD = 2
    THETA_RAD = 3
    PSI_RAD = 4
    P_RADPS = 5
    Q_RADPS = 6
    R_RADPS = 7
    FLAP_A_RAD = 8
    FLAP_B_RAD = 9


class Input(IntEnum):
    """Input layout: cyclic, collective and pedal angles [rad] (unit RECONSTRUCTED)."""

    DELTA_LAT_RAD = 0
    DELTA_LON_RAD = 1
    DELTA_COL_RAD = 2
    DELTA_PED_RAD = 3


class Disturbance(IntEnum):
    """External disturbances d_v, d_p, d_q, d_r, d_a, d_b of Eq. (1), paper signs."""

    DV_UP_MPS2 = 0
    DP_RADPS2 = 1
    DQ_RADPS2 = 2
    DR_RADPS2 = 3
    DA_RADPS = 4
    DB_RADPS = 5


@dataclass(frozen=True)
class FlappingAttitudeParams:
    """Nominal parameters of Eq. (1); paper Table 1 was not recoverable, so every value is
    RECONSTRUCTED (spec section 2: a coherent ~8 kg small helicopter, |L_b| >> |L_a| and
    |M_a| >> |M_b| as the physics of a = longitudinal, b = lateral flapping requires)."""

    g_mps2: float = 9.81
    mass_kg: float = 8.2
    flap_tau_s: float = 0.05  # T, flapping time coefficient
    z_col_n_per_rad: float = 800.0
    n_col_radps2_per_rad: float = -15.0  # main-rotor torque reaction on yaw
    n_ped_radps2_per_rad: float = 100.0
    l_a_ps2: float = 8.0  # roll acceleration per longitudinal flap (cross term)
    l_b_ps2: float = 166.0  # roll acceleration per lateral flap
    m_a_ps2: float = 82.6  # pitch acceleration per longitudinal flap
    m_b_ps2: float = -4.0  # pitch acceleration per lateral flap (cross term)
    a_lat: float = 0.05  # rad of a per rad of lateral cyclic (cross)
    a_lon: float = 0.80
    b_lat: float = 0.85
    b_lon: float = 0.05


@dataclass(frozen=True)
class FlappingUncertainty:
    """Unmodelled dynamics of the true plant, the Delta terms of Eq. (1) (RECONSTRUCTED, spec
    section 3): what the nominal "no cross-coupling" model leaves out. All vanish at hover.

    Delta_v = dv_lin v + dv_quad v|v|; Delta_p = dp_qr q r; Delta_q = dq_pr p r;
    Delta_r = dr_pq p q + dr_r r; Delta_a = da_b b / T; Delta_b = db_a a / T.
    """

    dv_lin_ps: float = 0.0
    dv_quad_pm: float = 0.0
    dp_qr: float = 0.0
    dq_pr: float = 0.0
    dr_pq: float = 0.0
    dr_r_ps: float = 0.0
    da_b: float = 0.0
    db_a: float = 0.0

    @classmethod
    def cja2018(cls, scale: float = 1.0) -> "FlappingUncertainty":
        """The spec's uncertainty set, optionally scaled."""
        return cls(dv_lin_ps=-0.3 * scale, dv_quad_pm=-0.05 * scale, dp_qr=0.33 * scale,
                   dq_pr=0.29 * scale, dr_pq=-0.57 * scale, dr_r_ps=-0.6 * scale,
                   da_b=-0.10 * scale, db_a=0.20 * scale)


UNCERTAINTIES = {"none": lambda scale=1.0: FlappingUncertainty(), "cja2018": FlappingUncertainty.cja2018}


@register_jitable  # callable from the compiled kernel too
def flip_vertical(value):
    """The paper's z-up altitude channel <-> NED down channel: down = -z (its own inverse).

    The only place that knows the paper's vertical convention; used on position, velocity and
    their derivatives.
    """
    return -value


def rates(t_s, x, u, d, p):
    """Eq. (1a)-(1h), component-first: ``x[State.*]`` etc. are scalars or arrays.

    Returns the tuple of state derivatives in ``State`` order. ``p`` is the kernel tuple of
    ``FlappingAttitudeParams`` and ``FlappingUncertainty`` fields.
    """
    z = flip_vertical(x[State.POS_D_M])
    v = flip_vertical(x[State.VEL_D_MPS])
    phi = x[State.PHI_RAD]
    theta = x[State.THETA_RAD]
    pr = x[State.P_RADPS]
    qr = x[State.Q_RADPS]
    rr = x[State.R_RADPS]
    a = x[State.FLAP_A_RAD]
    b = x[State.FLAP_B_RAD]
    d_lat = u[Input.DELTA_LAT_RAD]
    d_lon = u[Input.DELTA_LON_RAD]
    d_col = u[Input.DELTA_COL_RAD]
    d_ped = u[Input.DELTA_PED_RAD]

    sphi = np.sin(phi)
    cphi = np.cos(phi)
    ctheta = np.cos(theta)
    ttheta = np.tan(theta)
    tau = p.flap_tau_s

    unc_v = p.dv_lin_ps * v + p.dv_quad_pm * v * np.abs(v)
    unc_p = p.dp_qr * qr * rr
    unc_q = p.dq_pr * pr * rr
    unc_r = p.dr_pq * pr * qr + p.dr_r_ps * rr
    unc_a = p.da_b * b / tau
    unc_b = p.db_a * a / tau

    dz = v
    dv = (-p.g_mps2 + p.z_col_n_per_rad / p.mass_kg * cphi * ctheta * d_col
          + unc_v + d[Disturbance.DV_UP_MPS2])
    dphi = pr + sphi * ttheta * qr + cphi * ttheta * rr
    dtheta = cphi * qr - sphi * rr
    dpsi = (sphi * qr + cphi * rr) / ctheta
    dp = p.l_a_ps2 * a + p.l_b_ps2 * b + unc_p + d[Disturbance.DP_RADPS2]
    dq = p.m_a_ps2 * a + p.m_b_ps2 * b + unc_q + d[Disturbance.DQ_RADPS2]
    dr = (p.n_col_radps2_per_rad * d_col + p.n_ped_radps2_per_rad * d_ped + unc_r
          + d[Disturbance.DR_RADPS2])
    da = -qr - a / tau + (p.a_lat * d_lat + p.a_lon * d_lon) / tau + unc_a + d[Disturbance.DA_RADPS]
    db = -pr - b / tau + (p.b_lat * d_lat + p.b_lon * d_lon) / tau + unc_b + d[Disturbance.DB_RADPS]
    return (flip_vertical(dz), flip_vertical(dv), dphi, dtheta, dpsi, dp, dq, dr, da, db)


def kernel_params(params: FlappingAttitudeParams,
                  uncertainty: FlappingUncertainty | None = None):
    """The tuple ``rates`` reads: nominal parameters plus the true plant's uncertainty terms."""
    return kernel_tuple("FlappingAttitudeKernel", params, uncertainty or FlappingUncertainty())


def hover_trim(params: FlappingAttitudeParams, down_m: float = 0.0, yaw_rad: float = 0.0):
    """Hover equilibrium (zero disturbance; the uncertainty terms vanish at rest).

    Analytic: delta_col* = m g / Zcol, delta_ped* = -Ncol delta_col* / Nped, zero flapping and
    cyclic. Returns ``(x, u)`` in ``State`` / ``Input`` layout.
    """
    x = np.zeros(len(State))
    x[State.POS_D_M] = down_m
    x[State.PSI_RAD] = yaw_rad
    u = np.zeros(len(Input))
    u[Input.DELTA_COL_RAD] = params.mass_kg * params.g_mps2 / params.z_col_n_per_rad
    u[Input.DELTA_PED_RAD] = (-params.n_col_radps2_per_rad * u[Input.DELTA_COL_RAD]
                              / params.n_ped_radps2_per_rad)
    return x, u


def default_limits(params: FlappingAttitudeParams) -> ActuatorLimits:
    """Actuator limits, OURS (the paper constrains none of its inputs, spec section 8.6).

    Wide enough for the spec's reported proposed-controller peaks (collective 0.30, cyclic 0.58
    rad) with margin; servo slew 20 rad/s (about 60 deg in 50 ms, a fast digital servo).
    """
    return ActuatorLimits(lo=np.array([-1.0, -1.0, -0.2, -0.5]),
                          hi=np.array([1.0, 1.0, 0.5, 0.5]),
                          rate_per_s=np.array([20.0, 20.0, 20.0, 20.0]))


def to_vehicle_ned(x: np.ndarray) -> dict[str, np.ndarray]:
    """NED/FRD view of a state ``(..., n)``; the model has no horizontal motion (north = east = 0)."""
    pos = np.zeros(x.shape[:-1] + (3,))
    vel = np.zeros(x.shape[:-1] + (3,))
    pos[..., 2] = x[..., State.POS_D_M]
    vel[..., 2] = x[..., State.VEL_D_MPS]
    return dict(pos_ned_m=pos, vel_ned_mps=vel,
                euler_rad=x[..., State.PHI_RAD:State.PSI_RAD + 1],
                omega_frd_radps=x[..., State.P_RADPS:State.R_RADPS + 1],
                flap_rad=x[..., State.FLAP_A_RAD:State.FLAP_B_RAD + 1])


MODEL = Model(
    name="flapping_attitude",
    state=State,
    inputs=Input,
    disturbances=Disturbance,
    params_type=FlappingAttitudeParams,
    uncertainties=UNCERTAINTIES,
    rates=rates,
    kernel_params=kernel_params,
    hover_trim=hover_trim,
    default_limits=default_limits,
    to_vehicle_ned=to_vehicle_ned,
)
