"""Reproduce the papers' figures: run each paper's scenario in-process with the proposed
controller and its comparisons, then write one PNG per figure, a Rerun recording of the runs and
a table of the measured figures.

    python -m sitl_plant.figures --paper 2018|2023|all --out DIR [--horizon-s S] [--via-sitl]

Writes ``DIR/<paper>/figNN_*.png``, ``DIR/<paper>/<paper>.rrd`` and ``DIR/<paper>/table.txt``
(also ``table.json``). PNGs need matplotlib (``pip install -e ".[figures]"``). The figure
numbers are the papers' (2018: Figs. 2-15; 2023: Figs. 3-14); their contents follow the papers'
captions, the numbers in the table the specs' sections 7 (2018) and 12 (2023). One file
(about 500 lines): one small function per figure of the two papers over the same runs.

``--via-sitl`` also flies every run through lockstep MAVLink SITL processes (``via_sitl.py``:
``heli-sitl --lockstep --wait-gcs`` and ``heli-gcs fly-scenario --record``, the scenario from
t = 0, recorded from MAVLink at the control rate), computes the same table from the
recordings with the same functions, and writes it beside the in-process one:
``DIR/<paper>/table_sitl.json`` ({run: {figure: {"in_process", "via_sitl", "difference",
"tolerance", "within"}}}) and ``table_sitl.txt`` (in-process, via SITL and difference columns
per run); the recordings go to ``DIR/<paper>/via_sitl/<run>.npz``. ``claim_tolerance`` says how
closely each figure must agree (``tests/sitl/test_via_sitl.py`` checks it).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from autopilot.control.blocks.prescribed import performance_bound
from autopilot.control.ppc_nn import PpcNnGains
from autopilot.control.registry import make_controller

from .closed_loop import ExitStatus, RunResult, run_closed_loop
from .files import save_figure
from .models.flapping_attitude import flip_vertical
from .progress import make_progress
from .recording import save_rrd
from .scenario import load_scenario

VAL = dict(color="tab:blue", lw=1.2)
REF = dict(color="0.35", ls="--", lw=1.0)
DES = dict(color="tab:green", ls="-.", lw=1.0)
BOUND = dict(color="tab:red", ls=":", lw=1.2)
Line = tuple  # (t, y, label, style)
DOWN = "down"  # panel flag: the y axis is NED down, drawn inverted


@dataclass(frozen=True)
class Paper:
    """What to run for a paper and how to draw and summarise it."""

    scenario: str
    runs: dict[str, str]  # run name -> controller name
    figures: Callable[[dict[str, RunResult]], dict[str, tuple[str, list]]]
    table: Callable[[dict[str, RunResult]], dict[str, dict[str, float]]]
    notes: str = ""
    recorded: tuple[str, ...] | None = None  # via the SITL: the messages the table reads
    # (heli-gcs fly-scenario --messages; None: all it can record)


def _panel_figure(path: Path, title: str, panels: list[tuple]) -> None:
    """One PNG of stacked panels ``(ylabel, lines[, DOWN])``, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(panels), 1, sharex=True, squeeze=False,
                             figsize=(8.0, 1.9 * len(panels) + 0.8))
    for ax, (ylabel, lines, *down) in zip(axes[:, 0], panels):
        if down:  # an NED down axis: draw altitude upwards
            ax.invert_yaxis()
        for t, y, label, style in lines:
            ax.plot(t, y, label=label, **style)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def _ref(r: RunResult, channel: str) -> np.ndarray:
    return r.ref[:, r.ref_names.index(channel)]


def _bounds(r: RunResult, channel: str, label: str = "bounds") -> list[Line]:
    i = r.bound_names.index(channel)
    return [(r.t_s, r.bounds_lo[:, i], label, BOUND), (r.t_s, r.bounds_hi[:, i], None, BOUND)]


def _rms_tail(t: np.ndarray, err: np.ndarray, tail_s: float) -> float:
    sel = t >= t[-1] - tail_s
    return float(np.sqrt(np.mean(err[sel] ** 2)))


