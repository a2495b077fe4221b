"""SITL mode: a few campaign samples flown through the full stack, compared with the in-process
loop on the same samples.

Each sample's scenario (its sampled parameters, disturbances and initial state, the same data
the in-process loop flies) is written as a TOML file; the SITL (``heli-sitl --lockstep``: the
plant and autopilot processes over MAVLink) loads it on instance ``base + k`` for the k-th
sample, all samples at once, and ``python -m gcs_tools fly-scenario`` (a separate process)
flies the scenario from t = 0 (``--wait-gcs``: its reference streamed per control instant, as
the in-process loop's, ``gcs_tools/scenario_flight.py``). A listener on the GCS link reads
HELI_SAFETY_STATE (the autopilot's constraint margins) and LOCAL_POSITION_NED.

What is compared: per constrained channel the minimum margin and whether any bound was
violated, and the RMS position error after the transient. They cannot agree exactly: the
listener's telemetry is sampled at 10-50 Hz instead of every control period (and the HIL state
travels as float32). Tolerances: ``TOLERANCE``.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from autopilot.mavlink.codec import dialect, make_codec, parse
from autopilot.mavlink.ports import Ports
from autopilot.mavlink.signals import BOUND_CHANNELS

from ..launcher import stop_process
from ..scenario import scenario_from_data
from .runner import evaluate_samples
from .sampling import draw_sample, sample_scenario, to_toml
from .spec import Campaign

# |SITL - in-process| allowed: min margins [m] or [rad], RMS position error [m]
TOLERANCE = {"min_margin_pos_e_m": 0.15, "min_margin_pos_d_m": 0.15,
             **{f"min_margin_{a}": 0.05 for a in ("phi_rad", "theta_rad", "psi_rad",
                                                  "flap_a_rad", "flap_b_rad")},
             "rms_err_pos_e_m": 0.25, "rms_err_pos_d_m": 0.25}
POSITION_RMS = ("pos_e_m", "pos_d_m")


@dataclass
class SampleComparison:
    sample: int
    instance: int
    sitl: dict[str, float]
    in_process: dict[str, float]
    messages: int
    log: str
    diffs: dict[str, float] = field(default_factory=dict)

    @property
    def agree(self) -> bool:
        return (self.messages > 0 and self.sitl.get("violated") == self.in_process["violated"]
                and all(abs(d) <= TOLERANCE[k] for k, d in self.diffs.items()))


@dataclass
class SitlReport:
    controller: str
    duration_s: float
    samples: list[SampleComparison]

    @property
    def agree(self) -> bool:
        return all(s.agree for s in self.samples)

    def text(self) -> str:
        lines = [f"SITL vs in-process, {self.controller}, {self.duration_s:g} s "
                 f"(tolerances: {TOLERANCE})"]
        for s in self.samples:
            lines.append(f"sample {s.sample} (instance {s.instance}, {s.messages} "
                         f"HELI_SAFETY_STATE): {'agrees' if s.agree else 'DISAGREES'}; "
                         f"violated sitl={s.sitl.get('violated')} "
                         f"in-process={s.in_process['violated']}")
            for k, d in s.diffs.items():
                lines.append(f"  {k:22s} sitl {s.sitl[k]:+9.4f}  in-process "
                             f"{s.in_process[k]:+9.4f}  diff {d:+.4f}")
            if not s.agree:
                lines.append(f"  (logs: {s.log})")
        return "\n".join(lines)


class _Listener:
    """The GCS link of one instance, sent to first (udpout), heard on our own socket."""

    def __init__(self, instance: int):
        self.ports = Ports(instance)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.codec = make_codec(255, dialect.MAV_COMP_ID_MISSIONPLANNER)
        self.safety: list = []
        self.position: list = []
        self._beat = 0.0

    def poll(self) -> None:
        now = time.monotonic()
        if now - self._beat > 0.5:  # a ground station's heartbeat: the link answers us
            self._beat = now
            msg = self.codec.heartbeat_encode(dialect.MAV_TYPE_GCS, dialect.MAV_AUTOPILOT_INVALID,
                                              0, 0, 0)
            self.sock.sendto(msg.pack(self.codec), ("127.0.0.1", self.ports.gcs_local))
        while True:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                return
            for m in parse(self.codec, data)[0]:
                kind = m.get_type()
                if kind == "HELI_SAFETY_STATE":
                    self.safety.append((m.time_usec * 1e-6, list(m.margin)))
                elif kind == "LOCAL_POSITION_NED":
                    self.position.append((m.time_boot_ms * 1e-3, m.x, m.y, m.z))

    def close(self) -> None:
        self.sock.close()


def _sitl_metrics(listener: _Listener, sc, transient_s: float, duration_s: float,
                  bound_names) -> dict:
    """The listener's metrics over the flight's window, [0, duration_s] of simulated time:
    after it the vehicle holds, for as long as the processes take to stop (wall time), which
    is not the experiment."""
    out: dict = {}
    safety = [m for t, m in listener.safety if t <= duration_s]
    if safety:
        margins = np.array(safety, dtype=float)  # (k, 8)
        for name in bound_names:
            col = margins[:, BOUND_CHANNELS.index(name)]
            col = col[np.isfinite(col)]
            if len(col):
                out[f"min_margin_{name}"] = float(col.min())
        out["violated"] = bool(any(out.get(f"min_margin_{n}", 0.0) < 0 for n in bound_names))
    late = [p for p in listener.position if transient_s <= p[0] <= duration_s]
    for name in POSITION_RMS:
        i = ("pos_n_m", "pos_e_m", "pos_d_m").index(name)
        if late:
            err = [p[1 + i] - sc.trajectory.at(p[0]).pos_ned_m[i] for p in late]
            out[f"rms_err_{name}"] = float(np.sqrt(np.mean(np.square(err))))
    return out


def compare_sitl(c: Campaign, samples: list[int], controller: str, out_dir: str | Path, *,
                 instance: int | list[int] = 0, duration_s: float | None = None,
                 timeout_s: float = 600.0) -> SitlReport:
    """Fly ``samples`` through the SITL (instances ``instance + k``, or the list given, at
    once) and in-process, for ``duration_s`` (default: the campaign's); compare metrics."""
    instances = (list(instance) if isinstance(instance, (list, tuple))
                 else [instance + k for k in range(len(samples))])
    if len(instances) != len(samples):
        raise ValueError(f"{len(samples)} samples need as many instances, got {instances}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    nominal = scenario_from_data(c.scenario_data, c.scenario_name)
    duration = duration_s or c.duration_s or nominal.duration_s
    c = replace(c, duration_s=duration)
    env = dict(os.environ, MAVLINK20="1", HELI_SITL_STATE=str(out / "state"))
    runs = []
    try:
        for k, index in enumerate(samples):
            n = instances[k]
            sc, data = sample_scenario(c, draw_sample(c, index), nominal)
            path = out / f"sample-{index:06d}.toml"
            path.write_text(to_toml(data))
            log_path = out / f"sample-{index:06d}.log"
            log = open(log_path, "w")
            # lockstep runs at 20x or more: its clock starts only when fly-scenario (on the API
            # link) speaks, or it would join the scenario's clock seconds late (and refuse to,
            # more than 10 m from the reference)
            sitl = subprocess.Popen([sys.executable, "-m", "sitl_plant.launcher", "-I", str(n),
                                     "--lockstep", "--wait-gcs", "--scenario", str(path),
                                     "--controller", controller], stdout=log,
                                    stderr=subprocess.STDOUT, env=env)
            flight = subprocess.Popen([sys.executable, "-m", "gcs_tools", "-I", str(n),
                                       "--timeout", "90", "fly-scenario", str(path),
                                       "--duration", f"{duration:g}"],
                                      stdout=log, stderr=subprocess.STDOUT, env=env)
            runs.append((index, n, sc, _Listener(n), sitl, flight, log, log_path))
        deadline = time.monotonic() + timeout_s
        while any(r[5].poll() is None for r in runs) and time.monotonic() < deadline:
            for r in runs:
                r[3].poll()
            time.sleep(0.005)
        for r in runs:
            r[3].poll()
    finally:
        for _, _, _, listener, sitl, flight, log, _ in runs:
            stop_process(flight, signal.SIGTERM)
            stop_process(sitl)
            listener.close()
            log.close()
    in_process, _ = evaluate_samples(c, samples, [controller])
    bound_names = [n for n in nominal.trajectory.bounds if n != "pos_n_m"]
    result = []
    for (index, n, sc, listener, _, flight, _, log_path), ref in zip(runs, in_process):
        sitl_m = _sitl_metrics(listener, sc, c.metrics.transient_s, duration, bound_names)
        in_window = sum(t <= duration for t, _ in listener.safety)
        cmp = SampleComparison(index, n, sitl_m, ref, in_window, str(log_path))
        for name in bound_names:
            key = f"min_margin_{name}"
            if key in sitl_m and key in TOLERANCE:
                cmp.diffs[key] = sitl_m[key] - ref[key]
        for name in POSITION_RMS:
            key = f"rms_err_{name}"
            if key in sitl_m and math.isfinite(ref.get(key, math.nan)):
                cmp.diffs[key] = sitl_m[key] - ref[key]
        if flight.returncode != 0:
            cmp.messages = 0  # a flight that failed proves nothing
        result.append(cmp)
    return SitlReport(controller, duration, result)
