"""``python -m sitl_plant``: run a scenario in-process (plant + controller, no sockets), print a
summary and write the run to an ``.npz`` file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from autopilot.control.registry import make_controller

from .closed_loop import ExitStatus, RunResult, run_closed_loop
from .progress import make_progress
from .scenario import ScenarioError, load_scenario, scenario_names


def summarise(result: RunResult, channels: list[str]) -> str:
    """A short text report: exit, speed, tracking error on the referenced channels over the
    last fifth of the run, and the constraint margins."""
    lines = [f"scenario {result.scenario}, controller {result.controller}, seed {result.seed}",
             f"exit: {result.exit.value}" + (f" ({result.message})" if result.message else ""),
             f"simulated {result.sim_s:.2f} s in {result.wall_s:.2f} s wall "
             f"({result.sim_s / max(result.wall_s, 1e-9):.1f}x real time)"]
    tail = slice(int(0.8 * len(result.t_s)), None)
    for name in channels:
        err = result.vehicle(name)[tail] - result.ref[tail, result.ref_names.index(name)]
        lines.append(f"  {name:10s} rms error over the last 20 %: {np.sqrt(np.mean(err**2)):.4f}")
    for name, m in result.constraint_margins().items():
        state = "VIOLATED for %.3f s" % m["violated_s"] if m["violated_s"] > 0 else "held"
        lines.append(f"  bound {name:10s} min margin {m['min_margin']:+.4f} at t = "
                     f"{m['at_s']:.2f} s: {state}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl_plant", description=__doc__)
    ap.add_argument("--scenario", default="ma2023_cave",
                    help="scenario name or TOML path (default: ma2023_cave)")
    ap.add_argument("--controller", help="controller name (default: the scenario's)")
    ap.add_argument("--duration-s", type=float, help="run length (default: the scenario's)")
    ap.add_argument("--seed", type=int, help="seed for random disturbances (default: the file's)")
    ap.add_argument("--out", default="out", help="directory for the .npz result (default: out)")
    ap.add_argument("--list", action="store_true", help="list the scenarios and exit")
    args = ap.parse_args(argv)
    if args.list:
        print("\n".join(scenario_names()))
        return 0
    try:
        sc = load_scenario(args.scenario, seed=args.seed)
        name = args.controller or sc.controller
        controller = make_controller(name, sc.model.name)
    except (ScenarioError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    duration_s = args.duration_s if args.duration_s is not None else sc.duration_s
    print(f"{sc.name}: {sc.description}")
    result = run_closed_loop(sc.make_plant(), controller, sc.trajectory, duration_s,
                             sc.control_period_us, scenario=sc.name, controller_name=name,
                             seed=sc.seed, progress=make_progress("simulating"))
    print(summarise(result, list(sc.trajectory.channels)))
    path = result.save_npz(Path(args.out) / f"{sc.name}_{name}.npz")
    print(f"wrote {path}")
    return 0 if result.exit is ExitStatus.COMPLETED else 1


if __name__ == "__main__":
    sys.exit(main())
