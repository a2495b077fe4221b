"""Controllers and the in-process closed loop: update cost and simulated seconds per wall second.

For each paper controller on its paper scenario: the controller's update cost (microseconds per
call, one helicopter, median over calls along a real trajectory), the closed loop's speed with
one helicopter (sim-s per wall-s) and with a batch (helicopter-s per wall-s), each beside its
floor measured in the same run (``floors.plant_floor``: the plant alone in one compiled loop,
the same periods and members). Compile and warm-up excluded; median of ``--repeats`` runs.

    python benchmarks/closed_loop_speed.py [--sim-s 2] [--batch 1000] [--repeats 3] [--json f]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from autopilot.control.registry import make_controller
from sitl_plant.closed_loop import run_closed_loop
from sitl_plant.scenario import load_scenario

try:
    from .floors import plant_floor
    from .report import print_table, write_json
except ImportError:  # run as a script
    from floors import plant_floor
    from report import print_table, write_json

CASES = [("cja2018_flapping", "ppc_nn"), ("cja2018_flapping", "backstepping"),
         ("ma2023_cave", "safe_sodo"), ("ma2023_cave", "safe_sodo_rbp"),
         ("ma2023_cave", "ppc_nn")]


def update_cost_us(scenario: str, controller: str, n: int = 400) -> float:
    sc = load_scenario(scenario)
    plant = sc.make_plant()
    ctrl = make_controller(controller, sc.model.name)
    ctrl.reset(plant.t_s, plant.vehicle_state())
    costs = []
    for _ in range(n):
        x, ref = plant.vehicle_state(), sc.trajectory.at(plant.t_s)
        t0 = time.perf_counter()
        cmd, _ = ctrl.update(plant.t_s, x, ref)
        costs.append(time.perf_counter() - t0)
        plant.step(cmd.u, sc.control_period_us)
    return 1e6 * statistics.median(costs[n // 4:])


def loop_speed(scenario: str, controller: str, sim_s: float, batch: int) -> float:
    sc = load_scenario(scenario)
    rng = np.random.default_rng(0)
    x0 = sc.x0 if batch == 1 else sc.x0 + 1e-3 * rng.standard_normal((batch, sc.model.n_state))
    res = run_closed_loop(sc.make_plant(x0), make_controller(controller, sc.model.name),
                          sc.trajectory, sim_s, sc.control_period_us, scenario=sc.name)
    return res.sim_s * batch / res.wall_s


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim-s", type=float, default=2.0, help="simulated seconds per run")
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    rows = []
    for scenario, controller in CASES:
        sc = load_scenario(scenario)
        loop_speed(scenario, controller, 0.05, 1)  # compile (or load) the kernels of one
        loop_speed(scenario, controller, 0.01, args.batch)  # ... and of a batch this size
        cost = statistics.median(update_cost_us(scenario, controller) for _ in range(args.repeats))
        one = statistics.median(loop_speed(scenario, controller, args.sim_s, 1)
                                for _ in range(args.repeats))
        many = statistics.median(loop_speed(scenario, controller, args.sim_s / 10, args.batch)
                                 for _ in range(args.repeats))
        floor_one = statistics.median(plant_floor(scenario, args.sim_s, 1)
                                      for _ in range(args.repeats))
        floor_many = statistics.median(plant_floor(scenario, args.sim_s / 10, args.batch)
                                       for _ in range(args.repeats))
        rows.append({"scenario": scenario, "controller": controller,
                     "control_rate_hz": 1e6 / sc.control_period_us, "update_us": cost,
                     "one_sim_s_per_wall_s": one, "one_floor": floor_one,
                     "batch_heli_s_per_wall_s": many, "batch_floor": floor_many,
                     "batch": args.batch})
    print_table([("scenario", "scenario", "s"), ("controller", "controller", "s"),
                 ("control rate [Hz]", "control_rate_hz", ".0f"), ("update [us]", "update_us", ".0f"),
                 ("1 heli: sim-s / wall-s", "one_sim_s_per_wall_s", ".1f"),
                 ("floor (plant alone)", "one_floor", ".0f"),
                 (f"{args.batch} helis: heli-s / wall-s", "batch_heli_s_per_wall_s", ".0f"),
                 ("floor (plant alone)", "batch_floor", ".0f")], rows)
    write_json(args.json, rows)
    return rows


if __name__ == "__main__":
    main()