def _settling_s(t: np.ndarray, err: np.ndarray, band: float) -> float:
    """The first time after which |err| stays inside the band (nan if it never settles)."""
    outside = np.nonzero(np.abs(err) > band)[0]
    if len(outside) == 0:
        return 0.0
    return float(t[outside[-1] + 1]) if outside[-1] + 1 < len(t) else float("nan")


# ------------------------------------------------------------------------------------- 2018
_EULER = (("phi_rad", "phi"), ("theta_rad", "theta"), ("psi_rad", "psi"))


def _figures_2018(runs: dict[str, RunResult]):
    p, b = runs["proposed"], runs["backstepping"]

    def attitude(r):
        return [(f"{sym} [rad]", [(r.t_s, r.vehicle(ch), sym, VAL),
                                  (r.t_s, _ref(r, ch), f"{sym}_d", REF)]) for ch, sym in _EULER]

    def height(r):
        return [("z [m] (up)", [(r.t_s, flip_vertical(r.vehicle("pos_d_m")), "z", VAL),
                                (r.t_s, flip_vertical(_ref(r, "pos_d_m")), "z_d", REF)])]

    def rates(r):
        w, wd = r.ned["omega_frd_radps"], r.diag["omega_d_frd_radps"]
        return [(f"{s} [rad/s]", [(r.t_s, w[:, i], s, VAL), (r.t_s, wd[:, i], f"{s}_d", DES)])
                for i, s in enumerate("pqr")]

    def vertical_velocity(r):
        return [("v [m/s] (up)", [(r.t_s, flip_vertical(r.ned["vel_ned_mps"][:, 2]), "v", VAL),
                                  (r.t_s, r.diag["vel_d_up_mps"], "v_d", DES)])]

    def flapping(r, which="ab"):
        out = []
        for i, s in enumerate("ab"):
            if s in which:
                ch = f"flap_{s}_rad"
                out.append((f"{s} [rad]", [(r.t_s, r.vehicle(ch), s, VAL),
                                           (r.t_s, r.diag["flap_d_rad"][:, i], f"{s}_d", DES),
                                           *_bounds(r, ch, "abar + alpha_b")]))
        return out

    def inputs(r, names):
        return [(f"{n} [rad]", [(r.t_s, r.u_applied[:, r.input_names.index(n)], n, VAL)])
                for n in names]

    def errors(r, channels):
        out = []
        for key, unit in channels:
            e, rho = r.diag[f"err_{key}_{unit}"], r.diag[f"rho_{key}_{unit}"]
            out.append((f"err {key} [{unit}]", [(r.t_s, e, f"err_{key}", VAL),
                                                (r.t_s, rho, "+-rho", BOUND),
                                                (r.t_s, -rho, None, BOUND)]))
        return out

    return {
        "fig02_attitude": ("Fig. 2: attitude angles (proposed)", attitude(p)),
        "fig03_height": ("Fig. 3: height z (proposed)", height(p)),
        "fig04_angular_rates": ("Fig. 4: attitude angle velocities (proposed)", rates(p)),
        "fig05_vertical_velocity": ("Fig. 5: vertical velocity v (proposed)",
                                    vertical_velocity(p)),
        "fig06_flapping": ("Fig. 6: flapping angles (proposed)", flapping(p)),
        "fig07_cyclic": ("Fig. 7: cyclic inputs (proposed)",
                         inputs(p, ("delta_lat_rad", "delta_lon_rad"))),
        "fig08_collective_pedal": ("Fig. 8: collective and pedal (proposed)",
                                   inputs(p, ("delta_col_rad", "delta_ped_rad"))),
        "fig09_height_error": ("Fig. 9: height tracking error and its prescribed bound",
                               errors(p, [("z", "m")])),
        "fig10_angle_errors": ("Fig. 10: angle tracking errors and their prescribed bounds",
                               errors(p, [("phi", "rad"), ("theta", "rad"), ("psi", "rad")])),
        "fig11_bs_attitude": ("Fig. 11: attitude angles (backstepping)", attitude(b)),
        "fig12_bs_angular_rates": ("Fig. 12: angle velocities (backstepping)", rates(b)),
        "fig13_bs_height": ("Fig. 13: height z (backstepping)", height(b)),
        "fig14_bs_vertical_velocity": ("Fig. 14: vertical velocity v (backstepping)",
                                       vertical_velocity(b)),
        "fig15_bs_flapping_b": ("Fig. 15: flapping angle b (backstepping; a for reference)",
                                flapping(b, "ba")[::-1]),
    }


