"""Every registered controller meets the contract on its model's scenario: the model's input
names, finite commands of the right shape for finite inputs, a clear refusal of non-finite ones."""

import dataclasses

import numpy as np
import pytest

from autopilot.control.registry import make_controller, registered
from sitl_plant.scenario import load_scenario

SCENARIO_OF = {"flapping_attitude": "cja2018_flapping", "six_dof": "ma2023_cave"}
CASES = [pytest.param(name, model, id=f"{name}-{model}") for name, model in registered()]


def _setup(name, model):
    sc = load_scenario(SCENARIO_OF[model])
    plant = sc.make_plant()
    ctrl = make_controller(name, model)
    ctrl.reset(0.0, plant.vehicle_state())
    return sc, plant, ctrl


@pytest.mark.parametrize("name,model", CASES)
def test_commands_are_finite_with_the_models_input_names(name, model):
    sc, plant, ctrl = _setup(name, model)
    assert tuple(ctrl.input_names) == sc.model.input_names
    for k in range(20):
        t_s = plant.t_s
        cmd, diag = ctrl.update(t_s, plant.vehicle_state(), sc.trajectory.at(t_s))
        assert cmd.u.shape == (sc.model.n_input,) and np.all(np.isfinite(cmd.u))
        assert tuple(cmd.names) == sc.model.input_names
        assert all(np.all(np.isfinite(v)) for v in diag.values.values())
        plant.step(cmd.u, sc.control_period_us)


@pytest.mark.parametrize("name,model", CASES)
@pytest.mark.parametrize("where", ["pos_ned_m", "euler_rad", "omega_frd_radps", "flap_rad"])
def test_a_non_finite_state_is_refused(name, model, where):
    sc, plant, ctrl = _setup(name, model)
    x = plant.vehicle_state()
    bad = getattr(x, where).copy()
    bad[0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        ctrl.update(0.004, dataclasses.replace(x, **{where: bad}), sc.trajectory.at(0.004))


@pytest.mark.parametrize("name,model", CASES)
def test_a_non_finite_reference_is_refused(name, model):
    sc, plant, ctrl = _setup(name, model)
    ref = sc.trajectory.at(0.004)
    bad = ref.pos_ned_m.copy()
    bad[2] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        ctrl.update(0.004, plant.vehicle_state(), dataclasses.replace(ref, pos_ned_m=bad))
