"""A campaign's summary: a table per controller, PNG plots, and the worst samples replayed.

``summarise`` gives, per controller, the violation probability (any constrained state outside
its bounds at any control instant) and the probability of losing the aircraft (a row whose
status is one of ``simulate.LOSS_STATUSES``: roll or pitch beyond the campaign's limit, the
ground in flight, a non-finite state, a bad command, the controller raising), each with its
95 % Wilson interval, the loss reasons, quantiles of the minimum margin of each constrained
state, of the largest tilt and of the tracking errors, and, when the disturbance scale varies,
all of these per scale (the worst margins: the smallest minimum margin of each channel). Rows
with status ERROR (a sample that could not be built) count in neither. ``write_report``
writes that table (``report.txt``, ``report.json``) and the plots: ``margins.png`` (margin
histograms per constrained state), ``violation_vs_scale.png`` (violation and loss probability)
and ``worst.png`` (each controller's worst sample, the sample whose state came nearest to or
went furthest past a bound, replayed with every signal by ``run_closed_loop``); ``worst.rrd``
holds those replays as a Rerun recording. A directory of several sets (``[[set]]``) gets each
set's report in its own directory and the sets' tables together at the top
(``write_reports``).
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
from .results import MANIFEST, ResultsError, open_results
from .sampling import draw_sample, sample_scenario
from .simulate import LOSS_STATUSES
from .spec import Campaign

UNCONSTRAINED_HALF_WIDTH = 1.0e3  # a "bound" this far away marks a channel as free (cave X)


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k / n (0, 1 for n = 0): scipy's
    ``binomtest(k, n).proportion_ci(method="wilson")``; E. B. Wilson, "Probable inference, the
    law of succession, and statistical inference", JASA 22, 1927."""
    if n == 0:
        return 0.0, 1.0
    from scipy.stats import binomtest  # here: scipy.stats takes ~0.5 s to import

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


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
    out = {"campaign": c.name, "samples": c.samples, "finished": len(set(cols["sample"])),
           "channels": channels, "controllers": {}}
    viol_all = np.array([bool(v) if v is not None else False
                         for v in cols.get("violated", [None] * len(ctrl))])
    lost_all = np.isin(status, list(LOSS_STATUSES))
    margin_cols = {ch: np.array(cols[f"min_margin_{ch}"], dtype=float) for ch in channels}
    tilt_all = np.array(cols.get("max_tilt_deg", [math.nan] * len(ctrl)), dtype=float)
    for name in c.controllers:
        sel = ctrl == name
        ok = sel & (status != "ERROR")
        viol = viol_all & ok
        lost = lost_all & ok
        lo, hi = wilson(int(viol.sum()), int(ok.sum()))
        entry = {"rows": int(sel.sum()), "errors": int((sel & (status == "ERROR")).sum()),
                 "not_completed": int((ok & (status != "COMPLETED")).sum()),
                 "violations": int(viol.sum()), "p_violation": float(viol.sum() / max(ok.sum(), 1)),
                 "p_violation_ci95": [lo, hi], "min_margin": {}, "rms_err": {},
                 "max_bound_ratio": _q(np.array(cols["max_bound_ratio"], dtype=float)[ok])
                 if "max_bound_ratio" in cols else {},
                 "losses": int(lost.sum()), "p_loss": float(lost.sum() / max(ok.sum(), 1)),
                 "p_loss_ci95": list(wilson(int(lost.sum()), int(ok.sum()))),
                 "loss_reasons": {str(r): int((lost & (status == r)).sum())
                                  for r in sorted(set(status[lost]))},
                 "max_tilt_deg": _q(tilt_all[ok])}
        for ch in channels:
            entry["min_margin"][ch] = _q(np.array(cols[f"min_margin_{ch}"], dtype=float)[ok])
        for ch in refs:
            entry["rms_err"][ch] = _q(np.array(cols[f"rms_err_{ch}"], dtype=float)[ok])
        if "scale" in cols:
            scale = np.array(cols["scale"], dtype=float)
            by = {}
            for label, at in _scale_bins(scale, ok):
                k, n, m = int((viol & at).sum()), int(at.sum()), int((lost & at).sum())
                by[label] = {"n": n, "violations": k, "p_violation": k / n,
                             "ci95": list(wilson(k, n)), "losses": m, "p_loss": m / n,
                             "loss_ci95": list(wilson(m, n)),
                             "worst_margin": {ch: _q(v[at])["min"]
                                              for ch, v in margin_cols.items()},
                             "max_tilt_deg": _q(tilt_all[at])["max"]}
            entry["by_scale"] = by
        out["controllers"][name] = entry
    return out