def _table_2018(runs: dict[str, RunResult]) -> dict[str, dict[str, float]]:
    g = PpcNnGains()
    out = {}
    for name, r in runs.items():
        t = r.t_s - r.t_s[0]
        rho = performance_bound(t[:, None], np.array([g.rho0_z_m, *g.rho0_att_rad]),
                                np.array([g.rho_inf_z_m, *g.rho_inf_att_rad]),
                                g.ppf_decay_per_s).rho
        err = np.stack([flip_vertical(r.vehicle("pos_d_m")) - flip_vertical(_ref(r, "pos_d_m")),
                        *(r.vehicle(ch) - _ref(r, ch) for ch, _ in _EULER)], axis=-1)
        row = {f"max_ratio_{k}": float(np.max(np.abs(err[:, i]) / rho[:, i]))
               for i, k in enumerate(("z", "phi", "theta", "psi"))}
        margins = r.constraint_margins()
        for s in "ab":
            row[f"max_abs_{s}_rad"] = float(np.max(np.abs(r.vehicle(f"flap_{s}_rad"))))
            row[f"time_above_bound_{s}_s"] = margins[f"flap_{s}_rad"]["violated_s"]
        row["max_abs_e_ab_rad"] = float(np.max(np.abs(r.diag["flap_err_rad"])))
        row["z_settling_s"] = _settling_s(t, err[:, 0], 0.2)
        for i, k in enumerate(("z", "phi", "theta", "psi")):
            row[f"rms_last2s_{k}"] = _rms_tail(t, err[:, i], 2.0)
        for i, n in enumerate(r.input_names):
            row[f"peak_abs_{n}"] = float(np.max(np.abs(r.u_applied[:, i])))
        out[name] = row
    return out


# ------------------------------------------------------------------------------------- 2023
_CAVE = (("pos_n_m", "X [m]", "Fig. 3"), ("pos_e_m", "Y [m]", "Fig. 4"),
         ("pos_d_m", "Z [m] (NED, down)", "Fig. 5"), ("phi_rad", "phi [rad]", "Fig. 6"),
         ("theta_rad", "theta [rad]", "Fig. 7"), ("psi_rad", "psi [rad]", "Fig. 8"))


