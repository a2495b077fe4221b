"""The compiled reference (``autopilot.guidance.compiled_reference``) is ``Trajectory.at``, bit
for bit: the one piece of math behind both, on every scenario and on reshaped campaign ones."""

import numpy as np
import pytest

from autopilot.guidance.compiled_reference import (fill_reference, pack_trajectories,
                                                   pack_trajectory, reference_rows)
from autopilot.guidance.reference import trajectory_from_spec
from autopilot.mavlink.scenario_file import scenario_names
from sitl_plant.scenario import load_scenario


def _packed_at(traj, t):
    ref = traj.at(t)
    b = ref.bounds
    bnd = (np.zeros(0) if b is None else np.concatenate([b.lo, b.hi, b.lo_rate, b.hi_rate]))
    return np.concatenate([ref.pos_ned_m, ref.vel_ned_mps, ref.acc_ned_mps2, ref.euler_rad,
                           ref.euler_rate_radps, ref.euler_acc_radps2]), bnd


TIMES = np.concatenate([np.arange(0.0, 90.0, 0.0371), [-0.5, 1e-9, 2.0, 2.5, 1234.5678]])


@pytest.mark.parametrize("name", scenario_names())
def test_the_compiled_reference_is_the_trajectorys_bit_for_bit(name):
    traj = load_scenario(name).trajectory
    codes, params = pack_trajectory(traj)
    refs, bnds = reference_rows(codes, params, TIMES, True)
    for k, t in enumerate(TIMES):
        want_ref, want_bnd = _packed_at(traj, float(t))
        np.testing.assert_array_equal(refs[k], want_ref)
        np.testing.assert_array_equal(bnds[k], want_bnd)


def test_every_term_kind_and_stacked_trajectories_match():
    # GIVEN two trajectories with every term kind, one with more terms than the other
    sq = {"kind": "filtered_square", "amplitude": 0.2, "period_s": 4.0, "omega_f_radps": 3.0}
    a = trajectory_from_spec(
        {"pos_n_m": [{"kind": "smooth_ramp", "speed": 2.0, "tau_s": 1.5}],
         "pos_e_m": [{"kind": "sine", "amplitude": 1.0, "freq_radps": 0.3, "phase_rad": 0.2,
                      "offset": 0.5}, {"kind": "gaussian", "height": 2.0, "center_s": 7.0,
                                       "width_s": 3.0}],
         "phi_rad": [sq], "pos_d_m": -10.0},
        {"pos_d_m": {"lo": [{"kind": "constant", "value": -14.0},
                            {"kind": "gaussian", "height": 3.0, "center_s": 20.0,
                             "width_s": 4.0}], "hi": -6.0}}, "a")
    b = trajectory_from_spec({"theta_rad": [sq, sq]}, {"pos_d_m": {"lo": -20.0, "hi": 1.0}}, "b")
    codes, params = pack_trajectories([a, b])
    ref, bnd = np.empty(18), np.empty(4)
    for i, traj in enumerate((a, b)):
        for t in TIMES:
            fill_reference(codes[i], params[i], float(t), ref, bnd)
            want_ref, want_bnd = _packed_at(traj, float(t))
            np.testing.assert_array_equal(ref, want_ref)
            np.testing.assert_array_equal(bnd, want_bnd)


@pytest.mark.parametrize("name", scenario_names())
def test_a_compiled_trajectory_gives_the_trajectorys_references_and_bounds(name):
    # GIVEN a scenario's trajectory and the vehicle's compiled view of it
    from autopilot.guidance.compiled_reference import CompiledTrajectory
    traj = load_scenario(name).trajectory
    fast = CompiledTrajectory(traj)
    for t in TIMES[::7]:
        # WHEN both are evaluated THEN every array and the bounds' names are the same
        want, got = traj.at(float(t)), fast.at(float(t))
        for f in ("pos_ned_m", "vel_ned_mps", "acc_ned_mps2", "euler_rad", "euler_rate_radps",
                  "euler_acc_radps2"):
            assert getattr(got, f).tobytes() == getattr(want, f).tobytes()
        for b_want, b_got in ((want.bounds, got.bounds), (traj.bounds_at(float(t)),
                                                          fast.bounds_at(float(t)))):
            assert (b_got is None) == (b_want is None)
            if b_want is not None:
                assert b_got.names == b_want.names
                for f in ("lo", "hi", "lo_rate", "hi_rate"):
                    assert getattr(b_got, f).tobytes() == getattr(b_want, f).tobytes()