def format_summary(s: dict) -> str:
    done = "" if s["finished"] == s["samples"] else f" ({s['finished']} finished so far)"
    lines = [f"campaign {s['campaign']}: {s['samples']} samples{done}"]
    for name, e in s["controllers"].items():
        lo, hi = e["p_violation_ci95"]
        lines += ["", f"controller {name}: {e['rows']} rows, {e['errors']} errors, "
                      f"{e['not_completed']} stopped early",
                  f"  P(violation) = {e['p_violation']:.3f}  ({e['violations']} of "
                  f"{e['rows'] - e['errors']}; 95 % CI {lo:.3f} .. {hi:.3f})",
                  f"  P(loss)      = {e['p_loss']:.3f}  ({e['losses']} of "
                  f"{e['rows'] - e['errors']}; 95 % CI {e['p_loss_ci95'][0]:.3f} .. "
                  f"{e['p_loss_ci95'][1]:.3f})"
                  + (f"  reasons: {e['loss_reasons']}" if e["loss_reasons"] else "")]
        head = f"  {'quantity':28s}" + "".join(f"{q:>11s}" for q in ("min", "p5", "p50", "p95",
                                                                     "max"))
        lines.append(head)
        rows = [(f"min margin {ch}", q) for ch, q in e["min_margin"].items()]
        rows += [(f"rms error {ch}", q) for ch, q in e["rms_err"].items()]
        if e["max_bound_ratio"]:
            rows.append(("max |x - mid| / half-width", e["max_bound_ratio"]))
        rows.append(("max roll/pitch [deg]", e["max_tilt_deg"]))
        for label, q in rows:
            lines.append(f"  {label:28s}" + "".join(f"{q[k]:11.4f}" for k in
                                                    ("min", "p5", "p50", "p95", "max")))
        by = e.get("by_scale", {})
        if by:
            chans = list(next(iter(by.values()))["worst_margin"])
            lines.append(f"  {'scale':>6s} {'n':>4s}  {'P(violation) [95 % CI]':24s} "
                         f"{'P(loss) [95 % CI]':24s}" + "".join(f"{'worst ' + ch:>17s}"
                                                                 for ch in chans)
                         + f"{'max tilt':>10s}")
        for scale, b in by.items():
            lines.append(f"  {scale:>6s} {b['n']:4d}  {_p_ci(b['p_violation'], b['ci95']):24s} "
                         f"{_p_ci(b['p_loss'], b['loss_ci95']):24s}"
                         + "".join(f"{b['worst_margin'][ch]:17.4f}" for ch in chans)
                         + f"{b['max_tilt_deg']:10.2f}")
    return "\n".join(lines)


def _p_ci(p: float, ci) -> str:
    return f"{p:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"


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


def set_dirs(out_dir: str | Path) -> list[Path]:
    """The campaign directories under ``out_dir``: itself if it holds one campaign, else its
    subdirectories that do (the sets of a ``[[set]]`` file), in name order."""
    out = Path(out_dir)
    if (out / MANIFEST).is_file():
        return [out]
    return sorted(d for d in out.iterdir() if (d / MANIFEST).is_file()) if out.is_dir() else []


def write_reports(out_dir: str | Path, plots: bool = True, worst: bool = True) -> dict:
    """``write_report`` for a campaign directory, or for each set under it and, at its top,
    ``report.txt``/``report.json`` of every set's summary; the summary (with ``text``,
    ``files`` and, for sets, ``sets``: set directory name -> summary)."""
    out = Path(out_dir)
    dirs = set_dirs(out)
    if dirs == [out] or not dirs:
        return write_report(out, plots, worst)  # (no campaign at all: its error)
    sets, pending = {}, []
    for d in dirs:
        try:
            sets[d.name] = write_report(d, plots, worst)
        except ResultsError:  # a set not started yet: the others are reported
            pending.append(d.name)
    if not sets:
        raise ResultsError(f"{out}: no set has a finished chunk yet")
    text = "\n\n".join(f"== set {name} ==\n{s['text']}" for name, s in sets.items())
    text += "".join(f"\n\n== set {name} ==\nno finished chunk yet" for name in pending)
    (out / "report.txt").write_text(text + "\n")
    (out / "report.json").write_text(json.dumps(
        {name: {k: v for k, v in s.items() if k not in ("text", "files")}
         for name, s in sets.items()}, indent=1))
    files = [str(out / "report.txt"), str(out / "report.json")]
    files += [f for s in sets.values() for f in s["files"]]
    return {"sets": sets, "text": text, "files": files}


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
        fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.0))
        for ax, (key, ci_key, what) in zip(axes, (("p_violation", "ci95", "constraint violated"),
                                                  ("p_loss", "loss_ci95", "aircraft lost"))):
            for name, e in s["controllers"].items():
                sc = np.array([float(k) for k in e["by_scale"]])
                p = np.array([b[key] for b in e["by_scale"].values()])
                ci = np.array([b[ci_key] for b in e["by_scale"].values()])
                ax.errorbar(sc, p, yerr=np.clip([p - ci[:, 0], ci[:, 1] - p], 0.0, None),
                            marker="o", capsize=3, label=name)
            ax.set_xlabel("disturbance scale")
            ax.set_ylabel(f"P({what})")
            ax.set_ylim(-0.05, 1.05)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        fig.suptitle(f"{c.name}: violation and loss probability (95 % Wilson intervals)",
                     fontsize=10)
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