def _figures_2023(runs: dict[str, RunResult]):
    p = runs["proposed"]
    figs = {}
    pos_s, eul_s = p.diag["pos_s_ned_m"], p.diag["euler_s_rad"]
    for i, (ch, label, fig) in enumerate(_CAVE):
        safe = pos_s[:, i] if i < 3 else eul_s[:, i - 3]
        lines = [(p.t_s, p.vehicle(ch), ch.split("_")[0], VAL),
                 (p.t_s, safe, "safe reference x_s", DES)]
        if i < 3 or ch == "psi_rad":
            lines.append((p.t_s, _ref(p, ch), "original x_d", REF))
        else:
            lines.append((p.t_s, p.diag["euler_d_rad"][:, i - 3], "virtual x_d", REF))
        if ch != "pos_n_m":
            lines += _bounds(p, ch)
        name = f"fig{int(fig.split()[1]):02d}_{ch}"
        panel = (label, lines, DOWN) if ch == "pos_d_m" else (label, lines)
        figs[name] = (f"{fig}: {label.split()[0]} with its constraints (proposed)", [panel])
    flap = []
    for i, s in enumerate("ab"):
        ch = f"flap_{s}_rad"
        flap.append((f"{s} [rad]", [(p.t_s, p.vehicle(ch), s, VAL),
                                    (p.t_s, p.diag["flap_s_rad"][:, i], "safe reference", DES),
                                    *_bounds(p, ch)]))
    figs["fig09_flapping"] = ("Fig. 9: flapping angles with their constraints (proposed)", flap)
    v, vd = p.ned["vel_ned_mps"], p.diag["vel_d_ned_mps"]
    figs["fig10_velocity"] = ("Fig. 10: velocity vs its virtual command (proposed)", [
        (f"v_{c} [m/s]", [(p.t_s, v[:, i], f"v_{c}", VAL), (p.t_s, vd[:, i], f"v_{c},d", DES)])
        for i, c in enumerate("NED")])
    w, wd = p.ned["omega_frd_radps"], p.diag["omega_d_frd_radps"]
    figs["fig11_angular_rates"] = ("Fig. 11: body rates vs their virtual command (proposed)", [
        (f"{c} [rad/s]", [(p.t_s, w[:, i], c, VAL), (p.t_s, wd[:, i], f"{c}_d", DES)])
        for i, c in enumerate("pqr")])
    figs["fig12_inputs"] = ("Fig. 12: control inputs (proposed)", [
        (n, [(p.t_s, p.u_applied[:, i], n, VAL)]) for i, n in enumerate(p.input_names)])
    est = np.concatenate([p.diag["dhat1_ned_mps2"], p.diag["dhat2_frd_radps2"],
                          p.diag["dhat3_radps"]], axis=1)
    figs["fig13_sodo"] = ("Fig. 13: SODO estimates vs the true disturbances (proposed)", [
        (n, [(p.t_s, p.dist[:, i], "true", REF), (p.t_s, est[:, i], "estimate", VAL)])
        for i, n in enumerate(p.dist_names)])
    colors = {"proposed": "tab:blue", "no_spa": "0.5", "no_sodo": "tab:orange", "rbp": "tab:green",
              "ppc_nn": "tab:purple"}
    lines = [(r.t_s, r.vehicle("pos_d_m"), name, dict(color=colors.get(name, "k"), lw=1.1,
                                                       ls="--" if name == "ppc_nn" else "-"))
             for name, r in runs.items()]  # (ppc_nn dashed: it lies on the proposed one)
    lines += [(p.t_s, _ref(p, "pos_d_m"), "Z_d", REF), *_bounds(p, "pos_d_m", "Z_l, Z_u")]
    figs["fig14_z_comparison"] = ("Fig. 14: Z without SPA, without SODO, with RBP and proposed"
                                  + ("; ppc_nn: ours, not in the paper" if "ppc_nn" in runs
                                     else ""), [("Z [m] (NED, down)", lines, DOWN)])
    return figs


def _table_2023(runs: dict[str, RunResult]) -> dict[str, dict[str, float]]:
    out = {}
    for name, r in runs.items():
        row = {}
        for ch, m in r.constraint_margins().items():
            if ch != "pos_n_m":
                row[f"min_margin_{ch}"] = m["min_margin"]
                row[f"violated_s_{ch}"] = m["violated_s"]
        late = r.t_s >= min(5.0, 0.5 * r.t_s[-1])  # after the initial transient (spec: 5 s)
        z_err = r.vehicle("pos_d_m") - r.diag["pos_s_ned_m"][:, 2]
        row["rms_z_minus_zs_m_late"] = float(np.sqrt(np.mean(z_err[late] ** 2)))
        row["max_abs_z_minus_zs_m_late"] = float(np.max(np.abs(z_err[late])))
        normal = np.all(r.diag["spa_case_pos"] == 3, axis=-1) & late
        if np.any(normal):
            for ch in ("pos_e_m", "pos_d_m"):
                e = r.vehicle(ch)[normal] - _ref(r, ch)[normal]
                row[f"rms_{ch}_case3_late_m"] = float(np.sqrt(np.mean(e ** 2)))
        if r.controller.startswith("safe_sodo"):  # (ppc_nn's DOs estimate d minus its NNs' part)
            est = np.concatenate([r.diag["dhat1_ned_mps2"], r.diag["dhat2_frd_radps2"],
                                  r.diag["dhat3_radps"]], axis=1)
            err = est[late] - r.dist[late]
            for i, n in enumerate(r.dist_names):
                row[f"sodo_rms_err_pct_{n}"] = float(
                    100.0 * np.sqrt(np.mean(err[:, i] ** 2))
                    / max(np.sqrt(np.mean(r.dist[late, i] ** 2)), 1e-12))
        for i, n in enumerate(r.input_names):
            row[f"min_{n}"] = float(np.min(r.u_applied[:, i]))
            row[f"max_{n}"] = float(np.max(r.u_applied[:, i]))
        out[name] = row
    return out


