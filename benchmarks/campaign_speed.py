"""Monte Carlo campaign throughput on the 2023 cave scenario (``campaigns/ma2023_comparison``
shortened, one controller): samples per second (one sample = one controller flying one draw
for the horizon) in this process (the compiled batch on both cores), with 1 and 2 local worker
processes, and on a Dask LocalCluster with 1 and 2 workers (the scaling); and the fraction of
the workers' time spent outside the simulation (process start-up, scheduling, serialisation,
Parquet writing). Each worker process loads (or compiles) the plant and controller kernels
once, in its first chunk: that time is in the wall time (short runs understate the workers'
speed) and counts as simulation time in the fraction. A Dask cluster, which outlives a
campaign, is warmed first by a tiny campaign, as this process is for the in-process case. The floor, measured in the same run: the
cave's plant alone in one compiled loop on both cores (``floors.plant_floor``), a batch of one
chunk, in helicopter-seconds per wall second.

    python benchmarks/campaign_speed.py [--samples 64] [--horizon-s 10] [--workers 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

from sitl_plant.campaign import load_campaign, run_campaign

try:
    from .floors import plant_floor
    from .report import print_table, write_json
except ImportError:  # run as a script
    from floors import plant_floor
    from report import print_table, write_json

CAMPAIGN = Path(__file__).resolve().parents[1] / "campaigns" / "ma2023_comparison.toml"


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--horizon-s", type=float, default=10.0)
    ap.add_argument("--chunk-size", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    base = load_campaign(CAMPAIGN)
    c = dataclasses.replace(base, samples=args.samples, duration_s=args.horizon_s,
                            chunk_size=args.chunk_size, controllers=("safe_sodo",))
    for n in (1, 2):  # compile (or load) the serial and the parallel batch in this process
        run_campaign(dataclasses.replace(c, samples=n, chunk_size=n, duration_s=0.1),
                     tempfile.mkdtemp(prefix="warm-"), progress=False)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cases = [("in-process (compiled batch, both cores)", dict(workers=0))]
        cases += [(f"{n} worker process{'es' if n > 1 else ''}", dict(workers=n))
                  for n in sorted({1, args.workers})]
        for label, kw in cases:
            s = run_campaign(c, Path(tmp) / label.replace(" ", "_"), progress=False, **kw)
            rows.append(_row(label, c, s))
        try:
            from dask.distributed import LocalCluster
        except ImportError:
            print("(dask.distributed not installed: no Dask figure)")
        else:
            for n in sorted({1, args.workers}):
                with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=50) as cluster:
                    # warm, as this process is above: a cluster outlives one campaign, so
                    # its workers' kernel loading is not a campaign's cost
                    run_campaign(dataclasses.replace(c, samples=2 * n, chunk_size=1,
                                                     duration_s=0.1),
                                 Path(tmp) / f"dask{n}-warm",
                                 scheduler=cluster.scheduler_address, progress=False)
                    s = run_campaign(c, Path(tmp) / f"dask{n}",
                                     scheduler=cluster.scheduler_address, progress=False)
                rows.append(_row(f"Dask LocalCluster, {n} worker{'s' if n > 1 else ''}", c, s))
    floor = plant_floor(c.scenario_name, args.horizon_s / 4, args.chunk_size)
    for row in rows:
        row["floor_heli_s_per_wall_s"] = floor
    print_table([("backend", "backend", "s"), ("samples", "samples", "d"),
                 ("horizon [s]", "horizon_s", ".0f"), ("wall [s]", "wall_s", ".1f"),
                 ("samples / s", "samples_per_s", ".2f"),
                 ("heli-s / wall-s", "heli_s_per_wall_s", ".0f"),
                 ("floor (plant alone)", "floor_heli_s_per_wall_s", ".0f"),
                 ("outside simulation", "outside_pct", ".0f")], rows)
    if args.json:
        write_json(args.json, rows)
    return rows


def _row(label, c, s) -> dict:
    return {"backend": label, "samples": c.samples, "horizon_s": c.duration_s,
            "wall_s": s.wall_s, "samples_per_s": c.samples / s.wall_s,
            "heli_s_per_wall_s": c.samples * c.duration_s / s.wall_s,
            "outside_pct": 100.0 * s.outside_fraction}


if __name__ == "__main__":
    main()
