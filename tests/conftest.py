"""Shared fixtures: a seeded generator and the two models with their default parameters."""

import numpy as np
import pytest

from sitl_plant.models import flapping_attitude, six_dof


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


MODEL_CASES = [
    pytest.param(flapping_attitude.MODEL, flapping_attitude.FlappingAttitudeParams(), id="flapping"),
    pytest.param(six_dof.MODEL, six_dof.SixDofParams.medium600(), id="six_dof-medium600"),
    pytest.param(six_dof.MODEL, six_dof.SixDofParams.light95(), id="six_dof-light95"),
]