PAPERS = {
    "2018": Paper("cja2018_flapping", {"proposed": "ppc_nn", "backstepping": "backstepping"},
                  _figures_2018, _table_2018,
                  recorded=("ATTITUDE", "LOCAL_POSITION_NED", "HELI_ROTOR_STATE",
                            "HELI_PPF_STATE", "HELI_SAFETY_STATE")),
    "2023": Paper("ma2023_cave", {"proposed": "safe_sodo", "no_spa": "safe_sodo_nospa",
                                  "no_sodo": "safe_sodo_nosodo", "rbp": "safe_sodo_rbp",
                                  "ppc_nn": "ppc_nn"},  # ours beside the paper's, not a claim
                  _figures_2023, _table_2023),
}


def run_paper(paper: str, horizon_s: float | None = None,
              progress_for: Callable[[str], Callable[[float], None] | None] = lambda _: None,
              only: tuple[str, ...] | None = None) -> dict[str, RunResult]:
    """Run every comparison of ``paper`` (or the runs named in ``only``) on its scenario
    (shortened to ``horizon_s``)."""
    spec = PAPERS[paper]
    runs = {}
    for run, controller in spec.runs.items():
        if only is not None and run not in only:
            continue
        sc = load_scenario(spec.scenario)
        res = run_closed_loop(sc.make_plant(), make_controller(controller, sc.model.name),
                              sc.trajectory, horizon_s or sc.duration_s, sc.control_period_us,
                              scenario=sc.name, controller_name=controller, seed=sc.seed,
                              progress=progress_for(f"{paper} {run}"))
        if res.exit is not ExitStatus.COMPLETED:
            raise RuntimeError(f"{paper} {run}: {res.exit.value} ({res.message})")
        runs[run] = res
    return runs


def format_table(table: dict[str, dict[str, float]]) -> str:
    """Rows: quantities; columns: runs."""
    names = list(table)
    keys = list(dict.fromkeys(k for row in table.values() for k in row))
    width = max(len(k) for k in keys)
    lines = [f"{'':{width}s}  " + "  ".join(f"{n:>12s}" for n in names)]
    for k in keys:
        cells = [f"{table[n][k]:12.4f}" if k in table[n] else f"{'-':>12s}" for n in names]
        lines.append(f"{k:{width}s}  " + "  ".join(cells))
    return "\n".join(lines)


def write_paper(paper: str, out_dir: Path, horizon_s: float | None = None,
                progress_for=lambda _: None, runs: dict[str, RunResult] | None = None
                ) -> dict[str, Path]:
    """Run ``paper`` (or take its ``runs``) and write its PNGs, ``.rrd`` and table under
    ``out_dir/<paper>``."""
    spec = PAPERS[paper]
    runs = runs if runs is not None else run_paper(paper, horizon_s, progress_for)
    folder = Path(out_dir) / paper
    folder.mkdir(parents=True, exist_ok=True)
    written = {}
    for name, (title, panels) in spec.figures(runs).items():
        path = folder / f"{name}.png"
        _panel_figure(path, title, panels)
        written[name] = path
    written["rrd"] = save_rrd(folder / f"paper{paper}.rrd", runs, f"heli_sitl_paper{paper}")
    table = spec.table(runs)
    header = (f"paper {paper}, scenario {spec.scenario}, horizon "
              f"{runs['proposed'].t_s[-1]:.2f} s; runs: "
              + ", ".join(f"{k} = {v}" for k, v in spec.runs.items()))
    (folder / "table.txt").write_text(header + "\n\n" + format_table(table) + "\n")
    (folder / "table.json").write_text(json.dumps(table, indent=2))
    written["table"] = folder / "table.txt"
    return written


