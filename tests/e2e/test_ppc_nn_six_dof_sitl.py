"""The 6-DOF helicopter flown by ``ppc_nn`` (the 2018 paper's ideas on the 6-DOF model,
``autopilot/control/ppc_nn_6dof.py``) through the real SITL: ``heli-sitl --lockstep
--controller ppc_nn`` (plant and autopilot processes, UDP on loopback) and a plain pymavlink
script, the mission of ``test_real_time_under_load`` (home, NAV_TAKEOFF 5 m, two waypoints,
RETURN_TO_LAUNCH; AUTO, then arm) in the SITL's default scenario (light gusts). Judged from the
plant's own state log and its ground reports: every waypoint flown through at its altitude,
the flapping inside the controller's default bounds (+-0.2 rad, the scenario has none), landed
at home below 1 m/s, no controller failure. Instance 50 (or the next free one)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from autopilot.control.ppc_nn_6dof import PpcNn6DofGains
from sitl_plant.state_log import read_state_log

from .launch import free_instance
from .sitl import sitl
from .test_real_time_under_load import ALT_M, MISSION_NE_M, fly_the_mission


def test_ppc_nn_flies_a_mission_on_the_six_dof_helicopter_and_lands_gently(tmp_path):
    log = tmp_path / "states.bin"
    n = free_instance(50)
    with sitl(n, tmp_path, "--lockstep", "--identity", "ardupilot", "--controller", "ppc_nn",
              "--state-log", str(log)) as conn:
        # GIVEN the helicopter on the ground with ppc_nn, WHEN the mission is uploaded, AUTO,
        # armed (the run-up, takeoff, the waypoints, RTL and the landing follow)
        reached = fly_the_mission(conn, n)
        sitl_log = Path(conn.sitl_log).read_text(errors="replace")
    header, rows = read_state_log(log)
    col = {k: i for i, k in enumerate(header["columns"])}
    pos = rows[:, [col["pos_n_m"], col["pos_e_m"], col["pos_d_m"]]]
    flap = rows[:, [col["flap_a_rad"], col["flap_b_rad"]]]
    # THEN the autopilot flew ppc_nn, without a controller failure
    assert re.search(r"controller ppc_nn at 250 Hz", sitl_log), sitl_log[-2000:]
    assert "controller ppc_nn failed" not in sitl_log
    # every waypoint flown through (2 m acceptance radius) at its altitude, and reported
    assert -pos[:, 2].min() > ALT_M - 0.5
    for n_m, e_m in MISSION_NE_M:
        near = np.hypot(pos[:, 0] - n_m, pos[:, 1] - e_m) < 2.0
        assert np.any(near & (np.abs(pos[:, 2] + ALT_M) < 0.5)), (n_m, e_m)
    assert reached
    # the flapping inside the default bounds the BLF loop holds it in
    assert np.abs(flap).max() < PpcNn6DofGains().flap_default_bound_rad, np.abs(flap).max(0)
    # landed once, at home, gently
    touchdowns = [float(v) for v in re.findall(r"touchdown at ([\d.]+) m/s", sitl_log)]
    landing_error_m = math.hypot(pos[-1, 0], pos[-1, 1])
    print(f"touchdowns {touchdowns} m/s, landed {landing_error_m:.3f} m from home, max "
          f"|a|, |b| {np.abs(flap).max(0)} rad")
    assert len(touchdowns) == 1 and touchdowns[0] < 1.0, touchdowns
    assert landing_error_m < 0.5 and abs(pos[-1, 2]) < 0.1, pos[-1]
