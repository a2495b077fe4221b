"""``heli-campaign``: Monte Carlo campaigns from the command line.

    heli-campaign run CAMPAIGN.toml [--out DIR] [--workers N | --scheduler tcp://HOST:PORT]
                                    [--samples N] [--set NAME]
    heli-campaign report DIR [--no-plots] [--no-worst]
    heli-campaign rerun-sample DIR SAMPLE [--controller NAME] [--rrd FILE]
    heli-campaign sitl CAMPAIGN.toml --samples 0,1 [--controller NAME] [--instance N]

``run`` resumes an interrupted campaign in the same directory (finished chunks are skipped).
A file of several scenarios (``[[set]]`` tables) runs each set into ``DIR/<set>``, and
``report DIR`` reports each set and all of them together; ``--samples N`` flies N samples per
set instead of the file's (a small configuration of the same campaign, another directory).
``rerun-sample`` flies one sample alone and prints its row next to the stored one. ``sitl``
flies samples through the full SITL stack (plant and autopilot processes over MAVLink, in
lockstep) and compares their metrics with the in-process loop.
Exit codes: 0 done, 1 a sample's rerun differs or SITL disagrees, 2 a bad file or option.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

from .results import ResultsError, open_results
from .spec import CampaignError, load_campaign, load_campaigns


def _run(args) -> int:
    from .runner import run_campaign

    cs = load_campaigns(args.campaign)
    if args.set:
        names = [c.set_name for c in cs]
        if args.set not in names:
            raise CampaignError(f"--set {args.set!r}: the file's sets are {names}")
        cs = [c for c in cs if c.set_name == args.set]
    if args.samples is not None:
        if args.samples < 1:
            raise CampaignError(f"--samples {args.samples}: expected at least 1")
        cs = [replace(c, samples=args.samples) for c in cs]
    for c in cs:
        out = (Path(args.out) / c.set_name if c.set_name else Path(args.out)) if args.out \
            else c.output
        print(f"campaign {c.name}: {c.samples} samples x {len(c.controllers)} controllers "
              f"({', '.join(c.controllers)}) on {c.scenario_name}, {c.n_chunks} chunks -> {out}")
        s = run_campaign(c, out, workers=args.workers, scheduler=args.scheduler,
                         progress=not args.quiet)
        print(f"{s.backend}: ran {s.chunks_run} chunks ({s.chunks_skipped} already done), "
              f"{s.rows_written} rows, {s.error_rows} errors, {s.wall_s:.1f} s wall, "
              f"{100 * s.outside_fraction:.0f} % outside the simulation")
    return 0


def _report(args) -> int:
    from .report import write_reports

    s = write_reports(args.dir, plots=not args.no_plots, worst=not args.no_worst)
    print(s["text"])
    print("wrote " + ", ".join(s["files"]))
    return 0


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _rerun(args) -> int:
    from .report import replay
    from .runner import evaluate_samples

    c, table = open_results(args.dir)
    if not 0 <= args.sample < c.samples:
        raise CampaignError(f"sample {args.sample}: the campaign has samples 0..{c.samples - 1}")
    ctrls = [args.controller] if args.controller else list(c.controllers)
    for name in ctrls:
        if name not in c.controllers:
            raise CampaignError(f"--controller {name!r}: the campaign has {list(c.controllers)}")
    rows, _ = evaluate_samples(c, [args.sample], ctrls)
    stored = [r for r in table.to_pylist() if r["sample"] == args.sample]
    rc = 0
    for row in rows:
        old = next((r for r in stored if r["controller"] == row["controller"]), None)
        print(f"sample {args.sample}, {row['controller']}: {row['status']}")
        for k, v in row.items():
            if k in ("wall_s", "sample", "controller"):
                continue
            mark = "" if old is None else ("" if _same(old.get(k), v) else
                                           f"   (stored: {old.get(k)!r})")
            print(f"  {k:28s} {v!r}{mark}")
            rc |= bool(mark)
        if old is None:
            print("  (no stored row yet)")
    if args.rrd:
        from ..recording import save_rrd

        runs = {f"{n}_sample{args.sample}": replay(c, args.sample, n)[0] for n in ctrls}
        print(f"wrote {save_rrd(args.rrd, runs, f'heli_campaign_{c.name}')}")
    print("identical to the stored row" if rc == 0 else "DIFFERS from the stored row")
    return rc


def _sitl(args) -> int:
    from .sitl_mode import compare_sitl

    c = load_campaign(args.campaign)
    samples = [int(s) for s in args.samples.split(",") if s.strip()]
    out = Path(args.out or c.output) / "sitl"
    report = compare_sitl(c, samples, args.controller or c.controllers[0], out,
                          instance=args.instance, duration_s=args.duration_s)
    print(report.text())
    return 0 if report.agree else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="heli-campaign", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("run", help="run (or resume) a campaign")
    p.add_argument("campaign", help="campaign TOML file")
    p.add_argument("--out", help="output directory (default: the campaign's 'output')")
    p.add_argument("--workers", type=int, default=0,
                   help="local worker processes (default 0: vectorized in this process)")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://HOST:8786")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--samples", type=int, help="samples per set instead of the file's")
    p.add_argument("--set", help="run only this set of a [[set]] file")
    p.set_defaults(fn=_run)
    p = sub.add_parser("report", help="summary table, plots and worst samples")
    p.add_argument("dir", help="campaign output directory")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-worst", action="store_true", help="do not replay the worst samples")
    p.set_defaults(fn=_report)
    p = sub.add_parser("rerun-sample", help="fly one sample alone and compare with its row")
    p.add_argument("dir", help="campaign output directory")
    p.add_argument("sample", type=int)
    p.add_argument("--controller", help="only this controller")
    p.add_argument("--rrd", help="also write the replay as a Rerun recording")
    p.set_defaults(fn=_rerun)
    p = sub.add_parser("sitl", help="fly samples through the SITL and compare")
    p.add_argument("campaign", help="campaign TOML file")
    p.add_argument("--samples", default="0", help="comma-separated sample numbers (default 0)")
    p.add_argument("--controller", help="controller (default: the campaign's first)")
    p.add_argument("--instance", type=int, default=0, help="SITL instance of the first sample")
    p.add_argument("--duration-s", type=float, help="flight length (default: the campaign's)")
    p.add_argument("--out", help="output directory (default: the campaign's 'output')")
    p.set_defaults(fn=_sitl)
    args = ap.parse_args(argv)
    if getattr(args, "workers", 0) and getattr(args, "scheduler", None):
        ap.error("--workers and --scheduler exclude each other")
    try:
        return args.fn(args)
    except (CampaignError, ResultsError) as exc:
        print(f"heli-campaign: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