# ------------------------------------------------------------------------------ via the SITL
CLAIM_TOLERANCES = (
    # (figure-name pattern, tolerance, what it is); "PERIOD": one control period, the recording's
    # telemetry period (every period is recorded); "REL": a fraction of the in-process value
    (r"^(violated_s_|time_above_bound_).*|.*_settling_s$", "PERIOD",
     "durations: within one telemetry period"),
    (r"^max_ratio_", 0.01, "error/bound ratios"),
    (r"^min_margin_.*_m$", 0.01, "position margins [m]"),
    (r"^min_margin_.*_rad$", 0.002, "angle and flapping margins [rad]"),
    (r"^max_abs_.*_rad$", 0.005, "flapping peaks and flapping errors [rad]"),
    (r"^peak_abs_.*_rad$", 0.005, "input peaks [rad]"),
    (r"^rms_last2s_z$", 0.002, "rms height error [m]"),
    (r"^rms_last2s_", 0.002, "rms angle errors [rad]"),
    (r"^(rms|max_abs)_.*_m(_late|_case3_late_m)$", 0.01, "position errors [m]"),
    (r"^sodo_rms_err_pct_", 0.05, "observer rms errors [percentage points]"),
    (r"^(min|max)_(t_mr_n|t_tr_n)$", "REL0.01", "thrust extremes [N]: 1 %"),
    (r"^(min|max)_cyc_", 0.05, "cyclic extremes [normalised]"),
)
"""How closely a figure flown through the SITL must agree with the in-process one: the
issue's tolerances for margins, ratios, flapping peaks and durations; the others chosen by
their unit. The SITL's one departure from the in-process loop is the HIL state's float32 on
the wire (the streamed reference is double): measured over the full runs, margins, ratios,
peaks and observer errors agree to 1e-6 .. 1e-3 of their unit and durations exactly; the
input extremes, brief spikes at the SPA case switches, move most (cyclic up to 0.023,
thrust up to 0.011 N over the cave's 80 s)."""


def claim_tolerance(key: str, period_s: float, in_process: float) -> tuple[float, str]:
    """The tolerance of figure ``key`` (CLAIM_TOLERANCES) and what it is; KeyError if none."""
    for pattern, tol, what in CLAIM_TOLERANCES:
        if re.match(pattern, key):
            if tol == "PERIOD":
                return period_s * (1 + 1e-9), what
            if isinstance(tol, str):  # "REL<fraction>"
                return float(tol[3:]) * abs(in_process), what
            return float(tol), what
    raise KeyError(f"no tolerance for the figure {key!r}: add one to CLAIM_TOLERANCES")


def compare_tables(in_process: dict, via_sitl: dict, period_s: float) -> dict:
    """Per run and figure: both values, their difference, its tolerance, whether within."""
    out = {}
    for run, row in in_process.items():
        out[run] = {}
        for key, a in row.items():
            b = via_sitl.get(run, {}).get(key, math.nan)
            tol, _ = claim_tolerance(key, period_s, a)
            diff = b - a
            within = bool(abs(diff) <= tol) or (math.isnan(a) and math.isnan(b))
            out[run][key] = {"in_process": a, "via_sitl": b, "difference": diff,
                             "tolerance": tol, "within": within}
    return out


