"""The numba disk cache (``autopilot.control._jit_cache``): kernels of one factory made for
different models and controllers load their own machine code in a fresh process, give the
results of a compile, and any change of the sources starts a new cache."""

import json
import os
import subprocess
import sys
from pathlib import Path

from autopilot.control import _jit_cache

ROOT = Path(__file__).resolve().parents[3]

# Two kernels of each factory: the plant stepper of both models (compile_stepper), the two
# 2018 controllers' update (compile_controller) and their closed loops (compile_loop).
SCRIPT = r"""
import json
import numpy as np
from autopilot.control.registry import make_controller
from sitl_plant.closed_loop import run_closed_loop
from sitl_plant.scenario import load_scenario

out, hits = {}, {}
for scenario, controller in [("cja2018_flapping", "ppc_nn"), ("cja2018_flapping", "backstepping"),
                             ("ma2023_cave", "safe_sodo")]:
    sc = load_scenario(scenario)
    plant, ctrl = sc.make_plant(), make_controller(controller, sc.model.name)
    res = run_closed_loop(plant, ctrl, sc.trajectory, 0.05, sc.control_period_us)
    plant.step(sc.u0 + 0.01, sc.control_period_us)  # the stepper alone, from Python
    cmd, _ = ctrl.update(plant.t_s, plant.vehicle_state(), sc.trajectory.at(plant.t_s))
    out[controller] = [res.x.tolist(), res.u_cmd.tolist(), plant.x.tolist(), cmd.u.tolist()]
    kernels = [plant.stepper.one, ctrl._kernels.one]
    hits[controller] = [sum(k.stats.cache_hits.values()) for k in kernels]
print(json.dumps({"out": out, "hits": hits}))
"""


def _run(cache_dir):
    env = dict(os.environ, HELI_SITL_CACHE=str(cache_dir), HELI_SITL_NUMBA_CACHE="1")
    done = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, check=True,
                          capture_output=True, text=True, timeout=600)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_kernels_of_one_factory_load_their_own_code_from_the_cache_in_a_fresh_process(tmp_path):
    # GIVEN a run that compiled every kernel and filled an empty cache
    first = _run(tmp_path)
    assert all(h == [0, 0] for h in first["hits"].values())
    # WHEN a fresh process runs the same
    second = _run(tmp_path)
    # THEN every kernel came from the cache, and each gives its own result: that of the
    # compile (the first run's, which found nothing cached)
    assert all(h[0] > 0 and h[1] > 0 for h in second["hits"].values()), second["hits"]
    assert second["out"] == first["out"]
    assert second["out"]["ppc_nn"] != second["out"]["backstepping"]


SCRIPT_EACH = r"""
import json, sys
from autopilot.control.registry import make_controller
from sitl_plant.closed_loop import run_closed_loop
from sitl_plant.scenario import load_scenario

out = {}
for controller in sys.argv[1:]:
    sc = load_scenario("cja2018_flapping")
    res = run_closed_loop(sc.make_plant(), make_controller(controller, sc.model.name),
                          sc.trajectory, 0.02, sc.control_period_us)
    out[controller] = res.u_cmd.tolist()
print(json.dumps(out))
"""


def test_kernels_of_one_factory_compiled_in_separate_processes_keep_their_own_code(tmp_path):
    # GIVEN two controllers whose kernels (the same factories, the same argument types but
    # for their gains records) were compiled into the cache each by a process of its own:
    # numba named both machine codes by the factory's qualified name and a per-process counter
    env = dict(os.environ, HELI_SITL_CACHE=str(tmp_path), HELI_SITL_NUMBA_CACHE="1")

    def run(*controllers):
        done = subprocess.run([sys.executable, "-c", SCRIPT_EACH, *controllers], cwd=ROOT,
                              env=env, check=True, capture_output=True, text=True, timeout=900)
        return json.loads(done.stdout.strip().splitlines()[-1])

    alone = {**run("ppc_nn"), **run("ppc_nn_sat")}
    # WHEN one process loads both from the cache THEN each runs its own code (before the
    # identity was in the kernels' names the second gave constant, wrong commands)
    assert run("ppc_nn", "ppc_nn_sat") == alone
    assert run("ppc_nn_sat", "ppc_nn") == alone


def test_the_cache_of_changed_sources_is_another_directory(tmp_path, monkeypatch):
    pkg = tmp_path / "autopilot"
    pkg.mkdir()
    (pkg / "kernel.py").write_text("def f(x):\n    return x + 1\n")
    monkeypatch.setattr(_jit_cache, "_ROOT", tmp_path)
    _jit_cache.fingerprint.cache_clear()
    try:
        before = _jit_cache.fingerprint(frozenset({pkg}))
        (pkg / "kernel.py").write_text("def f(x):\n    return x + 2\n")
        _jit_cache.fingerprint.cache_clear()
        assert _jit_cache.fingerprint(frozenset({pkg})) != before
    finally:
        _jit_cache.fingerprint.cache_clear()


def test_a_controller_kernel_is_keyed_by_autopilot_alone_the_simulators_by_both():
    # so that an edit of the simulator does not recompile the controllers
    from sitl_plant.integrate import compile_stepper
    from sitl_plant.models import get_model
    from autopilot.control.registry import make_controller

    autopilot, sitl_plant = (ROOT / "autopilot", ROOT / "sitl_plant")
    ctrl = make_controller("safe_sodo", "six_dof")
    assert ctrl._kernels.one._heli_packages == {autopilot}
    stepper = compile_stepper(get_model("six_dof").rates).one
    assert stepper._heli_packages == {autopilot, sitl_plant}


def test_only_kernels_made_wholly_of_project_code_are_cached():
    from sitl_plant.integrate import compile_stepper
    from sitl_plant.models import get_model

    own = compile_stepper(get_model("six_dof").rates).one
    assert own._heli_identity is not None

    def foreign_rates(t_s, x, u, d, p):  # a test's model: its source is not fingerprinted
        return (x[0],)

    assert _jit_cache.identity(foreign_rates) is None
    assert compile_stepper(foreign_rates).one._heli_identity is None
    # two kernels of one factory have different identities
    other = compile_stepper(get_model("flapping_attitude").rates).one
    assert other._heli_identity != own._heli_identity
