"""A campaign's summary: a table per controller, PNG plots, and the worst samples replayed.

``summarise`` gives, per controller, the violation probability (any constrained state outside
its bounds at any control instant) with its 95 % Wilson interval, quantiles of the minimum margin
of each constrained state and of the tracking errors, and, when the disturbance scale varies, the
violation probability per scale. ``write_report`` writes that table (``report.txt``,
``report.json``) and the plots: ``margins.png`` (margin histograms per constrained state),
``violation_vs_scale.png`` and ``worst.png`` (each controller's worst sample, the sample whose
state came nearest to or went furthest past a bound, replayed with every signal by
``run_closed_loop``); ``worst.rrd`` holds those replays as a Rerun recording.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..closed_loop import run_closed_loop
from ..files import save_figure
from ..recording import save_rrd
from ..scenario import scenario_from_data
from .results import open_results
from .sampling import draw_sample, sample_scenario
from .spec import Campaign

Z95 = 1.959963984540054
UNCONSTRAINED_HALF_WIDTH = 1.0e3  # a "bound" this far away marks a channel as free (cave X)


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k / n (0, 1 for n = 0)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def constrained_channels(c: Campaign) -> list[str]:
    sc = scenario_from_data(c.scenario_data, c.scenario_name)
    b = sc.trajectory.bounds_at(0.0)
    if b is None:
        return []
    return [n for n, lo, hi in zip(b.names, b.lo, b.hi)
            if 0.5 * (hi - lo) < UNCONSTRAINED_HALF_WIDTH]


def _q(values: np.ndarray) -> dict[str, float]:
    v = values[np.isfinite(values)]
    if not len(v):
        return {"min": math.nan, "p5": math.nan, "p50": math.nan, "p95": math.nan,
                "max": math.nan}
    return {"min": float(v.min()), "p5": float(np.percentile(v, 5)),
            "p50": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def _scale_bins(scale: np.ndarray, ok: np.ndarray, max_levels: int = 8):
    """(label, mask) per disturbance scale level: the levels themselves for a grid, else
    ``max_levels`` equal-width bins labelled by their centre."""
    levels = np.unique(scale[ok])
    if len(levels) <= max_levels:
        return [(f"{v:g}", ok & (scale == v)) for v in levels]
    edges = np.linspace(levels[0], levels[-1], max_levels + 1)
    idx = np.clip(np.searchsorted(edges, scale, side="right") - 1, 0, max_levels - 1)
    return [(f"{0.5 * (edges[i] + edges[i + 1]):.3g}", ok & (idx == i))
            for i in range(max_levels) if np.any(ok & (idx == i))]


def summarise(c: Campaign, table) -> dict:
    """Per controller: counts, violation probability and interval, quantiles; by scale."""
    cols = table.to_pydict()
    ctrl = np.array(cols["controller"])
    status = np.array(cols["status"])
    channels = constrained_channels(c)
    refs = sorted({k[len("rms_err_"):] for k in cols if k.startswith("rms_err_")})
    out = {"campaign": c.name, "samples": c.samples, "channels": channels, "controllers": {}}
    viol_all = np.array([bool(v) if v is not None else False
                         for v in cols.get("violated", [None] * len(ctrl))])
    for name in c.controllers:
        sel = ctrl == name
        ok = sel & (status != "ERROR")
        viol = viol_all & ok
        lo, hi = wilson(int(viol.sum()), int(ok.sum()))
        entry = {"rows": int(sel.sum()), "errors": int((sel & (status == "ERROR")).sum()),
                 "not_completed": int((ok & (status != "COMPLETED")).sum()),
                 "violations": int(viol.sum()), "p_violation": float(viol.sum() / max(ok.sum(), 1)),
                 "p_violation_ci95": [lo, hi], "min_margin": {}, "rms_err": {},
                 "max_bound_ratio": _q(np.array(cols["max_bound_ratio"], dtype=float)[ok])
                 if "max_bound_ratio" in cols else {}}
        for ch in channels:
            entry["min_margin"][ch] = _q(np.array(cols[f"min_margin_{ch}"], dtype=float)[ok])
        for ch in refs:
            entry["rms_err"][ch] = _q(np.array(cols[f"rms_err_{ch}"], dtype=float)[ok])
        if "scale" in cols:
            scale = np.array(cols["scale"], dtype=float)
            by = {}
            for label, at in _scale_bins(scale, ok):
                k, n = int((viol & at).sum()), int(at.sum())
                by[label] = {"n": n, "violations": k, "p_violation": k / n,
                             "ci95": list(wilson(k, n))}
            entry["by_scale"] = by
        out["controllers"][name] = entry
    return out


def format_summary(s: dict) -> str:
    lines = [f"campaign {s['campaign']}: {s['samples']} samples"]
    for name, e in s["controllers"].items():
        lo, hi = e["p_violation_ci95"]
        lines += ["", f"controller {name}: {e['rows']} rows, {e['errors']} errors, "
                      f"{e['not_completed']} stopped early",
                  f"  P(violation) = {e['p_violation']:.3f}  ({e['violations']} of "
                  f"{e['rows'] - e['errors']}; 95 % CI {lo:.3f} .. {hi:.3f})"]
        head = f"  {'quantity':28s}" + "".join(f"{q:>11s}" for q in ("min", "p5", "p50", "p95",
                                                                     "max"))
        lines.append(head)
        rows = [(f"min margin {ch}", q) for ch, q in e["min_margin"].items()]
        rows += [(f"rms error {ch}", q) for ch, q in e["rms_err"].items()]
        if e["max_bound_ratio"]:
            rows.append(("max |x - mid| / half-width", e["max_bound_ratio"]))
        for label, q in rows:
            lines.append(f"  {label:28s}" + "".join(f"{q[k]:11.4f}" for k in
                                                    ("min", "p5", "p50", "p95", "max")))
        for scale, b in e.get("by_scale", {}).items():
            lines.append(f"  scale {scale:>6s}: P(violation) = {b['p_violation']:.3f} "
                         f"({b['violations']}/{b['n']}; 95 % CI {b['ci95'][0]:.3f} .. "
                         f"{b['ci95'][1]:.3f})")
    return "\n".join(lines)


def worst_samples(c: Campaign, table) -> dict[str, int]:
    """Per controller, the completed sample with the largest max |x - mid| / half-width."""
    cols = table.to_pydict()
    out = {}
    for name in c.controllers:
        best, worst = -math.inf, None
        for s, ctrl, st, r in zip(cols["sample"], cols["controller"], cols["status"],
                                  cols.get("max_bound_ratio", [math.nan] * len(cols["sample"]))):
            if ctrl == name and st != "ERROR" and r is not None and r > best:
                best, worst = r, s
        if worst is not None:
            out[name] = worst
    return out


def replay(c: Campaign, sample: int, controller: str):
    """A sample flown again by ``run_closed_loop`` with every signal recorded (RunResult)."""
    from autopilot.control.registry import make_controller

    nominal = scenario_from_data(c.scenario_data, c.scenario_name)
    sc, _ = sample_scenario(c, draw_sample(c, sample), nominal)
    return run_closed_loop(sc.make_plant(), make_controller(controller, sc.model.name),
                           sc.trajectory, c.duration_s or sc.duration_s, sc.control_period_us,
                           scenario=sc.name, controller_name=controller, seed=sc.seed), sc



def write_report(out_dir: str | Path, plots: bool = True, worst: bool = True) -> dict:
    """Write ``report.txt``/``report.json`` and (``plots``) the PNGs and (``worst``) the worst
    samples' replays into ``out_dir``; return the summary (with ``text`` and ``files``)."""
    out = Path(out_dir)
    c, table = open_results(out)
    s = summarise(c, table)
    text = format_summary(s)
    (out / "report.txt").write_text(text + "\n")
    (out / "report.json").write_text(json.dumps(s, indent=1))
    files = [out / "report.txt", out / "report.json"]
    if plots:
        files += _plots(c, table, s, out, worst)
    s["text"], s["files"] = text, [str(f) for f in files]
    return s


