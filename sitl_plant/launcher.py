"""``heli-sitl``: start the plant and the autopilot as two processes with one set of options.

    heli-sitl [-I N] [--lockstep | --speedup X (default 1)] [--free-running] [--state-log PATH]
              [--scenario NAME] [--controller NAME]
              [--identity generic|px4|ardupilot] [--seed S] [--control-rate-hz HZ]
              [--home LAT LON ALT]
              [--tlog PATH] [--signing-key-file PATH]

A scenario whose initial state is in the air (the papers' set-ups, e.g. ``ma2023_cave``) starts
the autopilot armed, holding that state (``--airborne-start``), since a disarmed helicopter would
fall before any ground station could arm it.

Prints the port table, forwards Ctrl-C / SIGTERM to both processes so that both stop cleanly,
and exits non-zero if either process dies (with which one and its exit code).
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time
from pathlib import Path

from autopilot.mavlink.ports import Ports

from .scenario import ScenarioError, load_scenario

DEFAULT_SCENARIO = {"six_dof": "sitl_six_dof", "flapping_attitude": "sitl_flapping"}


AIRBORNE_START_M = 0.5  # initial height above the ground plane that counts as a start in flight


def build_commands(args: argparse.Namespace, scenario_path: str, model: str,
                   airborne: bool = False) -> dict[str, list]:
    pacing = ["--lockstep"] if args.lockstep else ["--speedup", str(args.speedup)]
    plant = [sys.executable, "-m", "sitl_plant", "--scenario", scenario_path, "-I",
             str(args.instance), *pacing]
    if getattr(args, "free_running", False):
        plant.append("--free-running")
    if getattr(args, "state_log", None):
        plant += ["--state-log", args.state_log]
    if args.seed is not None:
        plant += ["--seed", str(args.seed)]
    rate = getattr(args, "control_rate_hz", None)  # None: both take the scenario's
    if rate is not None:
        plant += ["--control-rate-hz", str(rate)]
    if args.home:
        plant += ["--home", *map(str, args.home)]
    autopilot = [sys.executable, "-m", "autopilot", "-I", str(args.instance), "--model", model,
                 "--scenario-file", scenario_path, "--identity", args.identity]
    if not args.lockstep:
        autopilot += ["--speedup", str(args.speedup)]
    if airborne:
        autopilot.append("--airborne-start")
    if getattr(args, "wait_gcs", False):
        autopilot.append("--wait-gcs")
    if args.controller:
        autopilot += ["--controller", args.controller]
    if rate is not None:
        autopilot += ["--control-rate-hz", str(rate)]
    if args.home:
        autopilot += ["--home", *map(str, args.home)]
    for option in ("tlog", "signing_key_file"):
        if getattr(args, option, None):
            autopilot += [f"--{option.replace('_', '-')}", getattr(args, option)]
    return {"plant": plant, "autopilot": autopilot}


def _first_exit(procs: dict[str, subprocess.Popen]) -> tuple[str, int]:
    while True:
        for name, p in procs.items():
            rc = p.poll()
            if rc is not None:
                return name, rc
        time.sleep(0.1)


def _stop_all(procs: dict[str, subprocess.Popen], grace_s: float = 5.0) -> None:
    for p in procs.values():
        if p.poll() is None:
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs.values():
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="heli-sitl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-I", "--instance", type=int, default=0)
    pace = ap.add_mutually_exclusive_group()
    pace.add_argument("--lockstep", action="store_true",
                      help="lockstep: deterministic, as fast as the CPU allows")
    pace.add_argument("--speedup", type=float, default=1.0,
                      help="real time times this factor (default 1: real time); lockstep with a "
                           "pacer: a machine that cannot keep up slows the simulation, never "
                           "changes its physics")
    ap.add_argument("--free-running", action="store_true",
                    help="real time, hardware-like: each step on its deadline whether or not "
                         "the autopilot answered (a control delay, counted); off by default")
    ap.add_argument("--state-log", metavar="PATH",
                    help="the plant writes every state to PATH (sitl_plant/state_log.py)")
    ap.add_argument("--model", choices=sorted(DEFAULT_SCENARIO), default="six_dof",
                    help="model, when no --scenario is given (default six_dof)")
    ap.add_argument("--scenario", help="scenario name or TOML path (default: the model's "
                                       "ground-start SITL scenario)")
    ap.add_argument("--controller", help="controller name (default: the autopilot's for the model)")
    ap.add_argument("--identity", choices=("generic", "px4", "ardupilot"), default="generic")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--control-rate-hz", type=float,
                    help="control rate of both processes (default: the scenario's)")
    ap.add_argument("--home", type=float, nargs=3, metavar=("LAT", "LON", "ALT"))
    ap.add_argument("--tlog", help="the autopilot logs every GCS/API message to this .tlog")
    ap.add_argument("--wait-gcs", action="store_true",
                    help="simulated time starts when the first heartbeat is heard on the API "
                         "link (a script flying a scenario on its clock joins at t = 0)")
    ap.add_argument("--signing-key-file", help="MAVLink 2 signing key for the GCS/API links")
    args = ap.parse_args(argv)
    if args.free_running and args.lockstep:
        ap.error("--free-running is a real-time mode; it cannot go with --lockstep")
    try:
        ports = Ports(args.instance)
        sc = load_scenario(args.scenario or DEFAULT_SCENARIO[args.model])
    except (ScenarioError, ValueError) as exc:
        print(f"heli-sitl: {exc}", file=sys.stderr)
        return 2
    print(ports.table(), flush=True)
    airborne = float(sc.make_plant().vehicle_state().pos_ned_m[2]) < -AIRBORNE_START_M
    if airborne:
        print(f"heli-sitl: {sc.name} starts in flight: the autopilot arms at its first state",
              flush=True)
    commands = build_commands(args, str(Path(sc.source).resolve()), sc.model.name, airborne)
    procs: dict[str, subprocess.Popen] = {}
    stopping = {"signal": None}

    def forward(signum, _frame):
        stopping["signal"] = signum
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signum)

    signal.signal(signal.SIGINT, forward)
    signal.signal(signal.SIGTERM, forward)
    for name, cmd in commands.items():
        procs[name] = subprocess.Popen(cmd)
    try:
        name, rc = _first_exit(procs)
        code = 0
        if stopping["signal"] is None:
            print(f"heli-sitl: the {name} process exited with code {rc}; stopping the other",
                  file=sys.stderr)
            code = rc or 1
    finally:
        _stop_all(procs)
    return code


if __name__ == "__main__":
    sys.exit(main())
