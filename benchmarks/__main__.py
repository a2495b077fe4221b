"""``python -m benchmarks``: run every benchmark and write one JSON file and a Markdown report.

    python -m benchmarks [--quick] [--only NAME ...] [--out benchmarks/results]

``--quick`` shortens every run (under a minute: a regression guard, not a measurement to quote
for targets). Figures are medians of repeated runs; each benchmark's docstring says what it
measures. Not a test: nothing here asserts.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import platform
import sys
import time
from pathlib import Path

from . import (bridge_speed, campaign_speed, closed_loop_speed, plant_speed, realtime_load,
               sitl_speed, startup_speed)
from .report import print_table

SUITE = {  # name -> (module, full arguments, quick arguments)
    "startup": (startup_speed, ["--repeats", "5"], ["--repeats", "1"]),
    "plant": (plant_speed, ["--sim-s", "20", "--repeats", "3"], ["--sim-s", "2", "--repeats", "1"]),
    "closed_loop": (closed_loop_speed, ["--sim-s", "2", "--repeats", "3"],
                    ["--sim-s", "0.5", "--repeats", "1", "--batch", "100"]),
    "sitl": (sitl_speed, ["--seconds", "10", "--realtime-s", "60"],
             ["--seconds", "2", "--realtime-s", "5", "--cases", "1", "--repeats", "1",
              "--idle-s", "3", "--no-flight"]),
    "realtime_load": (realtime_load, ["--sim-s", "20"], ["--sim-s", "3"]),
    "bridge": (bridge_speed, ["--sim-s", "60", "--repeats", "3"], ["--sim-s", "10", "--repeats", "1"]),
    "campaign": (campaign_speed, ["--samples", "128", "--horizon-s", "20"],
                 ["--samples", "16", "--horizon-s", "2", "--chunk-size", "8"]),
}


def targets(runs: dict[str, list[dict]]) -> list[dict]:
    """The performance targets of the project against this run's figures."""
    out = []

    def check(what, value, goal, ok, unit=""):
        out.append({"target": what, "measured": f"{value:.3g}{unit}", "goal": goal,
                    "met": bool(ok), "verdict": "met" if ok else "MISSED"})

    issue17 = ("lockstep six_dof safe_sodo", "lockstep flapping_attitude ppc_nn "
               "(cja2018_flapping)", "lockstep scripted flight six_dof safe_sodo")
    for row in runs.get("sitl", []):
        if row["case"] == "lockstep six_dof safe_sodo":
            check("lockstep six_dof safe_sodo: real-time factor", row["rtf"], ">= 20",
                  row["rtf"] >= 20)
        if row["case"] in issue17:  # issue 17: beside the floors measured in the same run
            check(f"{row['case']}: step / floor", row["step_over_floor"], "<= 1.5",
                  row["step_over_floor"] <= 1.5)
            check(f"{row['case']}: step / polling floor", row["step_over_floor_poll"],
                  "<= 2.5", row["step_over_floor_poll"] <= 2.5)
            check(f"{row['case']}: autopilot work per tick outside the controller",
                  row["ap_outside_controller_us"], "<= 60 us",
                  row["ap_outside_controller_us"] <= 60, " us")
        if row["case"].startswith("real time"):
            check("real time x1: step lateness p99 (machine floor "
                  f"{row['floor_lateness_p99_ms']:.3g} ms)", row["lateness_p99_ms"], "<= 1 ms",
                  row["lateness_p99_ms"] <= 1.0, " ms")
            check("real time x1: period jitter p99", row["jitter_p99_ms"], "<= 1 ms",
                  row["jitter_p99_ms"] <= 1.0, " ms")
            check("real time x1: overruns", row["overruns"], "0", row["overruns"] == 0)
            check("real time x1: autopilot work per tick / lockstep's",
                  row["ap_work_over_lockstep"], "<= 1.3", row["ap_work_over_lockstep"] <= 1.3)
            for proc in ("plant", "autopilot"):
                check(f"real time x1, idle on the ground: {proc} CPU",
                      row[f"idle_cpu_{proc}_pct"], "<= 10 % of a core",
                      row[f"idle_cpu_{proc}_pct"] <= 10, " %")
            check("COMMAND_LONG -> ACK median", row["cmd_rtt_median_ms"], "<= 5 ms",
                  row["cmd_rtt_median_ms"] <= 5.0, " ms")
            check("COMMAND_LONG -> ACK p99", row["cmd_rtt_p99_ms"], "<= 20 ms",
                  row["cmd_rtt_p99_ms"] <= 20.0, " ms")
            check("autopilot peak RSS", row["autopilot_peak_rss_mb"], "<= 200 MB",
                  0 < row["autopilot_peak_rss_mb"] <= 200, " MB")
            check("plant peak RSS", row["plant_peak_rss_mb"], "<= 150 MB",
                  0 < row["plant_peak_rss_mb"] <= 150, " MB")
    for row in runs.get("startup", []):
        floor = f"(floor {row.get('floor')} {row.get('floor_s', 0):.3g} s)"
        if row["what"].startswith("first HEARTBEAT"):
            check(f"first HEARTBEAT after heli-sitl --lockstep starts {floor}", row["s"],
                  "<= 1 s", row["s"] <= 1.0, " s")
        if row["what"] == "heli-sitl --help":
            check(f"heli-sitl --help {floor}", row["s"], "<= 0.3 s", row["s"] <= 0.3, " s")
        if row["what"].startswith("memory "):
            check(f"{row['process']} resident memory after start (floor {row['floor']} "
                  f"{row['floor_mb']:.0f} MB)", row["rss"], "<= 130 MB", row["rss"] <= 130,
                  " MB")
    for row in runs.get("realtime_load", []):
        check(f"{row['case']}: trajectory vs lockstep", row["max_diff_vs_lockstep"], "0",
              row["max_diff_vs_lockstep"] == 0.0)
    goals = {"cja2018_flapping": (100, 2000), "ma2023_cave": (200, 3000)}  # issue 17
    for row in runs.get("closed_loop", []):
        one, many = goals.get(row["scenario"], (50, 1000))
        name = f"in-process {row['scenario']} {row['controller']}"
        check(f"{name}, 1 helicopter: sim-s / wall-s (floor {row['one_floor']:.0f})",
              row["one_sim_s_per_wall_s"], f">= {one}", row["one_sim_s_per_wall_s"] >= one)
        check(f"{name}, {row['batch']} helicopters: heli-s / wall-s (floor "
              f"{row['batch_floor']:.0f})", row["batch_heli_s_per_wall_s"], f">= {many}",
              row["batch_heli_s_per_wall_s"] >= many)
    camp = {r["backend"]: r for r in runs.get("campaign", [])}
    inproc = next((r for k, r in camp.items() if k.startswith("in-process")), None)
    if inproc is not None:
        check("campaign in-process: heli-s / wall-s, writing included (floor "
              f"{inproc['floor_heli_s_per_wall_s']:.0f})", inproc["heli_s_per_wall_s"],
              ">= 900", inproc["heli_s_per_wall_s"] >= 900)
        dask = camp.get("Dask LocalCluster, 2 workers")
        if dask is not None:
            ratio = dask["heli_s_per_wall_s"] / inproc["heli_s_per_wall_s"]
            check("campaign Dask 2 workers / in-process", ratio, ">= 0.85", ratio >= 0.85)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", nargs="+", choices=sorted(SUITE), metavar="NAME",
                    help=f"run only these benchmarks ({', '.join(SUITE)})")
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {"machine": platform.platform(), "python": sys.version.split()[0],
               "quick": args.quick, "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "runs": {}}
    report = [f"# heli-sitl benchmarks{' (quick)' if args.quick else ''}", ""]
    for name, (module, full, quick) in SUITE.items():
        if args.only and name not in args.only:
            continue
        print(f"## {name}", flush=True)
        text = io.StringIO()
        t0 = time.monotonic()
        with contextlib.redirect_stdout(text):
            rows = module.main(quick if args.quick else full)
        print(text.getvalue() + f"({time.monotonic() - t0:.0f} s)", flush=True)
        results["runs"][name] = rows
        report += [f"## {name}", "", text.getvalue().strip(), ""]
    results["targets"] = goals = targets(results["runs"])
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        print_table([("target", "target", "s"), ("measured", "measured", "s"),
                     ("goal", "goal", "s"), ("", "verdict", "s")], goals)
    print("## targets\n" + text.getvalue(), flush=True)
    report += ["## targets", "", text.getvalue().strip(), ""]
    (out / "benchmarks.json").write_text(json.dumps(results, indent=2))
    (out / "benchmarks.md").write_text("\n".join(report) + "\n")
    print(f"wrote {out / 'benchmarks.json'} and {out / 'benchmarks.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
