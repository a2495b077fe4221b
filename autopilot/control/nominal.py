"""The flight software's own copies of the helicopter models' nominal parameters.

The autopilot never imports the simulator, so it keeps the nominal model its controllers are
designed with; the defaults equal the plants' defaults (a test checks it), and a scenario may
give the plant different true values (the robustness cases).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable


@register_jitable
def rotor_torque_kernel(t_mr_n, c_q_m_per_sqrtn, d_q_nm):
    """Main-rotor reaction torque ``C_Q T |T|^0.5 + D_Q`` [N m] (odd below 0); scalars or arrays,
    jit-callable (the math of ``SixDofNominalModel.rotor_torque_nm``)."""
    return c_q_m_per_sqrtn * t_mr_n * np.sqrt(np.abs(t_mr_n)) + d_q_nm


def six_dof_actuator_limits(mass_kg: float, g_mps2: float):
    """The 6-DOF helicopter's actuator limits, ``(lo, hi, rate_per_s)`` in its input order
    (T_mr [N], T_tr [N], T_a, T_b), OURS (the paper states none): main thrust 0..2.5 m g,
    slewing 5 m g per second; tail thrust +-0.25 m g at 1 m g/s; cyclic +-2.5 units at
    10 units/s (the spec's measured cyclic peaks are -0.80..1.62). The one place they are
    declared: the plant's ``six_dof.default_limits`` takes them for its true mass, a controller
    that knows its actuators for its nominal mass."""
    w = mass_kg * g_mps2
    return ((0.0, -0.25 * w, -2.5, -2.5), (2.5 * w, 0.25 * w, 2.5, 2.5),
            (5.0 * w, 1.0 * w, 10.0, 10.0))


@dataclass(frozen=True)
class FlappingNominalModel:
    """The controller's nominal copy of Eq. (1) (spec section 2, RECONSTRUCTED; defaults equal
    the plant's ``FlappingAttitudeParams``)."""

    g_mps2: float = 9.81
    mass_kg: float = 8.2
    flap_tau_s: float = 0.05  # T, flapping time coefficient
    z_col_n_per_rad: float = 800.0
    n_col_radps2_per_rad: float = -15.0
    n_ped_radps2_per_rad: float = 100.0
    l_a_ps2: float = 8.0
    l_b_ps2: float = 166.0
    m_a_ps2: float = 82.6
    m_b_ps2: float = -4.0
    a_lat: float = 0.05  # rad of a per rad of lateral cyclic
    a_lon: float = 0.80
    b_lat: float = 0.85
    b_lon: float = 0.05


@dataclass(frozen=True)
class SixDofNominalModel:
    """The controller's nominal copy of the 6-DOF model (spec ma2023 section 3, ``medium600``,
    RECONSTRUCTED; defaults equal the plant's ``SixDofParams``)."""

    g_mps2: float = 9.81
    mass_kg: float = 600.0
    inertia_kgm2: tuple[float, float, float] = (160.0, 560.0, 470.0)
    h_mr_m: float = 1.0
    h_tr_m: float = 0.5
    l_tr_m: float = 4.4
    k_beta_nm_per_rad: float = 6000.0
    c_q_m_per_sqrtn: float = 0.0021
    d_q_nm: float = 150.0
    tau_a_s: float = 0.12
    tau_b_s: float = 0.10
    a_lon_rad: float = 0.30
    b_lat_rad: float = 0.28

    def rotor_torque_nm(self, t_mr_n):
        """Main-rotor reaction torque Q_mr = C_Q T^1.5 + D_Q (as the plant, odd below 0)."""
        return rotor_torque_kernel(t_mr_n, self.c_q_m_per_sqrtn, self.d_q_nm)
