"""``heli-sitl``: start the plant and the autopilot as two processes with one set of options.

    heli-sitl [-I N] [--count K] [--lockstep | --speedup X (default 1)] [--free-running]
              [--state-log PATH] [--scenario NAME] [--controller NAME]
              [--identity generic|px4|ardupilot] [--seed S] [--control-rate-hz HZ]
              [--home LAT LON ALT] [--auto-offset-line BEARING,DISTANCE]
              [--tlog PATH] [--signing-key-file PATH]

A scenario that starts in flight (the papers' set-ups, ``Scenario.starts_in_flight``) starts
the autopilot armed, holding that state (``--airborne-start``), since a disarmed helicopter would
fall before any ground station could arm it.

Prints the port table, forwards Ctrl-C / SIGTERM to both processes so that both stop cleanly,
and exits non-zero if either process dies (with which one and its exit code).

Several vehicles (as ArduPilot's ``sim_vehicle.py --count`` and PX4's
``sitl_multiple_run.sh``): ``--count K`` runs instances N .. N+K-1 (``-I N`` is the first),
each a plant and an autopilot with its own ports and system id (``autopilot/mavlink/ports.py``),
every other option applying to each; one port table for all; each process's output lines
prefixed ``[I<n>]``; Ctrl-C stops them all and each prints its summary; one process dying
stops them all. Per-instance files: a ``{instance}`` in the ``--state-log`` / ``--tlog`` path is
replaced by the instance number, else ``-I<n>`` goes before the suffix (``flight.states`` ->
``flight-I3.states``). ``--auto-offset-line 90,10`` (ArduPilot's option) puts instance k's home
10*k m from the first's along bearing 90 deg; without it they share one home.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

# only light modules here: ``heli-sitl --help`` and the spawn of the two processes wait for
# nothing else (numpy, the models and numba are the processes' own; the launcher loads them
# only for the few options and scenario files that need them)
from autopilot.mavlink.conventions import IDENTITIES
from autopilot.mavlink.ports import instances, table_of
from autopilot.mavlink.scenario_file import (ScenarioError, ScenarioFile, find_scenario,
                                             read_scenario_file)

DEFAULT_SCENARIO = {"six_dof": "sitl_six_dof", "flapping_attitude": "sitl_flapping"}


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


def instance_path(path: str, instance: int, count: int) -> str:
    """Instance ``instance``'s copy of a file option (see the module docstring)."""
    if "{instance}" in path:
        return path.replace("{instance}", str(instance))
    if count == 1:
        return path
    p = Path(path)
    return str(p.with_name(f"{p.stem}-I{instance}{p.suffix}"))


def parse_offset_line(text: str) -> tuple[float, float]:
    """``BEARING,DISTANCE`` [deg, m] of ``--auto-offset-line``; ValueError in words."""
    m = re.fullmatch(r"\s*([-+0-9.eE]+)\s*,\s*([-+0-9.eE]+)\s*", text)
    try:
        bearing, dist = (float(m.group(1)), float(m.group(2))) if m else (math.nan, math.nan)
    except ValueError:
        bearing = dist = math.nan
    if not (math.isfinite(bearing) and math.isfinite(dist) and dist >= 0.0):
        raise ValueError(f"--auto-offset-line {text!r}: expected BEARING,DISTANCE in degrees "
                         f"and metres (distance >= 0), e.g. 90,10")
    return bearing, dist


def offset_home(home: tuple[float, float, float], bearing_deg: float, dist_m: float
                ) -> list[float]:
    """``home`` moved ``dist_m`` along ``bearing_deg`` (same altitude)."""
    import numpy as np

    from autopilot.mavlink.frames import geodetic_from_ned

    b = math.radians(bearing_deg)
    lat, lon, _ = geodetic_from_ned(np.array([dist_m * math.cos(b), dist_m * math.sin(b), 0.0]),
                                    *home)
    return [float(lat), float(lon), float(home[2])]


def instance_args(args: argparse.Namespace, k: int, count: int,
                  offset: tuple[float, float] | None) -> argparse.Namespace:
    """The options of the k-th instance of ``--count`` (k = 0 is ``-I``'s)."""
    one = argparse.Namespace(**vars(args))
    one.instance = args.instance + k
    for option in ("state_log", "tlog"):
        if getattr(args, option, None):
            setattr(one, option, instance_path(getattr(args, option), one.instance, count))
    if offset is not None:
        from .node import DEFAULT_HOME

        base = tuple(args.home) if args.home else (DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg,
                                                   DEFAULT_HOME.alt_amsl_m)
        one.home = offset_home(base, offset[0], k * offset[1])
    return one


def starts_in_flight(sf: ScenarioFile) -> bool:
    """``Scenario.starts_in_flight`` of the file: what it says (``[scenario] start``), read
    without the models; a file that does not say is loaded whole, since then its initial
    height decides and that needs the model (numba: about a second more)."""
    if sf.start is not None:
        return sf.start == "in_flight"
    from .scenario import load_scenario

    return load_scenario(sf.source).starts_in_flight


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGINT,
                 grace_s: float = 15.0) -> None:
    """Stop ``proc`` as a user does: ``sig`` (Ctrl-C by default: a launcher then stops its
    processes and prints their summaries), then a kill if it has not exited within
    ``grace_s``. Nothing if it has exited already."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _first_exit(procs: dict) -> tuple:
    while True:
        for name, p in procs.items():
            rc = p.poll()
            if rc is not None:
                return name, rc
        time.sleep(0.1)


def _stop_all(procs: dict, grace_s: float = 5.0) -> None:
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


_OUT_LOCK = threading.Lock()


def _relay(stream, prefix: str, out) -> None:
    """Copy a child's output to ``out``, each line prefixed (several instances at once)."""
    for line in stream:
        with _OUT_LOCK:
            out.write(prefix + line)
            out.flush()
    stream.close()


