"""Plant alone: simulated seconds per wall second, one helicopter and a batch of 1000.

Each model steps under its hover-trim input and its paper scenario's disturbance, one call of
``Plant.step`` per control period (the substeps run inside the compiled kernel): at its paper
scenario's plant and control rates, and at 1 kHz plant / 250 Hz control (the SITL's default
control rate). Median of ``--repeats`` runs; compile time excluded.

    python benchmarks/plant_speed.py [--sim-s 20] [--repeats 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sitl_plant.scenario import load_scenario

try:
    from .report import print_table, write_json
except ImportError:  # run as a script
    from report import print_table, write_json

CASES = [  # scenario, plant step [us], control period [us] (None: the scenario's)
    ("cja2018_flapping", 200, None), ("cja2018_flapping", 1000, 4000),
    ("ma2023_cave", 1000, None)]


def _speed(scenario: str, plant_dt_us: int, period_us: int | None, batch: int,
           sim_s: float) -> float:
    sc = load_scenario(scenario)
    x0 = sc.x0 if batch == 1 else np.tile(sc.x0, (batch, 1))
    plant = sc.make_plant(x0)
    plant.plant_dt_us = plant_dt_us
    u = plant.u_applied.copy()
    period_us = period_us or sc.control_period_us
    plant.step(u, period_us)  # compile outside the timing
    n = int(sim_s * 1e6 / period_us)
    t0 = time.perf_counter()
    for _ in range(n):
        plant.step(u, period_us)
    wall = time.perf_counter() - t0
    return n * period_us * 1e-6 * batch / wall


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sim-s", type=float, default=20.0, help="simulated seconds per run (one helicopter)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    rows = []
    for scenario, dt_us, period_us in CASES:
        sc = load_scenario(scenario)
        period_us = period_us or sc.control_period_us
        one = statistics.median(_speed(scenario, dt_us, period_us, 1, args.sim_s)
                                for _ in range(args.repeats))
        many = statistics.median(_speed(scenario, dt_us, period_us, 1000, args.sim_s / 20)
                                 for _ in range(args.repeats))
        rows.append({"scenario": f"{scenario} ({sc.model.name})", "plant_rate_hz": 1e6 / dt_us,
                     "control_rate_hz": 1e6 / period_us, "one_sim_s_per_wall_s": one,
                     "batch1000_heli_s_per_wall_s": many})
    print_table([("scenario", "scenario", "s"), ("plant rate [Hz]", "plant_rate_hz", ".0f"),
                 ("control rate [Hz]", "control_rate_hz", ".0f"),
                 ("1 heli: sim-s / wall-s", "one_sim_s_per_wall_s", ".0f"),
                 ("1000 helis: heli-s / wall-s", "batch1000_heli_s_per_wall_s", ".0f")], rows)
    write_json(args.json, rows)
    return rows


if __name__ == "__main__":
    main()
