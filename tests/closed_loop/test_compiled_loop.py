"""The compiled closed loop (plant and controller in one compiled call per block) flies the same
run as the Python loop over ``Controller.update`` and ``Plant.step``: same samples, same exit,
same message, same plant and controller afterwards, for one helicopter and for a batch, also
when a run (or one batch member) stops early."""

import copy

import numpy as np
import pytest

from autopilot.control.registry import make_controller
from autopilot.guidance.reference import trajectory_from_spec
from sitl_plant.closed_loop import (ExitStatus, reference_table, run_closed_loop,
                                    vehicle_index_map)
from autopilot.mavlink.scenario_file import SCENARIO_DIR
from sitl_plant.scenario import load_scenario, scenario_from_data

import tomllib

ARRAYS = ("t_s", "x", "x_final", "u_cmd", "u_applied", "ref", "bounds_lo", "bounds_hi", "dist")
PAPER_CASES = [("cja2018_flapping", "ppc_nn"), ("cja2018_flapping", "backstepping"),
               ("ma2023_cave", "safe_sodo"), ("ma2023_cave", "safe_sodo_rbp"),
               ("ma2023_cave", "ppc_nn")]


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)


def _fly_both(sc, controller, duration_s, x0=None, trajectory=None):
    """The same run through both loops: (compiled result, Python result, the two plants,
    the two controllers)."""
    out = []
    for compiled in (True, False):
        plant, ctrl = sc.make_plant(x0), make_controller(controller, sc.model.name)
        res = run_closed_loop(plant, ctrl, trajectory or sc.trajectory, duration_s,
                              sc.control_period_us, compiled=compiled)
        out.append((res, plant, ctrl))
    return out


def _assert_same_run(fast, slow):
    (a, pa, ca), (b, pb, cb) = fast, slow
    assert (a.exit, a.message) == (b.exit, b.message)
    for name in ARRAYS:
        assert getattr(a, name).shape == getattr(b, name).shape, name
        _close(getattr(a, name), getattr(b, name))
    assert a.diag.keys() == b.diag.keys()
    for name in a.diag:
        assert a.diag[name].shape == b.diag[name].shape, name
        _close(a.diag[name], b.diag[name])
    # both go on from the same place
    assert pa.t_us == pb.t_us
    _close(pa.x, pb.x)
    _close(pa.u_applied, pb.u_applied)
    if len(a.t_s):
        _close(pa.last_disturbance, pb.last_disturbance)
    _close(ca._z, cb._z)
    assert (ca._t_prev_s, ca._first) == (cb._t_prev_s, cb._first)


@pytest.mark.parametrize("scenario,controller", PAPER_CASES)
@pytest.mark.parametrize("batch", [None, 3])
def test_the_compiled_loop_flies_the_python_loops_run(scenario, controller, batch, rng):
    sc = load_scenario(scenario)
    x0 = None if batch is None else sc.x0 + 1e-3 * rng.standard_normal((batch, sc.model.n_state))
    # longer than one compiled block, so that blocks hand over their state
    _assert_same_run(*_fly_both(sc, controller, 0.6 if scenario == "cja2018_flapping" else 2.2,
                                x0))


def test_a_batch_member_at_the_attitude_limit_stops_the_batch_where_the_python_loop_does():
    sc = load_scenario("cja2018_flapping")
    x0 = np.tile(sc.x0, (3, 1))
    x0[1, 2], x0[1, 5] = 1.55, 2.0  # member 1 rolls through 90 deg within a few periods
    fast, slow = _fly_both(sc, "backstepping", 0.5, x0)
    assert fast[0].exit is ExitStatus.ATTITUDE_LIMIT
    assert 0 < len(fast[0].t_s) < 500
    _assert_same_run(fast, slow)


def _cave_with_crossing_bounds():
    """The cave scenario with an east floor that rises through the ceiling at t ~ 0.3 s."""
    data = tomllib.loads((SCENARIO_DIR / "ma2023_cave.toml").read_text())
    data["constraints"]["pos_e_m"]["lo"].append(
        {"kind": "gaussian", "height": 30.0, "center_s": 0.6, "width_s": 0.2})
    return scenario_from_data(data, "crossing")


@pytest.mark.parametrize("batch", [None, 3])
def test_a_controller_refusal_ends_both_loops_at_the_same_period_with_the_same_message(batch):
    sc = _cave_with_crossing_bounds()
    x0 = None if batch is None else np.tile(sc.x0, (batch, 1))
    fast, slow = _fly_both(sc, "safe_sodo", 1.0, x0)
    assert fast[0].exit is ExitStatus.CONTROLLER_ERROR
    assert "lo < hi" in fast[0].message
    _assert_same_run(fast, slow)


def test_a_non_finite_state_ends_both_loops_at_the_same_period():
    data = tomllib.loads((SCENARIO_DIR / "cja2018_flapping.toml").read_text())
    data["disturbance"].append({"profile": "step", "at_s": 0.05, "after": 1e308})
    sc = scenario_from_data(data, "overflow")
    fast, slow = _fly_both(sc, "ppc_nn", 0.2, np.tile(sc.x0, (2, 1)))
    assert fast[0].exit is ExitStatus.NONFINITE_STATE
    _assert_same_run(fast, slow)


@pytest.mark.parametrize("scenario", ["cja2018_flapping", "ma2023_cave"])
def test_the_reference_table_is_what_the_trajectory_gives(scenario):
    traj = load_scenario(scenario).trajectory
    t_s = np.array([0.0, 0.013, 1.7, 2.0, 31.25])
    refs, bnds, box = reference_table(traj, t_s, True)
    nb = len(traj.bounds)
    for k, t in enumerate(t_s):
        ref = traj.at(float(t))
        packed = np.concatenate([ref.pos_ned_m, ref.vel_ned_mps, ref.acc_ned_mps2,
                                 ref.euler_rad, ref.euler_rate_radps, ref.euler_acc_radps2])
        np.testing.assert_array_equal(refs[k], packed)
        b = ref.bounds
        np.testing.assert_array_equal(bnds[k], np.concatenate([b.lo, b.hi, b.lo_rate,
                                                               b.hi_rate]))
        np.testing.assert_array_equal(box[k], np.stack([b.lo, b.hi]))
    assert bnds.shape == (len(t_s), 4 * nb)
    assert reference_table(traj, t_s, False)[1].shape == (len(t_s), 0)


@pytest.mark.parametrize("scenario", ["cja2018_flapping", "ma2023_cave"])
def test_every_model_gives_the_compiled_loop_its_measured_state(scenario):
    assert vehicle_index_map(load_scenario(scenario).model) is not None


def test_a_model_whose_measured_state_is_not_a_selection_gets_the_python_loop():
    model = copy.copy(load_scenario("ma2023_cave").model)
    scaled = model.to_vehicle_ned
    object.__setattr__(model, "to_vehicle_ned",
                       lambda x: {k: 2.0 * v for k, v in scaled(x).items()})
    assert vehicle_index_map(model) is None


def test_a_trajectory_without_bounds_flies_the_same_in_both_loops():
    sc = load_scenario("ma2023_cave")
    traj = trajectory_from_spec({"pos_d_m": -10.0}, {}, "no bounds")
    _assert_same_run(*_fly_both(sc, "safe_sodo", 0.3, trajectory=traj))
