"""Shared fixtures: a seeded generator, the two models with their default parameters, and a
busy machine (two CPU-bound processes beside the test)."""

import os
import subprocess
import sys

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


# a CPU-bound loop that also ends by itself when the test process is gone or after an hour
_BUSY_LOOP = """
import os, sys, time
parent, end = int(sys.argv[1]), time.monotonic() + 3600.0
while os.getppid() == parent and time.monotonic() < end:
    for _ in range(200_000):
        pass
"""


@pytest.fixture
def busy_machine():
    """Two CPU-bound processes running for the whole test, as many as this machine has cores:
    our users' normal case is a busy 2-core machine with a ground station beside the SITL.
    Both are stopped when the test ends (and stop by themselves if the test process dies)."""
    procs = [subprocess.Popen([sys.executable, "-c", _BUSY_LOOP, str(os.getpid())])
             for _ in range(2)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
            p.wait()
