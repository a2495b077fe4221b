"""Real time under load: the SITL at x1 and x5, on a quiet machine and with two CPU-bound busy
loops beside it (as many as this machine has cores), against a lockstep run of the same
scenario.

For each case: the real-time factor achieved and the step lateness p50/p99 (the plant's own
summary: each state's release minus its deadline), beside the machine's floor measured at the
same time under the same load (the plant's pacer in another process, waiting on the same
deadlines with nothing to do), and the largest difference of any state variable from the
lockstep run over the common simulated window (real time is lockstep with a pacer: it must be
0). The scenario is the 2023 cave (in flight from t = 0, no ground command at all), read from
the plant's state log (``--state-log``).

    python -m benchmarks.realtime_load [--sim-s 20] [--json f]
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sitl_plant.state_log import read_state_log

from .report import print_table, write_json
from .sitl_speed import _start_deadline_floor

SCENARIO = "ma2023_cave"
INSTANCE = 39  # one instance at a time, below the tests' 40-99
BUSY = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n"


def _run(mode: list[str], sim_s: float, work: Path, tag: str, floor_s: float | None = None,
         floor_period_s: float = 0.004):
    """One SITL run until its state log reaches ``sim_s``; (states, plant summary, floor)."""
    log = work / f"{tag}.states"
    env = dict(os.environ, HELI_SITL_STATE=str(work / "state"), MAVLINK20="1")
    out = open(work / f"{tag}.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "sitl_plant.launcher", "-I", str(INSTANCE),
                             *mode, "--scenario", SCENARIO, "--state-log", str(log)],
                            stdout=out, stderr=subprocess.STDOUT, env=env)
    floor = None
    try:
        deadline = time.monotonic() + 120.0 + 10.0 * sim_s
        while time.monotonic() < deadline:
            rows = read_state_log(log)[1] if log.exists() and log.stat().st_size else []
            if floor is None and len(rows) and floor_s:
                # measured while the SITL runs, on its deadlines (the cave's 250 Hz / speed)
                floor = _start_deadline_floor(floor_s, floor_period_s)
            if len(rows) and rows[-1, 0] >= sim_s * 1e6:
                break
            if proc.poll() is not None:
                raise RuntimeError(f"the SITL exited; see {work / (tag + '.log')}")
            time.sleep(0.1)
        else:
            raise RuntimeError(f"{tag}: the state log did not reach {sim_s} s")
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
        out.close()
    text = (work / f"{tag}.log").read_text()
    floor_text = floor.communicate(timeout=120)[0] if floor is not None else ""
    return read_state_log(log)[1], text, floor_text


def _figure(pattern: str, text: str, i: int = 1) -> float:
    m = re.search(pattern, text)
    return float(m.group(i)) if m else float("nan")


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim-s", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        ref, _, _ = _run(["--lockstep"], args.sim_s, work, "lockstep")
        for loaded in (False, True):
            for speed in (1.0, 5.0):
                tag = f"x{speed:g}-{'loaded' if loaded else 'quiet'}"
                wall_s = args.sim_s / speed
                busy = [subprocess.Popen([sys.executable, "-c", BUSY.format(s=wall_s + 60.0)])
                        for _ in range(2 if loaded else 0)]
                try:
                    states, text, floor = _run(["--speedup", f"{speed:g}"], args.sim_s, work,
                                               tag, floor_s=min(wall_s, 30.0),
                                               floor_period_s=0.004 / speed)
                finally:
                    for p in busy:
                        p.kill()
                        p.wait()
                n = min(len(states), len(ref))
                same_t = np.array_equal(states[:n, 0], ref[:n, 0])
                diff = float(np.abs(states[:n] - ref[:n]).max()) if same_t else float("inf")
                lat = r"step lateness p50 ([\d.]+) ms, p99 ([\d.]+) ms"
                rows.append({
                    "case": f"real time x{speed:g}, {'two busy loops' if loaded else 'quiet'}",
                    "speedup": speed, "achieved": _figure(r"achieved x([\d.]+)", text),
                    "kept_up": "kept up" in text,
                    "lateness_p50_ms": _figure(lat, text), "lateness_p99_ms": _figure(lat, text, 2),
                    "floor_p50_ms": _figure(r"lateness p50 ([\d.]+)", floor),
                    "floor_p99_ms": _figure(r"p99 ([\d.]+)", floor),
                    "max_diff_vs_lockstep": diff, "compared_states": n})
    print_table([("case", "case", "s"), ("achieved factor", "achieved", ".2f"),
                 ("lateness p50 [ms]", "lateness_p50_ms", ".3f"),
                 ("p99 [ms]", "lateness_p99_ms", ".2f"),
                 ("floor p50 [ms]", "floor_p50_ms", ".3f"), ("floor p99 [ms]", "floor_p99_ms", ".2f"),
                 ("max |state - lockstep|", "max_diff_vs_lockstep", ".3g"),
                 ("states compared", "compared_states", "d")], rows)
    print(f"\n{SCENARIO}, {args.sim_s:g} s of simulated time per run; the floor is the plant's "
          f"pacer alone in another process on the same deadlines, at the same time")
    write_json(args.json, rows)
    return rows


if __name__ == "__main__":
    main()
