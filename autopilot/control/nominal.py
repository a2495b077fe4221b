"""The flight software's own copies of the helicopter models' nominal parameters.

The autopilot never imports the simulator, so it keeps the nominal model its controllers are
designed with; the defaults equal the plants' defaults (a test checks it), and a scenario may
give the plant different true values (the robustness cases).
"""

from __future__ import annotations

from dataclasses import dataclass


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
