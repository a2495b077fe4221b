"""Helpers of the reliability tests: the plant and the autopilot as two separate real processes
(so a test can stop, freeze or kill one of them), a listen-only ground connection (gcs_tools,
no heartbeats of its own, so it never keeps the data-link failsafe at bay) and log reading.
Every process started here is stopped when its block ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from autopilot.mavlink.ports import Ports  # noqa: E402
from gcs_tools.client import Vehicle  # noqa: E402
from gcs_tools.link import instance_url  # noqa: E402
from tests.e2e.launch import free_instance, log_tail, stop_process  # noqa: E402

PY = sys.executable


def _env(tmp_path: Path) -> dict:
    return dict(os.environ, HELI_SITL_STATE=str(tmp_path / "state"), MAVLINK20="1",
                PYTHONUNBUFFERED="1")


@contextmanager
def process(args: list[str], tmp_path: Path, name: str):
    """One process with its output in ``tmp_path/<name>.log`` (``proc.log_path``)."""
    log_path = tmp_path / f"{name}.log"
    log = open(log_path, "a")
    proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=_env(tmp_path),
                            cwd=Path(__file__).resolve().parents[2])
    proc.log_path = log_path
    try:
        yield proc
    finally:
        if proc.poll() is None:
            try:
                proc.send_signal(signal.SIGCONT)  # a frozen process cannot stop itself
            except ProcessLookupError:
                pass
        stop_process(proc, signal.SIGINT, grace_s=20.0)
        log.close()


def plant_args(instance: int, *extra: str, lockstep: bool = True) -> list[str]:
    pacing = ["--lockstep"] if lockstep else ["--speedup", "1"]
    return [PY, "-m", "sitl_plant", "-I", str(instance), *pacing, *extra]


def autopilot_args(instance: int, tmp_path: Path, *extra: str) -> list[str]:
    return [PY, "-m", "autopilot", "-I", str(instance), "--params-file",
            str(tmp_path / "params.txt"), *extra]


@contextmanager
def sitl_pair(preferred: int, tmp_path: Path, params: dict[str, float] | None = None,
              autopilot_extra: tuple[str, ...] = (), plant_extra: tuple[str, ...] = (),
              lockstep: bool = True):
    """Plant and autopilot of a free instance; yields ``(instance, plant, autopilot)``.
    ``params`` are written to the autopilot's parameter file before it starts; without
    ``lockstep`` both run in real time at speed 1."""
    instance = free_instance(preferred)
    if params:
        (tmp_path / "params.txt").write_text("".join(f"{k} {v}\n" for k, v in params.items()))
    with ExitStack() as stack:
        plant = stack.enter_context(process(plant_args(instance, *plant_extra,
                                                       lockstep=lockstep), tmp_path, "plant"))
        ap_extra = autopilot_extra if lockstep else ("--speedup", "1", *autopilot_extra)
        ap = stack.enter_context(process(autopilot_args(instance, tmp_path, *ap_extra),
                                         tmp_path, "autopilot"))
        yield instance, plant, ap


def observer(instance: int, timeout_s: float = 90.0) -> Vehicle:
    """A ground connection on the API link that sends no heartbeats."""
    return Vehicle.connect(instance_url(instance, "api"), timeout_s=timeout_s, heartbeat=False,
                           source_system=246)


def fly_to(v: Vehicle, alt_m: float) -> None:
    """Arm when the pre-arm checks pass, take off to ``alt_m`` and settle in HOLD."""
    import math

    from autopilot.mavlink.codec import dialect as d
    from autopilot.mavlink.modes import Mode
    v.wait_until(lambda v: v.latest("SYS_STATUS") is not None
                 and v.latest("SYS_STATUS").onboard_control_sensors_health
                 & d.MAV_SYS_STATUS_PREARM_CHECK, "armable", sim_timeout_s=None, timeout_s=90)
    v.arm()
    v.takeoff(alt_m)
    v.wait_altitude(alt_m, tol_m=0.5, sim_timeout_s=60, timeout_s=300)
    v.wait_mode(Mode.HOLD, sim_timeout_s=10, timeout_s=60)
    v.wait_message("LOCAL_POSITION_NED", lambda m: math.hypot(m.vx, m.vy, m.vz) < 0.1,
                   what="settled", sim_timeout_s=10, timeout_s=60)


def logs(tmp_path: Path) -> str:
    return "\n".join(log_tail(p, 30) for p in sorted(tmp_path.glob("*.log")))


def wait_for_log(path: Path, text: str, timeout_s: float = 30.0) -> str:
    """Until ``text`` appears in the log file (wall clock: the process writes it)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        content = Path(path).read_text(errors="replace")
        if text in content:
            return content
        time.sleep(0.2)
    raise AssertionError(f"{text!r} not in {path} within {timeout_s} s\n{log_tail(path)}")


__all__ = ["Ports", "process", "sitl_pair", "observer", "logs", "wait_for_log",
           "autopilot_args", "plant_args", "PY"]
