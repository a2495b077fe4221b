"""In-process closed loop: a model and any controller meeting the contract, no sockets.

The loop is the SITL's without the network: at each control instant the controller sees the
plant's state in NED/FRD and the reference, returns a command, and the plant integrates one
control period under it (zero-order hold). The result carries every sample and an exit status.
Batch-aware: a plant with a batch state steps all members, and the controller sees the batch.

``python -m sitl_plant.closed_loop`` runs a scenario this way from the command line (``main``):
it prints a summary and writes the run to an ``.npz`` file.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Callable

import numpy as np

from autopilot.control.base import Controller, Reference
from autopilot.guidance.reference import Trajectory
from autopilot.mavlink.signals import REF_CHANNELS

from .files import write_atomic
from .plant import Plant


class ExitStatus(Enum):
    COMPLETED = "completed: the run reached its duration"
    NONFINITE_STATE = "stopped: the state became non-finite"
    ATTITUDE_LIMIT = "stopped: roll or pitch reached 90 deg (Euler kinematics singular)"
    CONTROLLER_ERROR = "stopped: the controller raised an error"
    BAD_COMMAND = "stopped: the controller returned a non-finite or mis-shaped command"


VEHICLE_CHANNELS = {  # bound / reference channel -> (VehicleState field, index)
    "pos_n_m": ("pos_ned_m", 0), "pos_e_m": ("pos_ned_m", 1), "pos_d_m": ("pos_ned_m", 2),
    "phi_rad": ("euler_rad", 0), "theta_rad": ("euler_rad", 1), "psi_rad": ("euler_rad", 2),
    "flap_a_rad": ("flap_rad", 0), "flap_b_rad": ("flap_rad", 1),
}


@dataclass
class RunResult:
    """Every sample of a closed-loop run, at the control instants ``t_s`` (K,).

    ``x`` (K, [B,] n) is the state when the command was computed, ``u_cmd`` / ``u_applied``
    (K, [B,] m) the command and the actuator positions over the following period, ``ref``
    the reference channels (K, 6), ``bounds_lo/hi`` (K, nb) over ``bound_names``, ``dist``
    (K, nd) the true disturbance, ``diag`` the controller's internals (K, ...).
    """

    scenario: str
    controller: str
    seed: int
    t_s: np.ndarray
    x: np.ndarray
    x_final: np.ndarray
    u_cmd: np.ndarray
    u_applied: np.ndarray
    ref: np.ndarray
    bound_names: tuple[str, ...]
    bounds_lo: np.ndarray
    bounds_hi: np.ndarray
    dist: np.ndarray
    diag: dict[str, np.ndarray]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    dist_names: tuple[str, ...]
    ned: dict[str, np.ndarray]
    exit: ExitStatus
    message: str = ""
    wall_s: float = 0.0
    ref_names: tuple[str, ...] = REF_CHANNELS

    @property
    def sim_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) > 1 else 0.0

    def vehicle(self, channel: str) -> np.ndarray:
        """A NED/FRD channel (``"pos_d_m"``, ``"phi_rad"``, ``"flap_a_rad"``...), (K, [B])."""
        fld, i = VEHICLE_CHANNELS[channel]
        return self.ned[fld][..., i]

    def constraint_margins(self) -> dict[str, dict[str, float]]:
        """Per bounded channel: the smallest distance to the nearer bound (negative = violated),
        its time, and the total time spent outside the bounds."""
        out = {}
        dt = np.diff(self.t_s, append=self.t_s[-1] + (self.t_s[-1] - self.t_s[-2]
                                                      if len(self.t_s) > 1 else 0.0))
        for i, name in enumerate(self.bound_names):
            v = self.vehicle(name)
            lo, hi = self.bounds_lo[:, i], self.bounds_hi[:, i]
            if v.ndim > 1:
                lo, hi, dt_b = lo[:, None], hi[:, None], dt[:, None]
            else:
                dt_b = dt
            margin = np.minimum(v - lo, hi - v)
            k = int(np.unravel_index(np.argmin(margin), margin.shape)[0])
            out[name] = {"min_margin": float(np.min(margin)), "at_s": float(self.t_s[k]),
                         "violated_s": float(np.sum(dt_b * (margin < 0)))}
        return out

    def save_npz(self, path: str | Path) -> Path:
        """Write every array to ``path`` atomically (a crash leaves the old file or none)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {"t_s": self.t_s, "x": self.x, "x_final": self.x_final, "u_cmd": self.u_cmd,
                  "u_applied": self.u_applied, "ref": self.ref, "bounds_lo": self.bounds_lo,
                  "bounds_hi": self.bounds_hi, "dist": self.dist,
                  "state_names": np.array(self.state_names),
                  "input_names": np.array(self.input_names),
                  "dist_names": np.array(self.dist_names),
                  "ref_names": np.array(self.ref_names),
                  "bound_names": np.array(self.bound_names, dtype=str),
                  "exit": np.array(self.exit.name), "message": np.array(self.message),
                  "scenario": np.array(self.scenario), "controller": np.array(self.controller),
                  "seed": np.array(self.seed)}
        arrays.update({f"diag/{k}": v for k, v in self.diag.items()})
        return write_atomic(path, lambda f: np.savez_compressed(f, **arrays))


