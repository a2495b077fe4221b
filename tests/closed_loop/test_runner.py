"""The in-process closed loop: determinism, batch agreement, exit statuses, saved results."""

import numpy as np
import pytest

from autopilot.control.base import ActuatorCmd, Diag
from autopilot.control.registry import make_controller
from sitl_plant.closed_loop import ExitStatus, run_closed_loop
from sitl_plant.scenario import load_scenario


def _run(name, duration_s, seed=None, x0=None, controller=None):
    sc = load_scenario(name, seed=seed)
    ctrl = controller or make_controller("hover", sc.model.name)
    return run_closed_loop(sc.make_plant(x0), ctrl, sc.trajectory, duration_s,
                           sc.control_period_us, scenario=sc.name, seed=sc.seed)


def test_same_scenario_and_seed_give_bit_identical_trajectories():
    a, b = _run("hover_gusts", 3.0), _run("hover_gusts", 3.0)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u_cmd, b.u_cmd)
    c = _run("hover_gusts", 3.0, seed=2)
    assert not np.array_equal(a.x, c.x)


@pytest.mark.parametrize("name,channel,tolerance", [
    ("hover_gusts", "pos_d_m", 1.0), ("cja2018_flapping", "pos_d_m", 0.1)])
def test_the_hover_controller_reaches_and_holds_its_reference(name, channel, tolerance):
    res = _run(name, 10.0)
    assert res.exit is ExitStatus.COMPLETED, res.message
    last = slice(-int(2.0 / (res.t_s[1] - res.t_s[0])), None)
    err = res.vehicle(channel)[last] - res.ref[last, res.ref_names.index(channel)]
    assert np.max(np.abs(err)) < tolerance
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.u_applied))


@pytest.mark.parametrize("name", ["hover_gusts", "cja2018_flapping"])
def test_a_batch_closed_loop_equals_the_single_runs(name, rng):
    sc = load_scenario(name)
    x0 = sc.x0 + 0.02 * rng.standard_normal((3, sc.model.n_state))
    batch = _run(name, 1.0, x0=x0)
    for i in range(3):
        single = _run(name, 1.0, x0=x0[i])
        np.testing.assert_allclose(batch.x[:, i], single.x, rtol=0, atol=1e-12)
    assert batch.u_cmd.shape == (len(batch.t_s), 3, sc.model.n_input)


class _Failing:
    input_names = ("t_mr_n", "t_tr_n", "cyc_a", "cyc_b")

    def __init__(self, mode):
        self.mode, self.calls = mode, 0

    def reset(self, t_s, x):
        pass

    def update(self, t_s, x, ref):
        self.calls += 1
        u = np.array([5883.3, 249.5, 0.0, 0.0375])
        if self.calls > 10:
            if self.mode == "raise":
                raise ZeroDivisionError("boom")
            u[0] = np.nan
        return ActuatorCmd(u, self.input_names), Diag({"calls": np.array(self.calls)})


@pytest.mark.parametrize("mode,status", [("raise", ExitStatus.CONTROLLER_ERROR),
                                         ("nan", ExitStatus.BAD_COMMAND)])
def test_a_failing_controller_ends_the_run_with_its_reason_and_keeps_the_samples(mode, status):
    res = _run("hover_gusts", 1.0, controller=_Failing(mode))
    assert res.exit is status
    assert "t = 0.0400 s" in res.message
    assert len(res.t_s) == 10 and res.diag["calls"].tolist() == list(range(1, 11))


def test_results_are_saved_atomically_and_read_back(tmp_path):
    res = _run("hover_gusts", 0.5)
    path = res.save_npz(tmp_path / "run.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["run.npz"]
    with np.load(path) as f:
        np.testing.assert_array_equal(f["x"], res.x)
        assert f["exit"].item() == "COMPLETED"
        assert tuple(f["state_names"]) == res.state_names
        assert "diag/err_pos_ned_m" in f.files
