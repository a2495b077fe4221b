"""Start-up: how soon a ground station hears ``heli-sitl``, how long ``heli-sitl --help`` takes,
and each process's resident memory, each beside a floor measured in the same run (this
machine's absolute times move 3-5x from day to day: the ratios are the figures to compare).

* first HEARTBEAT: ``heli-sitl -I N --lockstep`` (the README's lockstep command) started as a
  process, with a socket already bound where a ground station listens for this instance
  (``udpin:0.0.0.0:14540+N``, the API link MAVSDK uses; the GCS link's 14550 is shared by
  every vehicle on the machine, so a benchmark does not take it): wall time from the spawn to
  the first HEARTBEAT of component 1 (``system_status`` BOOT while the autopilot loads,
  ``autopilot/boot.py``), and to the first with STANDBY (ready: controller loaded, its kernels
  from the disk cache; a first run after a source change compiles them and is not counted:
  one warm-up launch comes first);
* ``heli-sitl --help``: wall time of the console script, and its peak memory;
* memory: VmRSS and VmHWM of the launcher, the plant and the autopilot
  (``/proc/<pid>/status``), read ``--settle-s`` after STANDBY, on the ground in lockstep;
* floors, each the median of the same number of runs: ``python -c pass`` (the interpreter),
  ``import numpy``, the MAVLink dialect (``from pymavlink.dialects.v20 import common``), and a
  process that loads one trivial numba kernel from numba's own disk cache (what any process
  running a compiled kernel pays: the wall time and memory floor of the plant and the
  autopilot).

    python -m benchmarks.startup_speed [--repeats 5] [--instance 37] [--json f]
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.codec import make_codec, parse
from autopilot.mavlink.ports import Ports
from sitl_plant.launcher import stop_process

try:
    from .procmem import memory_mb, sitl_children_mb
    from .report import print_table, write_json
except ImportError:  # run as a script
    from procmem import memory_mb, sitl_children_mb
    from report import print_table, write_json

CACHED_KERNEL = """from numba import njit
@njit(cache=True)
def one_more(x):
    return x + 1
one_more(1)
"""
FLOORS = {  # name -> python -c code
    "python -c pass": "pass",
    "import numpy": "import numpy",
    "import the MAVLink dialect": "from pymavlink.dialects.v20 import common",
}


def _heli_sitl() -> list[str]:
    """The console script beside this interpreter (what a user runs), else the module."""
    script = Path(sys.executable).with_name("heli-sitl")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "sitl_plant.launcher"]


_MEASURE = """import os, subprocess, sys, time
t0 = time.perf_counter()
p = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
_, status, usage = os.wait4(p.pid, 0)
print(time.perf_counter() - t0, usage.ru_maxrss, os.waitstatus_to_exitcode(status))
"""
"""Runs a command and prints its wall time, peak memory [KB] and exit code. A child's peak
(``ru_maxrss``) includes the memory of the process that spawned it, up to its ``exec``: this
small interpreter spawns it, not the benchmark (hundreds of MB with numba loaded), so every
figure is exact above this interpreter's own 10-12 MB."""


def _run_once(cmd: list[str], env: dict | None = None) -> tuple[float, float]:
    """Wall seconds and peak resident memory [MB] of one run of ``cmd`` (its output dropped)."""
    out = subprocess.run([sys.executable, "-c", _MEASURE, *cmd], capture_output=True,
                         text=True, env=env, check=True)
    wall, maxrss_kb, code = out.stdout.split()
    if int(code) != 0:
        raise RuntimeError(f"{cmd} exited with {code}")
    return float(wall), int(maxrss_kb) / 1024.0


def _median_run(cmd: list[str], repeats: int, env: dict | None = None) -> dict:
    runs = [_run_once(cmd, env) for _ in range(repeats)]
    return {"wall_s": statistics.median(r[0] for r in runs),
            "peak_mb": statistics.median(r[1] for r in runs)}


def floors(repeats: int, tmp: Path) -> dict[str, dict]:
    """The floors of the module docstring, each the median of ``repeats`` runs."""
    out = {name: _median_run([sys.executable, "-c", code], repeats)
           for name, code in FLOORS.items()}
    kernel = tmp / "cached_kernel.py"
    kernel.write_text(CACHED_KERNEL)
    _run_once([sys.executable, str(kernel)])  # compiles and fills the cache
    out["a cached numba kernel"] = _median_run([sys.executable, str(kernel)], repeats)
    return out


