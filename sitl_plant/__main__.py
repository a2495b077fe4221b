"""``python -m sitl_plant``: the plant process of the SITL. It holds the true helicopter, serves
the HIL link on UDP 127.0.0.1:4560+N and steps in lockstep with the autopilot (default) or in
real time with a speed factor (lockstep with a pacer: each step still waits for the autopilot's
answer, so the physics is the same at any speed; a machine that cannot keep up slows the
simulation and says so). Stop it with Ctrl-C or SIGTERM; it prints a summary.

Exit codes: 0 stopped by a signal, 1 the plant diverged or its port is in use, 2 a bad option
or scenario. The in-process closed loop (no sockets) is ``python -m sitl_plant.closed_loop``.
"""

from __future__ import annotations

import argparse
import gc
import math
import sys

from autopilot.mavlink.ports import MAX_INSTANCE
from autopilot.snapshot import GeoOrigin

from .node import DEFAULT_HOME, LinkError, NodeError, NodeOptions, PlantNode, serve
from .scenario import ScenarioError, load_scenario

DEFAULT_SCENARIO = {"six_dof": "sitl_six_dof", "flapping_attitude": "sitl_flapping"}


def _instance(text: str) -> int:
    n = int(text)
    if not 0 <= n <= MAX_INSTANCE:
        raise argparse.ArgumentTypeError(f"instance must be 0..{MAX_INSTANCE}, got {n}")
    return n


def _positive(text: str) -> float:
    x = float(text)
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return x


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m sitl_plant", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", help="scenario name or TOML path (default: sitl_six_dof, or "
                    "sitl_flapping with --model flapping_attitude); it implies the model")
    ap.add_argument("--model", choices=sorted(DEFAULT_SCENARIO),
                    help="the model; only picks the default scenario, and must match --scenario")
    ap.add_argument("--seed", type=int, help="seed of the random disturbances (default: the "
                    "scenario's)")
    ap.add_argument("--home", nargs=3, type=float, metavar=("LAT", "LON", "ALT"),
                    default=[DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg, DEFAULT_HOME.alt_amsl_m],
                    help="home: latitude, longitude [deg], altitude AMSL [m] of the NED origin "
                    "(default: %(default)s)")
    ap.add_argument("-I", "--instance", type=_instance, default=0,
                    help="instance N: HIL link on UDP 4560+N, system id N+1 (default 0)")
    pace = ap.add_mutually_exclusive_group()
    pace.add_argument("--lockstep", action="store_true",
                      help="step only when the autopilot answered the last state (default)")
    pace.add_argument("--speedup", type=_positive, metavar="X",
                      help="real time: simulated time runs at X times wall time")
    ap.add_argument("--free-running", action="store_true",
                    help="with --speedup: hardware-like timing, each step on its deadline with "
                    "the newest command, answered or not (steps with a held command are counted "
                    "as control delay); off by default")
    ap.add_argument("--state-log", metavar="PATH",
                    help="write every state (time, model state, applied inputs) to PATH "
                    "(format: sitl_plant/state_log.py)")
    ap.add_argument("--control-rate-hz", type=_positive,
                    help="HIL exchange rate: one state and one answer per period (default: the "
                    "scenario's control_rate_hz)")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    name = args.scenario or DEFAULT_SCENARIO[args.model or "six_dof"]
    lat, lon, alt = args.home
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        print(f"error: --home {lat} {lon} {alt}: latitude must be in -90..90, longitude in "
              f"-180..180, altitude finite", file=sys.stderr)
        return 2
    try:
        sc = load_scenario(name, seed=args.seed)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.model and args.model != sc.model.name:
        print(f"error: --model {args.model} does not match scenario {sc.name}, whose model is "
              f"{sc.model.name}", file=sys.stderr)
        return 2
    if args.free_running and args.speedup is None:
        print("error: --free-running is a real-time mode: give --speedup X with it",
              file=sys.stderr)
        return 2
    opts = NodeOptions(scenario=name, seed=args.seed, home=GeoOrigin(lat, lon, alt),
                       instance=args.instance, speedup=args.speedup,
                       free_running=args.free_running,
                       control_rate_hz=args.control_rate_hz or sc.control_rate_hz,
                       state_log=args.state_log)
    try:
        node = PlantNode(opts, scenario=sc)
    except NodeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, LinkError) else 2
    # everything built so far (modules, compiled kernels, the model) lives for the whole run:
    # out of the collector's reach, so no collection in flight walks it (a full one took
    # 30-70 ms, several real-time steps)
    gc.collect()
    gc.freeze()
    return serve(node)


if __name__ == "__main__":
    sys.exit(main())
