"""The papers' scenarios through the lockstep SITL: real-time factors, and the wall time of the
whole ``figures --via-sitl`` sweep.

For the 2018 scenario (``ppc_nn`` at its 1 kHz) and the 2023 cave (``safe_sodo`` at 250 Hz):

* lockstep alone: ``heli-sitl --lockstep --scenario S`` (in flight from its first state, the
  default telemetry rates), simulated seconds per wall second over ``--seconds`` of wall time,
  read from SYSTEM_TIME at both ends of the window by a client on the API link;
* the experiment: ``heli-sitl --lockstep --wait-gcs`` and ``run_experiment`` (what ``heli-gcs
  fly-scenario`` does: the reference streamed ahead, every recorded message at the control
  rate, a third process decoding them), simulated seconds per wall second from the clock's
  start to the last recorded instant, over ``--experiment-s`` of simulated time; and how many
  ticks waited for the stream (the autopilot's summary).

``--sweep`` also times ``python -m sitl_plant.figures --paper all --via-sitl`` (every run of both
papers, full length, in-process and through the SITL) end to end.

    python -m benchmarks.via_sitl_speed [--seconds 10] [--experiment-s 10] [--sweep] [--json F]

A benchmark, not a test: it asserts nothing, and the numbers depend on what else the machine
runs (each process is one Python thread of work: plant, autopilot, and the recording client).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gcs_tools.client import Vehicle
from gcs_tools.link import instance_url
from gcs_tools.scenario_flight import load_reference, run_experiment
from sitl_plant.figures import PAPERS
from sitl_plant.launcher import stop_process
from sitl_plant.via_sitl import free_instance

try:
    from .report import print_table, write_json
except ImportError:  # run as a script
    from report import print_table, write_json

CASES = [("2018", "cja2018_flapping", "ppc_nn"), ("2023", "ma2023_cave", "safe_sodo")]


def _launch(n: int, state: str, *args: str) -> tuple[subprocess.Popen, Path]:
    log = Path(state) / f"sitl-{n}.log"
    proc = subprocess.Popen([sys.executable, "-m", "sitl_plant.launcher", "-I", str(n),
                             "--lockstep", *args], stdout=open(log, "w"),
                            stderr=subprocess.STDOUT, env=dict(os.environ, HELI_SITL_STATE=state))
    return proc, log


def lockstep_rtf(scenario: str, controller: str, seconds: float) -> float:
    n = free_instance()
    with tempfile.TemporaryDirectory() as state:
        proc, _ = _launch(n, state, "--scenario", scenario, "--controller", controller)
        try:
            with Vehicle.connect(instance_url(n, "api", "udpout"), timeout_s=120) as v:
                v.wait_message("SYSTEM_TIME", timeout_s=60)
                time.sleep(1.0)  # past the start-up
                t0, w0 = v.wait_message("SYSTEM_TIME").time_boot_ms, time.monotonic()
                time.sleep(seconds)
                t1, w1 = v.wait_message("SYSTEM_TIME").time_boot_ms, time.monotonic()
            return (t1 - t0) * 1e-3 / (w1 - w0)
        finally:
            stop_process(proc, grace_s=20.0)


def experiment(paper: str, scenario: str, controller: str, sim_s: float) -> dict:
    n = free_instance()
    with tempfile.TemporaryDirectory() as state:
        proc, log = _launch(n, state, "--wait-gcs", "--scenario", scenario, "--controller",
                            controller)
        try:
            with Vehicle.connect(instance_url(n, "api", "udpout"), timeout_s=120,
                                 quiet=True) as v:
                res = run_experiment(v, load_reference(scenario), duration_s=sim_s,
                                     messages=PAPERS[paper].recorded or ())
        finally:
            stop_process(proc, grace_s=20.0)
        text = log.read_text()
    waits = re.search(r"ticks that waited for the reference stream (\d+)", text)
    return {"rtf": res.realtime_factor, "wall_s": res.wall_s, "instants": res.instants,
            "waits": int(waits.group(1)) if waits else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="lockstep window [s wall]")
    ap.add_argument("--experiment-s", type=float, default=10.0, help="experiment [s sim]")
    ap.add_argument("--sweep", action="store_true", help="also time figures --via-sitl")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    rows, out = [], {}
    for paper, scenario, controller in CASES:
        rate = 1e6 / load_reference(scenario).control_period_us
        alone = lockstep_rtf(scenario, controller, args.seconds)
        exp = experiment(paper, scenario, controller, args.experiment_s)
        out[scenario] = {"controller": controller, "rate_hz": rate, "lockstep_rtf": alone,
                         "experiment": exp}
        rows.append({"scenario": scenario, "controller": controller, "rate_hz": rate,
                     "alone": alone, "exp": exp["rtf"], "wall": exp["wall_s"],
                     "waits": exp["waits"] if exp["waits"] is not None else -1})
    print_table([("scenario", "scenario", "s"), ("controller", "controller", "s"),
                 ("rate [Hz]", "rate_hz", ".0f"), ("lockstep alone [x]", "alone", ".2f"),
                 ("experiment, recorded [x]", "exp", ".2f"),
                 (f"experiment wall for {args.experiment_s:g} s [s]", "wall", ".1f"),
                 ("ticks that waited", "waits", "d")], rows)
    if args.sweep:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.monotonic()
            code = subprocess.call([sys.executable, "-m", "sitl_plant.figures", "--paper", "all",
                                    "--via-sitl", "--out", tmp], stdout=subprocess.DEVNULL)
            out["figures_via_sitl"] = {"wall_s": time.monotonic() - t0, "exit": code}
        print(f"python -m sitl_plant.figures --paper all --via-sitl: "
              f"{out['figures_via_sitl']['wall_s']:.0f} s wall (exit {code})")
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