def launch_once(instance: int, settle_s: float, timeout_s: float, state_dir: Path) -> dict:
    """One ``heli-sitl -I instance --lockstep``: seconds to the first HEARTBEAT and to the
    first STANDBY one, then every process's memory ``settle_s`` later."""
    ports = Ports(instance)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", ports.api_remote))  # before the spawn, as a listening GCS
    sock.settimeout(0.02)
    codec = make_codec(255, 190)
    env = dict(os.environ, HELI_SITL_STATE=str(state_dir), MAVLINK20="1")
    t0 = time.monotonic()
    proc = subprocess.Popen([*_heli_sitl(), "-I", str(instance), "--lockstep"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    first = ready = None
    try:
        while ready is None:
            now = time.monotonic()
            if now - t0 > timeout_s or proc.poll() is not None:
                raise RuntimeError(f"heli-sitl -I {instance}: no STANDBY heartbeat within "
                                   f"{now - t0:.0f} s (exit code {proc.poll()})")
            try:
                data = sock.recv(4096)
            except socket.timeout:
                continue
            seen = time.monotonic() - t0
            for msg in parse(codec, data)[0]:
                if msg.get_type() != "HEARTBEAT" or msg.get_srcComponent() != 1:
                    continue
                first = seen if first is None else first
                if msg.system_status == d.MAV_STATE_STANDBY:
                    ready = seen
        time.sleep(settle_s)
        mem = {"launcher": memory_mb(proc.pid), **sitl_children_mb(proc.pid)}
    finally:
        sock.close()
        stop_process(proc, grace_s=30.0)
    return {"first_heartbeat_s": first, "standby_s": ready, "memory_mb": mem}


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--instance", type=int, default=37)  # below the tests' 40-99
    ap.add_argument("--settle-s", type=float, default=3.0)
    ap.add_argument("--timeout-s", type=float, default=300.0)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    if not Ports(args.instance).free():
        raise SystemExit(f"instance {args.instance}: its UDP ports are in use; pick another "
                         f"with --instance")
    with tempfile.TemporaryDirectory(prefix="heli-startup-") as tmp:
        tmp = Path(tmp)
        launch_once(args.instance, 0.0, args.timeout_s, tmp)  # warm-up: kernels in the cache
        launches = [launch_once(args.instance, args.settle_s, args.timeout_s, tmp)
                    for _ in range(args.repeats)]
        helps = _median_run([*_heli_sitl(), "--help"], args.repeats)
        floor = floors(args.repeats, tmp)
    med = lambda key: statistics.median(r[key] for r in launches)  # noqa: E731
    mem = {name: {k: statistics.median(r["memory_mb"][name][k] for r in launches)
                  for k in ("rss", "hwm")}
           for name in ("launcher", "plant", "autopilot")}
    py, kernel = floor["python -c pass"], floor["a cached numba kernel"]
    rows = [
        {"what": "first HEARTBEAT after heli-sitl --lockstep starts", "s": med("first_heartbeat_s"),
         "mb": float("nan"), "floor": "python -c pass", "floor_s": py["wall_s"]},
        {"what": "first STANDBY HEARTBEAT (ready)", "s": med("standby_s"), "mb": float("nan"),
         "floor": "a cached numba kernel", "floor_s": kernel["wall_s"]},
        {"what": "heli-sitl --help", "s": helps["wall_s"], "mb": helps["peak_mb"],
         "floor": "python -c pass", "floor_s": py["wall_s"]},
    ]
    for name, f in floor.items():
        rows.append({"what": f"floor: {name}", "s": f["wall_s"], "mb": f["peak_mb"],
                     "floor": "python -c pass", "floor_s": py["wall_s"]})
    for row in rows:
        row["over_floor"] = row["s"] / row["floor_s"]
    print(f"start-up, median of {args.repeats} launches (instance {args.instance}, one warm-up "
          f"launch first; machine load {os.getloadavg()[0]:.1f})")
    print_table([("what", "what", "s"), ("wall s", "s", ".3f"), ("peak MB", "mb", ".0f"),
                 ("floor", "floor", "s"), ("floor s", "floor_s", ".3f"),
                 ("/ floor", "over_floor", ".1f")], rows)
    mem_rows = [{"process": name, "rss": m["rss"], "hwm": m["hwm"],
                 "floor": "a cached numba kernel" if name != "launcher" else "python -c pass",
                 "floor_mb": (kernel if name != "launcher" else py)["peak_mb"]}
                for name, m in mem.items()]
    print(f"\nresident memory {args.settle_s:g} s after STANDBY (VmRSS, VmHWM; floor: peak of "
          f"the floor process)")
    print_table([("process", "process", "s"), ("VmRSS MB", "rss", ".0f"),
                 ("VmHWM MB", "hwm", ".0f"), ("floor", "floor", "s"),
                 ("floor MB", "floor_mb", ".0f")], mem_rows)
    out = rows + [{"what": f"memory {r['process']}", **r} for r in mem_rows]
    write_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
