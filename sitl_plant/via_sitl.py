"""A paper's runs flown through the MAVLink SITL instead of in-process: the same experiment,
read back from what the vehicle sent, so that ``sitl_plant.figures`` computes the same claim
figures from it (``python -m sitl_plant.figures --via-sitl``).

For each run (scenario, controller): ``heli-sitl -I N --lockstep --wait-gcs --scenario S
--controller C`` (the plant and the autopilot, two processes, parameters in a temporary state
directory), then ``heli-gcs -I N fly-scenario S --record FILE`` (a third process: it starts
the scenario at t = 0, streams the reference, records every control period from MAVLink,
``gcs_tools.scenario_flight``), then both stopped. Processes, not imports: the ground tools and
the simulator meet only over MAVLink and the recording file, as the design's import rules say.

``run_from_recording`` turns a recording into a ``RunResult`` (the in-process loop's record):
the vehicle's state, applied inputs, bounds and controller internals from the recorded
messages, and the one thing no message carries, the true disturbance, from the scenario's own
profile (the function of time the plant process samples) at the recorded instants. The plant's
integrated state (``x``) and the commanded inputs are not on any ground link: NaN.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

from autopilot.mavlink.ports import Ports

from .closed_loop import ExitStatus, RunResult
from .launcher import stop_process
from .scenario import Scenario, load_scenario

GCS_TIMEOUT_S = 120.0  # heli-gcs waits this long for the vehicle's heartbeat
FLIGHT_TIMEOUT_S = 1800.0  # wall time one recorded flight may take


def free_instance(first: int = 40, last: int = 99) -> int:
    """The first SITL instance in ``first..last`` whose UDP ports can all be bound now."""
    for n in range(first, last + 1):
        if Ports(n).free():
            return n
    raise RuntimeError(f"no SITL instance in {first}-{last} has all its UDP ports free")


def fly_recorded(scenario: str, controller: str, record: Path, *, instance: int | None = None,
                 horizon_s: float | None = None, messages=None,
                 log_dir: Path | None = None) -> dict:
    """Fly ``scenario`` with ``controller`` through a lockstep SITL and record it to
    ``record`` (see the module docstring); returns what ``heli-gcs`` printed (``out``) and
    the wall time (``wall_s``). RuntimeError with both processes' output if a step fails."""
    n = free_instance() if instance is None else instance
    record = Path(record)
    log_dir = Path(log_dir or record.parent)
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{record.stem}.sitl.log"
    with tempfile.TemporaryDirectory(prefix="heli-sitl-state-") as state:
        env = dict(os.environ, HELI_SITL_STATE=state)
        t0 = time.monotonic()
        with open(log_path, "w") as log:
            sitl = subprocess.Popen(
                [sys.executable, "-m", "sitl_plant.launcher", "-I", str(n), "--lockstep",
                 "--wait-gcs", "--scenario", scenario, "--controller", controller],
                stdout=log, stderr=subprocess.STDOUT, env=env)
            try:
                cmd = [sys.executable, "-m", "gcs_tools", "-I", str(n), "--timeout",
                       str(GCS_TIMEOUT_S), "fly-scenario", scenario, "--record", str(record)]
                if horizon_s is not None:
                    cmd += ["--duration", repr(float(horizon_s))]
                if messages:
                    cmd += ["--messages", ",".join(messages)]
                gcs = subprocess.run(cmd, capture_output=True, text=True, env=env,
                                     timeout=FLIGHT_TIMEOUT_S)
            finally:
                stop_process(sitl, grace_s=20.0)
        wall_s = time.monotonic() - t0
    if gcs.returncode != 0 or not record.is_file():
        raise RuntimeError(f"{scenario} / {controller} through the SITL (instance {n}) failed "
                           f"(heli-gcs exit {gcs.returncode}):\n{gcs.stdout}\n{gcs.stderr}\n"
                           f"--- SITL log {log_path} ---\n"
                           + "".join(log_path.read_text(errors="replace").splitlines(True)[-30:]))
    return {"out": gcs.stdout, "wall_s": wall_s, "instance": n, "log": str(log_path)}


def load_recording(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of a recording file (written by ``heli-gcs fly-scenario --record``, format
    in ``gcs_tools/scenario_record.py``: an .npz of named arrays; the simulator reads the file,
    it imports nothing of the ground tools)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files if k not in ("period_us", "meta")}


def _stack(arrays: dict, names) -> np.ndarray:
    return np.stack([arrays[n] for n in names], axis=-1)


