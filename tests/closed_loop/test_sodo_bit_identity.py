"""The 2023 paper's controller, its RBP variant, the saturation-aware variant and the 2018 ideas on
the 6-DOF helicopter fly the cave exactly as they did before their shared steps became shared
helpers: the same commands, states and diagnostics to the last bit, through the compiled loop
(the whole 80 s, 20000 control periods) and through the wrappers' ``update`` (the first 2500,
10 s, past the first SPA / RBP action at 8.8 s).

The expected digests were computed by the code as it stood before the refactoring that made
``safe_sodo_member``'s steps helpers of all three members (main at 2c5d049); a change of any
bit of any recorded array changes them. If a deliberate change of a controller's math breaks
this test, recompute the digests with ``_digest`` and say why in the commit.
"""

import hashlib
import sys
from pathlib import Path

import numpy as np
import pytest

from autopilot.control.registry import make_controller
from sitl_plant.closed_loop import ExitStatus, run_closed_loop

sys.path.insert(0, str(Path(__file__).parent))
from test_safe_sodo_sat import scaled_cave  # noqa: E402  (the campaign's disturbance scale)

ARRAYS = ("t_s", "x", "u_cmd", "u_applied", "ref", "bounds_lo", "bounds_hi", "dist")

# controller, disturbance scale, compiled loop, control periods -> sha256 (by the unchanged code)
EXPECTED = {
    ("safe_sodo", 1.0, True, 20000):
        "2866cd5da265691cfe6b3d71ccfcf6f749c856eb8ce4ccd05477f91b9f90f0bc",
    ("safe_sodo_rbp", 1.0, True, 20000):
        "31cf72cc6112294b35fd3aac0e3798d1d7dd33e8f05c8155edff09fa2f076fa9",
    ("safe_sodo_sat", 1.0, True, 20000):
        "9bc7119e238b9ae78e98585122ec4eb3d7a83ce532b19e6234e607054e9dd3bb",
    ("safe_sodo_sat", 2.5, True, 20000):
        "1e4beee763c1dd425f6c3a0c94868f62d9bd5f7929bdd3dc25c17ba502864971",
    ("ppc_nn", 1.0, True, 20000):
        "7e2c8d2a35c7d51690329ebe201cffe63842c5abfa59e1b7432096a4ae0d9447",
    ("safe_sodo", 1.0, False, 2500):
        "deb8c98e126c3980d264a307781b1fa7685fd9657808a3d88ed95c48884d9aab",
    ("safe_sodo_rbp", 1.0, False, 2500):
        "bd40d9deb9c3240b2467cd3aa9bcd70312b0f2bc2be51e26cc92c90f19564a0c",
    ("safe_sodo_sat", 1.0, False, 2500):
        "c3b1292e3bb9753e2ad2243f0595f2118e7962880850c840026dc7d8cea4d46b",
    ("safe_sodo_sat", 2.5, False, 2500):
        "fcb6c51e5cfe6f3182139201d4b7bb18db83627b3255893b6e56e44f2fc3aaa8",
    ("ppc_nn", 1.0, False, 2500):
        "fc664519ace370b26982152487a809bd757c64405e0e34b92985caeeacb8ac18",
}


def _digest(res) -> str:
    """sha256 over every recorded array and every diagnostic, with names, shapes and dtypes."""
    h = hashlib.sha256()
    items = [(name, getattr(res, name)) for name in ARRAYS]
    items += [(f"diag:{name}", res.diag[name]) for name in sorted(res.diag)]
    for name, a in items:
        a = np.ascontiguousarray(a)
        h.update(f"{name}|{a.shape}|{a.dtype.str}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _fly(name, scale, compiled, periods):
    sc, _ = scaled_cave(scale)
    res = run_closed_loop(sc.make_plant(), make_controller(name, "six_dof"), sc.trajectory,
                          periods * sc.control_period_us * 1e-6, sc.control_period_us,
                          scenario=sc.name, compiled=compiled)
    assert res.exit is ExitStatus.COMPLETED, res.message
    assert len(res.t_s) == periods
    return res


@pytest.mark.parametrize("case", list(EXPECTED), ids=lambda c: "-".join(map(str, c)))
def test_the_cave_run_is_bit_identical_to_the_code_before_the_helpers(case):
    # GIVEN a controller on the cave (disturbances scaled as a campaign sample flies them)
    # WHEN it flies the first control periods through the compiled or the Python loop
    res = _fly(*case)
    # THEN every command, state and diagnostic is what the code before the refactoring gave
    assert _digest(res) == EXPECTED[case]
