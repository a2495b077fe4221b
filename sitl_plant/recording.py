"""Closed-loop runs as a Rerun recording (``.rrd``): one entity subtree per run, on a
``sim_time`` timeline, written column-wise with ``send_columns``, with its blueprint inside.

Per run ``<run>``: ``<run>/world`` (NED, the vehicle's pose and trail, the reference path),
``<run>/channels/<channel>/{value,ref,lo,hi}`` for every vehicle channel (position, Euler
angles, flapping; the reference and bounds where the scenario has them), ``<run>/inputs/<name>``,
``<run>/dist/<name>`` (the true disturbance) and ``<run>/diag/<name>`` (controller internals).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from autopilot.mavlink.frames import quat_wxyz_from_euler

from .closed_loop import VEHICLE_CHANNELS, RunResult

_COLORS = {"value": [31, 119, 180], "ref": [120, 120, 120], "lo": [214, 39, 40],
           "hi": [214, 39, 40]}


def _scalars(rec: rr.RecordingStream, path: str, times, values: np.ndarray) -> None:
    values = np.asarray(values, dtype=float)
    flat = values.reshape(len(values), -1)
    if flat.shape[1] == 1:
        cols = rr.Scalars.columns(scalars=flat[:, 0])
    else:
        cols = rr.Scalars.columns(scalars=flat.ravel()).partition([flat.shape[1]] * len(flat))
    rec.send_columns(path, indexes=times, columns=cols)


def log_run(rec: rr.RecordingStream, run: str, res: RunResult) -> None:
    """Log one single-helicopter run under ``run``."""
    if res.x.ndim != 2:
        raise ValueError("log_run takes a single-helicopter run; log batch members one by one")
    times = [rr.TimeColumn("sim_time", duration=res.t_s)]
    pos = res.ned["pos_ned_m"]
    rec.log(f"{run}/world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
    q = quat_wxyz_from_euler(res.ned["euler_rad"])
    rec.send_columns(f"{run}/world/heli", indexes=times, columns=rr.Transform3D.columns(
        translation=pos, quaternion=q[:, [1, 2, 3, 0]]))
    rec.log(f"{run}/world/heli/body", rr.Boxes3D(half_sizes=[[2.0, 0.5, 0.6]]), static=True)
    rec.log(f"{run}/world/trail", rr.LineStrips3D([pos]), static=True)
    rec.log(f"{run}/world/ref_path", rr.LineStrips3D([res.ref[:, :3]], colors=[[120, 120, 120]]),
            static=True)
    for channel in VEHICLE_CHANNELS:
        base = f"{run}/channels/{channel}"
        series = {"value": res.vehicle(channel)}
        if channel in res.ref_names:
            series["ref"] = res.ref[:, res.ref_names.index(channel)]
        if channel in res.bound_names:
            i = res.bound_names.index(channel)
            series["lo"], series["hi"] = res.bounds_lo[:, i], res.bounds_hi[:, i]
        for key, values in series.items():
            rec.log(f"{base}/{key}", rr.SeriesLines(colors=[_COLORS[key]], names=[key]),
                    static=True)
            _scalars(rec, f"{base}/{key}", times, values)
    for i, name in enumerate(res.input_names):
        _scalars(rec, f"{run}/inputs/{name}", times, res.u_applied[:, i])
    for i, name in enumerate(res.dist_names):
        _scalars(rec, f"{run}/dist/{name}", times, res.dist[:, i])
    for name, values in res.diag.items():
        _scalars(rec, f"{run}/diag/{name}", times, values)


def blueprint(runs: list[str]) -> rrb.Blueprint:
    """A tab per run: the 3D view and a grid of the channels, inputs and disturbances."""
    tabs = []
    for run in runs:
        plots = [rrb.TimeSeriesView(name=ch, origin=f"/{run}/channels/{ch}")
                 for ch in VEHICLE_CHANNELS]
        plots += [rrb.TimeSeriesView(name="inputs", origin=f"/{run}/inputs"),
                  rrb.TimeSeriesView(name="disturbances", origin=f"/{run}/dist")]
        tabs.append(rrb.Horizontal(rrb.Spatial3DView(name="world", origin=f"/{run}/world"),
                                   rrb.Grid(*plots), column_shares=[1, 2], name=run))
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=True)


def save_rrd(path: str | Path, runs: dict[str, RunResult],
             application_id: str = "heli_sitl") -> Path:
    """Write ``runs`` (name -> result) to one ``.rrd`` file with its blueprint."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id, recording_id=path.stem)
    rec.save(str(path), default_blueprint=blueprint(list(runs)))
    for run, res in runs.items():
        log_run(rec, run, res)
    rec.flush()
    rec.disconnect()
    return path