def run_from_recording(arrays: dict[str, np.ndarray], sc: Scenario, controller: str
                       ) -> RunResult:
    """A ``RunResult`` of a recording (``gcs_tools.scenario_record``, ``load_recording``'s
    arrays) of scenario ``sc`` (see the module docstring)."""
    model = sc.model
    t_s = arrays["t_us"] * 1e-6
    k = len(t_s)
    missing = [n for n in ("pos_ned_m", "vel_ned_mps", "euler_rad", "omega_frd_radps",
                           "flap_rad", "actuator", "ref_pos_ned_m", "ref_euler_rad")
               if n not in arrays or not np.isfinite(arrays[n]).all()]
    if missing:
        raise ValueError(f"the recording lacks (some instants of) {missing}")
    ned = {n: arrays[n] for n in ("pos_ned_m", "vel_ned_mps", "euler_rad", "omega_frd_radps",
                                  "flap_rad")}
    names = tuple(sc.trajectory.bounds)
    if names:
        lo = _stack(arrays, [f"lower_{n}" for n in names])
        hi = _stack(arrays, [f"upper_{n}" for n in names])
    else:
        lo = hi = np.empty((k, 0))
    diag: dict[str, np.ndarray] = {}
    if "flap_d_rad" in arrays:  # e3 = x3 - x3d, as both 2018 controllers define it
        diag["flap_d_rad"] = arrays["flap_d_rad"]
        diag["flap_err_rad"] = arrays["flap_rad"] - arrays["flap_d_rad"]
    safe = [f"safe_{n}" for n in ("pos_n_m", "pos_e_m", "pos_d_m")]
    if all(n in arrays for n in safe) and np.isfinite(_stack(arrays, safe)).all():
        diag["pos_s_ned_m"] = _stack(arrays, safe)
        diag["euler_s_rad"] = _stack(arrays, [f"safe_{n}" for n in
                                              ("phi_rad", "theta_rad", "psi_rad")])
        diag["flap_s_rad"] = _stack(arrays, ["safe_flap_a_rad", "safe_flap_b_rad"])
        diag["spa_case_pos"] = _stack(arrays, [f"spa_case_{n}" for n in
                                               ("pos_n_m", "pos_e_m", "pos_d_m")])
    for key, name, n in (("dhat1_ned_mps2", "dhat_translation", 3),
                         ("dhat2_frd_radps2", "dhat_rotation_radps2", 3),
                         ("dhat3_radps", "dhat_flapping_radps", 2)):
        if name in arrays:
            diag[key] = arrays[name][:, :n]
    dist = np.asarray(sc.disturbance.sample(t_s), dtype=float).reshape(k, model.n_dist)
    nan_x = np.full((k, model.n_state), np.nan)
    u_app = arrays["actuator"][:, :model.n_input]
    return RunResult(
        scenario=sc.name, controller=controller, seed=sc.seed, t_s=t_s, x=nan_x,
        x_final=np.full(model.n_state, np.nan), u_cmd=np.full_like(u_app, np.nan),
        u_applied=u_app, ref=np.concatenate([arrays["ref_pos_ned_m"], arrays["ref_euler_rad"]],
                                            axis=1),
        bound_names=names, bounds_lo=lo, bounds_hi=hi, dist=dist, diag=diag,
        state_names=model.state_names, input_names=model.input_names,
        dist_names=model.dist_names, ned=ned, exit=ExitStatus.COMPLETED,
        message="flown through the MAVLink SITL (lockstep), recorded from MAVLink")


def run_paper_via_sitl(scenario: str, runs: dict[str, str], out_dir: Path,
                       horizon_s: float | None = None, instance: int | None = None,
                       messages=None, say: Callable[[str], None] = lambda _: None
                       ) -> dict[str, RunResult]:
    """Every run (name -> controller) of a paper's ``scenario`` through the SITL, recorded
    under ``out_dir/via_sitl/<run>.npz`` (``messages``: what to record; None: all)."""
    folder = Path(out_dir) / "via_sitl"
    out = {}
    for run, controller in runs.items():
        record = folder / f"{run}.npz"
        t0 = time.monotonic()
        info = fly_recorded(scenario, controller, record, instance=instance,
                            horizon_s=horizon_s, messages=messages)
        arrays = load_recording(record)
        out[run] = run_from_recording(arrays, load_scenario(scenario), controller)
        out[run].wall_s = time.monotonic() - t0
        first = info["out"].splitlines()[0] if info["out"] else ""
        say(f"  {run} ({controller}) through the SITL in {out[run].wall_s:.1f} s wall: {first}")
    return out