def run_closed_loop(plant: Plant, controller: Controller, trajectory: Trajectory,
                    duration_s: float, control_period_us: int, *, scenario: str = "",
                    controller_name: str = "", seed: int = 0,
                    progress: Callable[[float], None] | None = None) -> RunResult:
    """Run ``controller`` on ``plant`` for ``duration_s`` at one command per control period.

    The run stops early, with its exit status and a message, when the state becomes
    non-finite, roll or pitch reaches 90 deg, or the controller raises or returns a bad
    command; the samples up to then are kept.
    """
    if control_period_us % plant.plant_dt_us:
        raise ValueError(f"control period {control_period_us} us is not a multiple of the "
                         f"plant step {plant.plant_dt_us} us")
    n_steps = int(round(duration_s * 1e6 / control_period_us))
    model = plant.model
    wall0 = time.perf_counter()
    ts, xs, u_cmds, u_apps, refs, los, his, dists = [], [], [], [], [], [], [], []
    diags: dict[str, list] = {}
    status, message = ExitStatus.COMPLETED, ""
    bound_names = tuple(trajectory.bounds)
    shape_u = plant.batch_shape + (model.n_input,)

    state = plant.vehicle_state()
    controller.reset(plant.t_s, state)
    for k in range(n_steps):
        t_s = plant.t_s
        ref: Reference = trajectory.at(t_s)
        try:
            cmd, diag = controller.update(t_s, state, ref)
        except Exception as exc:  # a controller's failure ends the run, with its reason
            status, message = ExitStatus.CONTROLLER_ERROR, f"t = {t_s:.4f} s: {exc!r}"
            break
        u = np.asarray(cmd.u, dtype=float)
        if u.shape != shape_u or not math.isfinite(u.sum()):
            status = ExitStatus.BAD_COMMAND
            message = f"t = {t_s:.4f} s: command {u!r}, expected finite shape {shape_u}"
            break
        ts.append(t_s)
        xs.append(plant.x)
        u_cmds.append(u)
        u_apps.append(plant.u_applied)
        refs.append((ref.pos_ned_m, ref.euler_rad))
        if ref.bounds is not None:
            los.append(ref.bounds.lo)
            his.append(ref.bounds.hi)
        for name, value in diag.values.items():
            diags.setdefault(name, []).append(np.asarray(value, dtype=float))
        plant.step(u, control_period_us)
        dists.append(plant.last_disturbance)
        if not math.isfinite(plant.x.sum()):  # any NaN or inf makes the sum non-finite
            status, message = ExitStatus.NONFINITE_STATE, f"t = {plant.t_s:.4f} s"
            break
        state = plant.vehicle_state()
        if np.abs(state.euler_rad[..., :2]).max() >= 0.5 * np.pi - 1e-3:
            status, message = ExitStatus.ATTITUDE_LIMIT, f"t = {plant.t_s:.4f} s"
            break
        if progress is not None and k % max(1, n_steps // 100) == 0:
            progress((k + 1) / n_steps)
    if progress is not None:
        progress(1.0)

    n = len(xs)
    x = np.array(xs) if n else np.empty((0,) + plant.x.shape)
    nb = len(bound_names)
    return RunResult(
        scenario=scenario, controller=controller_name, seed=seed,
        t_s=np.array(ts),
        x=x, x_final=plant.x.copy(),
        u_cmd=np.array(u_cmds).reshape((n,) + shape_u),
        u_applied=np.array(u_apps).reshape((n,) + shape_u),
        ref=np.array([np.concatenate(r) for r in refs]).reshape(n, len(REF_CHANNELS)),
        bound_names=bound_names,
        bounds_lo=np.array(los).reshape(n, nb), bounds_hi=np.array(his).reshape(n, nb),
        dist=np.array(dists).reshape(n, model.n_dist),
        diag={k: np.array(v) for k, v in diags.items()},
        state_names=model.state_names, input_names=model.input_names,
        dist_names=model.dist_names, ned=model.to_vehicle_ned(x), exit=status,
        message=message, wall_s=time.perf_counter() - wall0)


# ---- command line: python -m sitl_plant.closed_loop


def summarise(result: RunResult, channels: list[str]) -> str:
    """A short text report: exit, speed, tracking error on the referenced channels over the
    last fifth of the run, and the constraint margins."""
    lines = [f"scenario {result.scenario}, controller {result.controller}, seed {result.seed}",
             f"exit: {result.exit.value}" + (f" ({result.message})" if result.message else ""),
             f"simulated {result.sim_s:.2f} s in {result.wall_s:.2f} s wall "
             f"({result.sim_s / max(result.wall_s, 1e-9):.1f}x real time)"]
    tail = slice(int(0.8 * len(result.t_s)), None)
    for name in channels:
        err = result.vehicle(name)[tail] - result.ref[tail, result.ref_names.index(name)]
        lines.append(f"  {name:10s} rms error over the last 20 %: {np.sqrt(np.mean(err**2)):.4f}")
    for name, m in result.constraint_margins().items():
        state = "VIOLATED for %.3f s" % m["violated_s"] if m["violated_s"] > 0 else "held"
        lines.append(f"  bound {name:10s} min margin {m['min_margin']:+.4f} at t = "
                     f"{m['at_s']:.2f} s: {state}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run a scenario in-process (plant + controller, no sockets), print a summary and write
    the run to an ``.npz`` file. Exit 0 completed, 1 stopped early, 2 bad scenario/option."""
    from autopilot.control.registry import make_controller

    from .progress import make_progress
    from .scenario import ScenarioError, load_scenario, scenario_names

    ap = argparse.ArgumentParser(prog="python -m sitl_plant.closed_loop",
                                 description=main.__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="ma2023_cave",
                    help="scenario name or TOML path (default: ma2023_cave)")
    ap.add_argument("--controller", help="controller name (default: the scenario's)")
    ap.add_argument("--duration-s", type=float, help="run length (default: the scenario's)")
    ap.add_argument("--seed", type=int, help="seed for random disturbances (default: the file's)")
    ap.add_argument("--out", default="out", help="directory for the .npz result (default: out)")
    ap.add_argument("--list", action="store_true", help="list the scenarios and exit")
    args = ap.parse_args(argv)
    if args.list:
        print("\n".join(scenario_names()))
        return 0
    try:
        sc = load_scenario(args.scenario, seed=args.seed)
        name = args.controller or sc.controller
        controller = make_controller(name, sc.model.name)
    except (ScenarioError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    duration_s = args.duration_s if args.duration_s is not None else sc.duration_s
    print(f"{sc.name}: {sc.description}")
    result = run_closed_loop(sc.make_plant(), controller, sc.trajectory, duration_s,
                             sc.control_period_us, scenario=sc.name, controller_name=name,
                             seed=sc.seed, progress=make_progress("simulating"))
    print(summarise(result, list(sc.trajectory.channels)))
    path = result.save_npz(Path(args.out) / f"{sc.name}_{name}.npz")
    print(f"wrote {path}")
    return 0 if result.exit is ExitStatus.COMPLETED else 1


if __name__ == "__main__":
    sys.exit(main())