def format_comparison(cmp: dict) -> str:
    """Rows: figures; per run: in-process, via SITL, difference (``!`` beyond tolerance)."""
    runs = list(cmp)
    keys = list(dict.fromkeys(k for row in cmp.values() for k in row))
    width = max(len(k) for k in keys)
    head = f"{'':{width}s}  " + "  ".join(f"{r + ' in-proc':>14s} {'SITL':>12s} {'diff':>10s}"
                                          for r in runs)
    lines = [head]
    for k in keys:
        cells = []
        for r in runs:
            c = cmp[r].get(k)
            if c is None:
                cells.append(f"{'-':>14s} {'-':>12s} {'-':>10s}")
            else:
                flag = " " if c["within"] else "!"
                cells.append(f"{c['in_process']:14.4f} {c['via_sitl']:12.4f} "
                             f"{c['difference']:+9.1e}{flag}")
        lines.append(f"{k:{width}s}  " + "  ".join(cells))
    return "\n".join(lines)


def write_paper_via_sitl(paper: str, out_dir: Path, horizon_s: float | None = None,
                         in_process: dict[str, RunResult] | None = None,
                         instance: int | None = None, say=print) -> dict:
    """Fly every run of ``paper`` through the SITL (``via_sitl.run_paper_via_sitl``) and write
    ``table_sitl.json`` / ``table_sitl.txt`` beside the in-process table (see the module
    docstring); returns the comparison. ``in_process``: the runs already made (else run)."""
    from .via_sitl import run_paper_via_sitl

    spec = PAPERS[paper]
    folder = Path(out_dir) / paper
    folder.mkdir(parents=True, exist_ok=True)
    in_process = in_process or run_paper(paper, horizon_s)
    sitl = run_paper_via_sitl(spec.scenario, spec.runs, folder, horizon_s, instance,
                              messages=spec.recorded, say=say)
    period_s = load_scenario(spec.scenario).control_period_us * 1e-6
    cmp = compare_tables(spec.table(in_process), spec.table(sitl), period_s)
    header = (f"paper {paper}, scenario {spec.scenario}, horizon "
              f"{sitl['proposed'].t_s[-1] + period_s:.3f} s, in-process vs through the "
              f"lockstep MAVLink SITL (recorded from MAVLink every {period_s * 1e3:g} ms); "
              f"! = beyond the tolerance (figures.CLAIM_TOLERANCES)")
    (folder / "table_sitl.txt").write_text(header + "\n\n" + format_comparison(cmp) + "\n")
    (folder / "table_sitl.json").write_text(json.dumps(cmp, indent=2))
    return cmp


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl_plant.figures", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--paper", choices=[*PAPERS, "all"], default="all")
    ap.add_argument("--out", default="figures", help="output directory (default: figures)")
    ap.add_argument("--horizon-s", type=float, help="shorten every run (default: the scenario's)")
    ap.add_argument("--via-sitl", action="store_true", help="also fly every run through "
                    "lockstep SITL processes and write table_sitl.json/.txt beside the table")
    ap.add_argument("--instance", type=int, help="--via-sitl: the SITL instance (default: the "
                    "first free one from 40)")
    args = ap.parse_args(argv)
    failed = 0
    for paper in (list(PAPERS) if args.paper == "all" else [args.paper]):
        runs = run_paper(paper, args.horizon_s, make_progress)
        written = write_paper(paper, Path(args.out), args.horizon_s, runs=runs)
        print((written["table"]).read_text())
        print(f"wrote {len(written) - 2} figures, {written['rrd']} and {written['table']}")
        if args.via_sitl:
            t0 = time.monotonic()
            cmp = write_paper_via_sitl(paper, Path(args.out), args.horizon_s, runs,
                                       args.instance)
            folder = Path(args.out) / paper
            print((folder / "table_sitl.txt").read_text())
            beyond = [f"{r}.{k}" for r, row in cmp.items() for k, c in row.items()
                      if not c["within"]]
            failed += len(beyond)
            print(f"wrote {folder / 'table_sitl.json'} ({time.monotonic() - t0:.1f} s wall"
                  + (f"; BEYOND TOLERANCE: {', '.join(beyond)}" if beyond else
                     "; every figure within its tolerance") + ")")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