def _plots(c: Campaign, table, s: dict, out: Path, worst: bool) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = table.to_pydict()
    ctrl, status = np.array(cols["controller"]), np.array(cols["status"])
    files = []
    channels = s["channels"]
    if channels:
        ncol = min(3, len(channels))
        nrow = -(-len(channels) // ncol)
        fig, axes = plt.subplots(nrow, ncol, squeeze=False, figsize=(4.2 * ncol, 2.8 * nrow))
        for ax, ch in zip(axes.ravel(), channels):
            per = {name: np.array(cols[f"min_margin_{ch}"], dtype=float)[
                (ctrl == name) & (status != "ERROR")] for name in c.controllers}
            finite = np.concatenate([v[np.isfinite(v)] for v in per.values()] + [[0.0]])
            # one set of bins from the violation line to the largest margin, so that a tight
            # cluster far from zero still draws visible bars
            edges = np.linspace(min(finite.min(), 0.0), max(finite.max(), 1e-9), 41)
            for name, v in per.items():
                ax.hist(v[np.isfinite(v)], bins=edges, alpha=0.5, label=name)
            ax.axvline(0.0, color="tab:red", lw=1.0)
            ax.set_title(f"min margin {ch}", fontsize=9)
        for ax in axes.ravel()[len(channels):]:
            ax.axis("off")
        axes[0, 0].legend(fontsize=7)
        fig.suptitle(f"{c.name}: minimum margin to the bounds (negative: violated)", fontsize=10)
        fig.tight_layout()
        files.append(out / "margins.png")
        save_figure(fig, files[-1])
    if any("by_scale" in e and len(e["by_scale"]) > 1 for e in s["controllers"].values()):
        fig, ax = plt.subplots(figsize=(6.5, 4.0))
        for name, e in s["controllers"].items():
            sc = np.array([float(k) for k in e["by_scale"]])
            p = np.array([b["p_violation"] for b in e["by_scale"].values()])
            ci = np.array([b["ci95"] for b in e["by_scale"].values()])
            ax.errorbar(sc, p, yerr=np.clip([p - ci[:, 0], ci[:, 1] - p], 0.0, None), marker="o", capsize=3,
                        label=name)
        ax.set_xlabel("disturbance scale")
        ax.set_ylabel("P(constraint violated)")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{c.name}: violation probability (95 % Wilson intervals)", fontsize=10)
        fig.tight_layout()
        files.append(out / "violation_vs_scale.png")
        save_figure(fig, files[-1])
    if worst:
        picks = worst_samples(c, table)
        runs = {}
        for name, sample in picks.items():
            runs[f"{name}_sample{sample}"] = replay(c, sample, name)[0]
        if runs and channels:
            fig, axes = plt.subplots(len(runs), 1, squeeze=False, sharex=True,
                                     figsize=(8.0, 2.4 * len(runs) + 0.6))
            for ax, (label, res) in zip(axes[:, 0], runs.items()):
                m = res.constraint_margins()
                width = {n: np.mean(res.bounds_hi[:, j] - res.bounds_lo[:, j])
                         for j, n in enumerate(res.bound_names)}
                ch = min(channels, key=lambda n: m[n]["min_margin"] / width[n])  # nearest
                i = res.bound_names.index(ch)
                ax.plot(res.t_s, res.vehicle(ch), label=ch)
                ax.plot(res.t_s, res.bounds_lo[:, i], "r:", label="bounds")
                ax.plot(res.t_s, res.bounds_hi[:, i], "r:")
                ax.set_ylabel(ch)
                ax.set_title(f"{label}: min margin {m[ch]['min_margin']:+.3f}", fontsize=9)
                ax.legend(fontsize=7, loc="best")
            axes[-1, 0].set_xlabel("t [s]")
            fig.tight_layout()
            files.append(out / "worst.png")
            save_figure(fig, files[-1])
        if runs:
            files.append(save_rrd(out / "worst.rrd", runs, f"heli_campaign_{c.name}"))
    return files
