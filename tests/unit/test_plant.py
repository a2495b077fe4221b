"""The Plant object: integer-microsecond time, whole substeps, refusals that change nothing,
actuator limits applied by the plant."""

import numpy as np
import pytest

from sitl_plant.scenario import load_scenario


@pytest.fixture
def plant():
    return load_scenario("hover_gusts").make_plant()


def test_time_advances_in_whole_microseconds(plant):
    for _ in range(3):
        plant.step(plant.u_applied, 4000)
    assert plant.t_us == 12_000 and isinstance(plant.t_us, int)


@pytest.mark.parametrize("duration_us", [0, 1500, -1000])
def test_a_step_that_is_not_whole_substeps_is_refused(plant, duration_us):
    x = plant.x.copy()
    with pytest.raises(ValueError, match="multiple of the plant step"):
        plant.step(plant.u_applied, duration_us)
    np.testing.assert_array_equal(plant.x, x)
    assert plant.t_us == 0


def test_a_non_finite_command_is_refused_and_changes_nothing(plant):
    x, u = plant.x.copy(), plant.u_applied.copy()
    bad = u.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match="non-finite actuator command"):
        plant.step(bad, 4000)
    np.testing.assert_array_equal(plant.x, x)
    np.testing.assert_array_equal(plant.u_applied, u)


def test_commands_beyond_the_limits_are_clipped_and_slewed(plant):
    lim = plant.limits
    cmd = lim.hi * 10.0
    plant.step(cmd, 4000)  # 4 ms at the slew limit
    moved = plant.u_applied - np.clip(load_scenario("hover_gusts").u0, lim.lo, lim.hi)
    np.testing.assert_allclose(np.abs(moved), np.minimum(lim.rate_per_s * 0.004,
                                                         np.abs(lim.hi - (plant.u_applied - moved))))
    for _ in range(2000):
        plant.step(cmd, 4000)
    np.testing.assert_array_equal(plant.u_applied, lim.hi)