def _start(cmd: list, prefix: str | None, relays: list) -> subprocess.Popen:
    """One child process; with a ``prefix`` its output is relayed line by line."""
    if prefix is None:
        return subprocess.Popen(cmd)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            bufsize=1, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    for stream, out in ((proc.stdout, sys.stdout), (proc.stderr, sys.stderr)):
        t = threading.Thread(target=_relay, args=(stream, prefix, out), daemon=True)
        t.start()
        relays.append(t)
    return proc


def parser() -> argparse.ArgumentParser:
    """heli-sitl's options (each forwarded to the process it concerns, ``build_commands``)."""
    ap = argparse.ArgumentParser(prog="heli-sitl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-I", "--instance", type=int, default=0,
                    help="instance N: system id N+1, ports +N (the first one with --count)")
    ap.add_argument("--count", type=int, default=1, metavar="K",
                    help="run K vehicles, instances N .. N+K-1, each with its own ports and "
                         "system id (default 1)")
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
                    help="the plant writes every state to PATH (sitl_plant/state_log.py; with "
                         "--count, one file per instance)")
    ap.add_argument("--model", choices=sorted(DEFAULT_SCENARIO), default="six_dof",
                    help="model, when no --scenario is given (default six_dof)")
    ap.add_argument("--scenario", help="scenario name or TOML path (default: the model's "
                                       "ground-start SITL scenario)")
    ap.add_argument("--controller", help="controller name (default: the autopilot's for the model)")
    ap.add_argument("--identity", choices=IDENTITIES, default="generic")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--control-rate-hz", type=float,
                    help="control rate of both processes (default: the scenario's)")
    ap.add_argument("--home", type=float, nargs=3, metavar=("LAT", "LON", "ALT"))
    ap.add_argument("--auto-offset-line", metavar="BEARING,DISTANCE",
                    help="with --count: instance k's home k*DISTANCE m from the first's along "
                         "BEARING deg (as ArduPilot's sim_vehicle.py)")
    ap.add_argument("--tlog", help="the autopilot logs every GCS/API message to this .tlog "
                                   "(with --count, one file per instance)")
    ap.add_argument("--wait-gcs", action="store_true",
                    help="simulated time starts when the first heartbeat is heard on the API "
                         "link (a script flying a scenario on its clock joins at t = 0)")
    ap.add_argument("--signing-key-file", help="MAVLink 2 signing key for the GCS/API links")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    if args.free_running and args.lockstep:
        ap.error("--free-running is a real-time mode; it cannot go with --lockstep")
    try:
        group = instances(args.instance, args.count)
        offset = (parse_offset_line(args.auto_offset_line) if args.auto_offset_line
                  else None)
        # the parts every process reads, checked here; the plant checks its own ([plant],
        # disturbances) and a mistake there stops both with the plant's message
        scenario = args.scenario or DEFAULT_SCENARIO[args.model]
        sf = read_scenario_file(find_scenario(scenario))
        airborne = starts_in_flight(sf)  # the plant's rule too (Scenario.starts_in_flight)
    except (ScenarioError, ValueError) as exc:
        print(f"heli-sitl: {exc}", file=sys.stderr)
        return 2
    print(group[0].table() if args.count == 1 else table_of(group), flush=True)
    if airborne:
        print(f"heli-sitl: {sf.name} starts in flight: the autopilot arms at its first state",
              flush=True)
    path = str(Path(sf.source).resolve())
    several = args.count > 1
    commands = {}
    for k, ports in enumerate(group):
        one = instance_args(args, k, args.count, offset)
        for name, cmd in build_commands(one, path, sf.model, airborne).items():
            if name == "autopilot":
                cmd.append("--no-port-table")  # the table above is the one
            commands[(ports.instance, name)] = cmd
    procs: dict[tuple[int, str], subprocess.Popen] = {}
    relays: list[threading.Thread] = []
    stopping = {"signal": None}

    def forward(signum, _frame):
        stopping["signal"] = signum
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signum)

    signal.signal(signal.SIGINT, forward)
    signal.signal(signal.SIGTERM, forward)
    for (n, name), cmd in commands.items():
        procs[(n, name)] = _start(cmd, f"[I{n}] " if several else None, relays)
    try:
        (n, name), rc = _first_exit(procs)
        code = 0
        if stopping["signal"] is None:
            who = f"instance {n}: the {name} process" if several else f"the {name} process"
            print(f"heli-sitl: {who} exited with code {rc}; stopping the "
                  f"{'others' if several else 'other'}", file=sys.stderr)
            code = rc or 1
    finally:
        _stop_all(procs, grace_s=5.0 * args.count)  # each prints its summary first
        for t in relays:
            t.join(timeout=5.0)
    return code


if __name__ == "__main__":
    sys.exit(main())
