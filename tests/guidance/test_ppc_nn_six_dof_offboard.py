"""``ppc_nn`` on the 6-DOF helicopter (``autopilot/control/ppc_nn_6dof.py``) in OFFBOARD on a
streamed reference (HELI_REFERENCE samples, flown as they are, past the shaper) that jumps:
the attitude funnel restarts at the jump (counted), the guard never has to act, the helicopter
goes to the new point and holds it, the flapping stays inside the controller's default bounds,
then LAND touches down gently. In-process Vehicle against the real plant of the SITL's default
scenario (``sim.py``)."""

import numpy as np

from autopilot.control.ppc_nn_6dof import PpcNn6DofGains
from autopilot.mavlink.modes import Mode

from .sim import make_sim

ZERO = [0.0, 0.0, 0.0]


def _stream(sim, pos_ned_m, duration_s) -> float:
    """Stream ``pos_ned_m`` (at rest, level, north) for ``duration_s``; the largest attitude
    error / prescribed bound ratio meanwhile."""
    ratio = 0.0
    for _ in range(int(round(duration_s * 250))):
        ack = sim.vehicle.offboard_reference(sim.plant.t_us, pos_ned_m, ZERO, ZERO, ZERO, ZERO,
                                             ZERO)
        assert ack[0] == 0, ack
        sim.tick()
        d = sim.vehicle.diag
        ratio = max(ratio, d["ratio_phi"], d["ratio_theta"], d["ratio_psi"])
    return ratio


def test_a_jump_of_the_streamed_reference_restarts_the_funnel_and_is_flown():
    # GIVEN the helicopter hovering at 5 m after a takeoff, then in OFFBOARD on a stream
    sim = make_sim("six_dof", "ppc_nn", {"MIS_TAKEOFF_ALT": 5.0, "COM_DISARM_LAND": 1.0})
    v = sim.vehicle
    assert v.arm() == (0, "") and v.takeoff() == (0, "")
    sim.run_until(lambda s: s.vehicle.mode is Mode.HOLD, 30, "takeoff complete")
    here = [float(c) for c in sim.state().pos_ned_m]
    for t_us in (sim.plant.t_us - sim.control_period_us, sim.plant.t_us):  # now and next
        assert v.offboard_reference(t_us, here, ZERO, ZERO, ZERO, ZERO, ZERO)[0] == 0
    assert v.set_mode(Mode.OFFBOARD) == (0, "")
    _stream(sim, here, 2.0)
    before = dict(v.diag)
    # WHEN the streamed position jumps 1 m north
    target = [here[0] + 1.0, here[1], -5.0]
    ratio = _stream(sim, target, 10.0)
    after = dict(v.diag)
    # THEN the funnel restarted once, at the jump, and never needed its guard
    assert after["ppf_jump_restarts"] == before["ppf_jump_restarts"] + 1
    assert after["ppf_guard_restarts"] == 0 and v.controller_errors == 0
    # the new point is reached without an overshoot and held, the flapping inside the default
    # bounds
    pos = np.array(sim.log_pos[-2500:])
    assert pos[:, 0].max() < target[0] + 0.2 and np.abs(pos[-500:] - target).max() < 0.3
    assert ratio < 0.9  # the attitude errors inside their (restarted) funnel all along
    assert np.abs(np.array(sim.log_flap)).max() < PpcNn6DofGains().flap_default_bound_rad
    # AND LAND touches down gently
    assert v.land() == (0, "")
    sim.run_until(lambda s: not s.vehicle.armed, 40, "landed and disarmed")
    touchdown = [e for e in sim.ground_events if e.kind == "touchdown"]
    assert len(touchdown) == 1 and touchdown[0].down_speed_mps < 1.0, touchdown
